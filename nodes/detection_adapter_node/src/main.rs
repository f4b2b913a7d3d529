//! `detection_adapter` executable: DetectedObjects (+ the odometry of each message's
//! stamp for world-frame input) -> `/agent_driver/world/detections`, dropped items counted on `/diagnostics`.

use std::time::{Duration, Instant};

use agent_driver_detection_adapter::{normalise, DetectionAdapterParams, EgoPose, PoseGate};
use agent_driver_interfaces::agent_driver_msgs::msg::WorldDetections;
use agent_driver_interfaces::autoware_perception_msgs::msg::DetectedObjects;
use agent_driver_interfaces::nav_msgs::msg::Odometry;
use agent_driver_runtime::node::nanos_from_time as stamp_ns;
use agent_driver_runtime::relay::Relay;
use agent_driver_runtime::{params, qos, ParamSchema, RosNode};
use anyhow::Context as _;

/// Sleeps until `deadline`, or forever when there is none.
async fn sleep_until(deadline: Option<Instant>) {
    match deadline {
        Some(d) => tokio::time::sleep_until(d.into()).await,
        None => std::future::pending().await,
    }
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let node = RosNode::builder("detection_adapter")
        .schema(ParamSchema::of::<DetectionAdapterParams>()?)
        .build()
        .context("cannot start detection_adapter")?;
    let cfg: DetectionAdapterParams = params::config(node.params())?;
    let (limits, wait_s) = (cfg.limits(), cfg.odometry_wait);
    let (input, odom_topic, output) = (cfg.input_topic, cfg.odometry_topic, cfg.output_topic);
    let sub = node.subscription::<DetectedObjects>(&input, qos::default())?;
    let odom = node.subscription::<Odometry>(&odom_topic, qos::default())?;
    let relay = Relay::<WorldDetections>::new(&node, &output)?;

    // One task owns the gate: odometry, detections and the wait timer all go through it,
    // so a detection released by its odometry keeps the order the gate gives it.
    let mut gate = PoseGate::new(Duration::from_secs_f64(wait_s));
    let waited = relay.counter("waited_for_odometry");
    let timed_out = relay.counter("odometry_wait_timed_out");
    loop {
        let deadline = gate.next_deadline();
        let next = node.until_shutdown(async {
            tokio::select! {
                (msg, _) = odom.recv() => match EgoPose::from_odometry(&msg) {
                    Some(p) => {
                        let out = gate.on_pose(stamp_ns(&msg.header.stamp), p);
                        waited.add(out.len() as u64);
                        out
                    }
                    None => Vec::new(),
                },
                (msg, _info) = sub.recv() => gate.on_detections(msg, Instant::now()),
                _ = sleep_until(deadline) => {
                    let out = gate.expire(Instant::now());
                    timed_out.add(out.len() as u64);
                    for (msg, _) in &out {
                        tracing::warn!(
                            "no odometry at or after stamp {} within {wait_s} s; converted with the nearest known pose",
                            stamp_ns(&msg.header.stamp)
                        );
                    }
                    out
                }
            }
        });
        let Some(released) = next.await else { break };
        for (msg, pose) in released {
            let (out, drops) = normalise(&msg, pose.as_ref(), &limits);
            relay.send(out, &drops).await;
        }
    }
    Ok(())
}
