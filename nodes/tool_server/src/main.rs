//! `tool_server` executable: keeps a ring of the world topics' frames and serves
//! `/agent_driver/call_tool` and `/agent_driver/list_tools`.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use agent_driver_interfaces::agent_driver_msgs::msg::{
    WorldDetections, WorldMap, WorldOccupancy, WorldPredictions,
};
use agent_driver_interfaces::agent_driver_msgs::srv::{CallTool, ListTools};
use agent_driver_interfaces::RosMessage;
use agent_driver_runtime::{logging, qos, ParamSchema, ParamSpec, RosArgs, RosNode};
use agent_driver_tool_server::{handle_call, handle_list, FrameRing, Parts};
use agent_driver_tools::textframe::TextFrame;
use agent_driver_tools::{ToolParams, ToolRegistry};
use anyhow::Context as _;

type Ring = Arc<Mutex<FrameRing>>;

fn lock(r: &Ring) -> std::sync::MutexGuard<'_, FrameRing> {
    r.lock().unwrap_or_else(|p| p.into_inner())
}

/// Stores each message of `topic` into the ring under its header stamp.
fn spawn_sub<T: RosMessage>(
    node: &RosNode,
    topic: &str,
    ring: Ring,
    store: fn(&mut Parts, T),
    stamp: fn(&T) -> agent_driver_interfaces::builtin_interfaces::msg::Time,
) -> anyhow::Result<()> {
    let sub = node.subscription::<T>(topic, qos::default())?;
    let node = node.clone();
    tokio::spawn(async move {
        loop {
            let msg = tokio::select! {
                _ = node.wait_for_shutdown() => break,
                (msg, _) = sub.recv() => msg,
            };
            let s = stamp(&msg);
            store(lock(&ring).entry(&s), msg);
        }
    });
    Ok(())
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let (ros_args, _own) = RosArgs::from_env().context("bad command line")?;
    logging::try_init(&ros_args);
    let node = RosNode::builder("tool_server")
        .args(ros_args)
        .schema(
            ParamSchema::new()
                .param(ParamSpec::new("text_frame", "paper").one_of(&["paper", "rep103"]))
                .param(ParamSpec::new("ring_size", 20_i64).range_i64(1, 200))
                .param(ParamSpec::new("frame_wait_ms", 200_i64).range_i64(0, 5000))
                .param(ParamSpec::new("surrounding_half_size", 10.0).range_f64(0.5, 100.0))
                .param(ParamSpec::new("grid_offset_cells", 0.0).range_f64(0.0, 0.99))
                .param(ParamSpec::new("max_locations", 50_i64).range_i64(1, 1000))
                .param(ParamSpec::new("collision_safety_margin", 1.0).range_f64(0.0, 10.0))
                .param(ParamSpec::new("collision_require_both", false)),
        )
        .build()
        .context("cannot start tool_server")?;
    let frame: String = node.param("text_frame")?;
    let mut params = ToolParams {
        text_frame: TextFrame::parse(&frame).unwrap_or_default(),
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
    let ring: Ring = Arc::new(Mutex::new(FrameRing::new(
        node.param::<i64>("ring_size")? as usize
    )));
    let wait = Duration::from_millis(node.param::<i64>("frame_wait_ms")? as u64);

    spawn_sub::<WorldDetections>(
        &node,
        "/agent_driver/world/detections",
        ring.clone(),
        |p, m| p.detections = Some(m),
        |m| m.header.stamp.clone(),
    )?;
    spawn_sub::<WorldPredictions>(
        &node,
        "/agent_driver/world/predictions",
        ring.clone(),
        |p, m| p.predictions = Some(m),
        |m| m.header.stamp.clone(),
    )?;
    spawn_sub::<WorldOccupancy>(
        &node,
        "/agent_driver/world/occupancy",
        ring.clone(),
        |p, m| p.occupancy = Some(m),
        |m| m.header.stamp.clone(),
    )?;
    spawn_sub::<WorldMap>(
        &node,
        "/agent_driver/world/map",
        ring.clone(),
        |p, m| p.map = Some(m),
        |m| m.header.stamp.clone(),
    )?;

    let call_server = node.service_server::<CallTool>("/agent_driver/call_tool")?;
    let list_server = node.service_server::<ListTools>("/agent_driver/list_tools")?;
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
    call_server
        .serve(node.wait_for_shutdown(), |req| {
            let ring = ring.clone();
            let registry = registry.clone();
            async move {
                // bounded wait for a frame that has not arrived yet
                let deadline = Instant::now() + wait;
                loop {
                    let frame = lock(&ring).frame(&req.frame_stamp);
                    if let Some((f, problems)) = frame {
                        for p in problems {
                            tracing::warn!(
                                "frame {}.{:09}: {p}",
                                req.frame_stamp.sec,
                                req.frame_stamp.nanosec
                            );
                        }
                        return handle_call(&registry, Some(&f), &req);
                    }
                    if Instant::now() >= deadline {
                        return handle_call(&registry, None, &req);
                    }
                    tokio::time::sleep(Duration::from_millis(5)).await;
                }
            }
        })
        .await;
    Ok(())
}
