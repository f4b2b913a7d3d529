//! `tool_server` executable: keeps a ring of the world topics' frames and serves
//! `/agent_driver/call_tool` and `/agent_driver/list_tools`.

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
use agent_driver_runtime::{qos, ParamSchema, ParamSpec, RosNode};
use agent_driver_tool_server::{
    handle_call, handle_list, parts_needed, request_error, stamp_key, stamp_text, FrameRing, Lookup,
};
use agent_driver_tools::params::RangeFilter;
use agent_driver_tools::textframe::TextFrame;
use agent_driver_tools::{ToolParams, ToolRegistry};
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
        self.ring.lock().unwrap_or_else(|p| p.into_inner())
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
        .schema(
            ParamSchema::new()
                .param(ParamSpec::new("text_frame", "paper").one_of(&["paper", "rep103"]))
                .param(
                    ParamSpec::new("ring_size", 20_i64)
                        .range_i64(1, 200)
                        .description("stamps held (the oldest is evicted first)"),
                )
                .param(
                    ParamSpec::new("ring_max_mb", 100_i64)
                        .range_i64(1, 4096)
                        .description("bound on the held frames' data, MiB (oldest evicted)"),
                )
                .param(
                    ParamSpec::new("frame_wait_ms", 200_i64)
                        .range_i64(0, 5000)
                        .description("how long a call waits for its frame's parts to arrive"),
                )
                .param(ParamSpec::new("leading_half_width", 3.0).range_f64(0.1, 50.0))
                .param(ParamSpec::new("leading_length", 10.0).range_f64(0.5, 200.0))
                .param(ParamSpec::new("front_half_width", 5.0).range_f64(0.1, 50.0))
                .param(ParamSpec::new("front_length", 20.0).range_f64(0.5, 200.0))
                .param(
                    ParamSpec::new("range_filter", "any_waypoint")
                        .one_of(&["any_waypoint", "current_position"]),
                )
                .param(ParamSpec::new("surrounding_half_size", 10.0).range_f64(0.5, 100.0))
                .param(ParamSpec::new("grid_offset_cells", 0.0).range_f64(0.0, 0.99))
                .param(ParamSpec::new("max_locations", 50_i64).range_i64(1, 1000))
                .param(ParamSpec::new("collision_safety_margin", 1.0).range_f64(0.0, 10.0))
                .param(ParamSpec::new("collision_require_both", false)),
        )
        .build()
        .context("cannot start tool_server")?;
    let frame: String = node.param("text_frame")?;
    let range_filter: String = node.param("range_filter")?;
    let mut params = ToolParams {
        text_frame: TextFrame::parse(&frame).unwrap_or_default(),
        leading_half_width: node.param("leading_half_width")?,
        leading_length: node.param("leading_length")?,
        front_half_width: node.param("front_half_width")?,
        front_length: node.param("front_length")?,
        range_filter: if range_filter == "current_position" {
            RangeFilter::CurrentPosition
        } else {
            RangeFilter::AnyWaypoint
        },
        surrounding_half_size: node.param("surrounding_half_size")?,
        grid_offset_cells: node.param("grid_offset_cells")?,
        max_locations: node.param::<i64>("max_locations")? as usize,
        ..ToolParams::default()
    };
    params.collision.safety_margin = node.param("collision_safety_margin")?;
    params.collision.require_both = node.param("collision_require_both")?;
    params
        .validate()
        .map_err(anyhow::Error::msg)
        .context("bad tool parameters")?;
    let registry = Arc::new(ToolRegistry::new(params));
    let shared = Shared {
        ring: Arc::new(Mutex::new(FrameRing::new(
            node.param::<i64>("ring_size")? as usize,
            (node.param::<i64>("ring_max_mb")? as usize) << 20,
        ))),
        arrived: Arc::new(Notify::new()),
    };
    let wait = Duration::from_millis(node.param::<i64>("frame_wait_ms")? as u64);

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
