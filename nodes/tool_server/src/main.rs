//! `tool_server` executable: keeps a ring of the world topics' frames and serves
//! `/agent_driver/call_tool` and `/agent_driver/list_tools`.

use agent_driver_interfaces::sync::LockExt;
use agent_driver_interfaces::topics;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use agent_driver_interfaces::agent_driver_msgs::msg::{
    WorldDetections, WorldMap, WorldOccupancy, WorldPredictions,
};
use agent_driver_interfaces::agent_driver_msgs::srv::{
    CallTool, CallToolRequest, CallToolResponse, ListTools,
};
use agent_driver_interfaces::RosMessage;
use agent_driver_runtime::{params, qos, ParamSchema, RosNode};
use agent_driver_tool_server::{
    handle_call, handle_list, parts_needed, request_error, stamp_key, stamp_text, FrameRing,
    Lookup, ToolServerParams,
};
use agent_driver_tools::ToolRegistry;
use anyhow::Context as _;
use tokio::sync::Notify;

/// The ring and a wake-up for calls waiting on a frame that has not arrived.
#[derive(Clone)]
struct Shared {
    ring: Arc<Mutex<FrameRing>>,
    arrived: Arc<Notify>,
}

impl Shared {
    fn lock(&self) -> std::sync::MutexGuard<'_, FrameRing> {
        self.ring.lock_or_recover()
    }
}

/// Converts each message of `topic` into the ring (once, on arrival) under its stamp.
fn spawn_sub<T: RosMessage>(
    node: &RosNode,
    topic: &str,
    shared: Shared,
    insert: fn(&mut FrameRing, &T) -> Vec<String>,
) -> anyhow::Result<()> {
    let topic_name = topic.to_string();
    node.spawn_subscriber::<T>(topic, qos::default(), move |msg| {
        let problems = insert(&mut shared.lock(), &msg);
        for p in problems {
            tracing::warn!("{topic_name}: {p}");
        }
        shared.arrived.notify_waiters();
    })?;
    Ok(())
}

/// Answers one call: at once when its frame's needed parts are held, else after waiting
/// up to `wait` for them; a stamp with nothing held then gets ok = false.
async fn call(
    registry: &ToolRegistry,
    shared: &Shared,
    wait: Duration,
    req: &CallToolRequest,
) -> CallToolResponse {
    let Some(needed) = parts_needed(registry, &req.function_name) else {
        return request_error(registry, req).unwrap_or_default();
    };
    let lookup = shared.lock().lookup(&req.frame_stamp, needed);
    if let Lookup::Ready(f) = lookup {
        return handle_call(registry, Ok(&f), req);
    }
    // Not there yet: a request no frame can make valid is answered without waiting.
    if let Some(bad) = request_error(registry, req) {
        return bad;
    }
    let deadline = tokio::time::Instant::now() + wait;
    loop {
        // Registered before the check, so an arrival in between is not missed.
        let arrived = shared.arrived.notified();
        let lookup = shared.lock().lookup(&req.frame_stamp, needed);
        match lookup {
            Lookup::Ready(f) => return handle_call(registry, Ok(&f), req),
            Lookup::Partial { frame, missing } if tokio::time::Instant::now() >= deadline => {
                // What has arrived is answered; the function names what is missing.
                tracing::debug!(
                    "frame {}: answering without {:?}",
                    stamp_text(stamp_key(&req.frame_stamp)),
                    missing.names()
                );
                return handle_call(registry, Ok(&frame), req);
            }
            Lookup::Absent if tokio::time::Instant::now() >= deadline => {
                let text = shared
                    .lock()
                    .absent_error(&req.frame_stamp, wait.as_millis() as u64);
                return handle_call(registry, Err(text), req);
            }
            _ => {}
        }
        let _ = tokio::time::timeout_at(deadline, arrived).await;
    }
}

/// Keeps every allocation of 128 kB or more (a grid, a frame's object list) in its own
/// mapping. glibc's default raises this threshold after the first such free, after which
/// evicted frames leave fragments on the heap: the same 20 held frames measured 150 MB
/// of RSS that way against 108 MB with the fixed threshold (docs/tools.md).
fn fixed_mmap_threshold() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets an allocator tunable (under the allocator's own lock).
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 128 * 1024);
    }
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    fixed_mmap_threshold();
    let node = RosNode::builder("tool_server")
        .schema(ParamSchema::of::<ToolServerParams>()?)
        .build()
        .context("cannot start tool_server")?;
    // ToolParams::validate ran in params::config (ToolServerParams::check).
    let cfg: ToolServerParams = params::config(node.params())?;
    let registry = Arc::new(ToolRegistry::new(cfg.tools));
    let shared = Shared {
        ring: Arc::new(Mutex::new(FrameRing::new(
            cfg.ring_size,
            cfg.ring_max_mb << 20,
        ))),
        arrived: Arc::new(Notify::new()),
    };
    let wait = Duration::from_millis(cfg.frame_wait_ms);

    spawn_sub::<WorldDetections>(
        &node,
        topics::WORLD_DETECTIONS,
        shared.clone(),
        FrameRing::insert_detections,
    )?;
    spawn_sub::<WorldPredictions>(
        &node,
        topics::WORLD_PREDICTIONS,
        shared.clone(),
        FrameRing::insert_predictions,
    )?;
    spawn_sub::<WorldOccupancy>(
        &node,
        topics::WORLD_OCCUPANCY,
        shared.clone(),
        FrameRing::insert_occupancy,
    )?;
    spawn_sub::<WorldMap>(
        &node,
        topics::WORLD_MAP,
        shared.clone(),
        FrameRing::insert_map,
    )?;

    let call_server = node.service_server::<CallTool>(topics::CALL_TOOL)?;
    let list_server = node.service_server::<ListTools>(topics::LIST_TOOLS)?;
    {
        let node = node.clone();
        let registry = registry.clone();
        tokio::spawn(async move {
            list_server
                .serve(node.wait_for_shutdown(), |req| {
                    let resp = handle_list(&registry, &req);
                    async move { resp }
                })
                .await;
        });
    }
    tracing::info!("tool_server ready");
    // Printed for scripts and tests that wait for readiness.
    println!("tool_server ready");
    call_server
        .serve(node.wait_for_shutdown(), |req| {
            let shared = shared.clone();
            let registry = registry.clone();
            async move { call(&registry, &shared, wait, &req).await }
        })
        .await;
    Ok(())
}
