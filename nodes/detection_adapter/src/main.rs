//! `detection_adapter` executable: DetectedObjects (+ the odometry of each message's
//! stamp for world-frame input) -> `/agent_driver/world/detections`, dropped items counted on `/diagnostics`.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use agent_driver_detection_adapter::{normalise, EgoPose, Limits, PoseHistory};
use agent_driver_interfaces::agent_driver_msgs::msg::WorldDetections;
use agent_driver_interfaces::autoware_perception_msgs::msg::DetectedObjects;
use agent_driver_interfaces::nav_msgs::msg::Odometry;
use agent_driver_runtime::diagnostics::{Diagnostics, Level};
use agent_driver_runtime::node::nanos_from_time as stamp_ns;
use agent_driver_runtime::{logging, qos, ParamSchema, ParamSpec, RosArgs, RosNode};
use anyhow::Context as _;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let (ros_args, _own) = RosArgs::from_env().context("bad command line")?;
    logging::try_init(&ros_args);
    let node = RosNode::builder("detection_adapter")
        .args(ros_args)
        .schema(
            ParamSchema::new()
                .param(ParamSpec::new(
                    "input_topic",
                    "/perception/object_recognition/detection/objects",
                ))
                .param(ParamSpec::new(
                    "odometry_topic",
                    "/localization/kinematic_state",
                ))
                .param(ParamSpec::new(
                    "output_topic",
                    "/agent_driver/world/detections",
                ))
                .param(ParamSpec::new("max_dimension", 30.0).range_f64(0.1, 1000.0))
                .param(ParamSpec::new("max_range", 200.0).range_f64(1.0, 10000.0)),
        )
        .build()
        .context("cannot start detection_adapter")?;
    let input: String = node.param("input_topic")?;
    let odom_topic: String = node.param("odometry_topic")?;
    let output: String = node.param("output_topic")?;
    let limits = Limits {
        max_dimension: node.param("max_dimension")?,
        max_range: node.param("max_range")?,
    };
    let sub = node.subscription::<DetectedObjects>(&input, qos::default())?;
    let odom = node.subscription::<Odometry>(&odom_topic, qos::default())?;
    let publisher = node.publisher::<WorldDetections>(&output, qos::default())?;
    let diagnostics = Diagnostics::new(&node, "normalise")?;
    let builder = diagnostics.builder().clone();
    let converted = diagnostics.counter("converted");
    diagnostics.spawn_periodic(Duration::from_secs(1), || (Level::Ok, "running".into()));

    let ego: Arc<Mutex<PoseHistory>> = Arc::default();
    {
        let ego = ego.clone();
        let node = node.clone();
        tokio::spawn(async move {
            loop {
                let msg = tokio::select! {
                    _ = node.wait_for_shutdown() => break,
                    (msg, _) = odom.recv() => msg,
                };
                if let Some(p) = EgoPose::from_odometry(&msg) {
                    ego.lock()
                        .unwrap_or_else(|p| p.into_inner())
                        .insert(stamp_ns(&msg.header.stamp), p);
                }
            }
        });
    }
    loop {
        let msg = tokio::select! {
            _ = node.wait_for_shutdown() => break,
            (msg, _info) = sub.recv() => msg,
        };
        let pose = ego
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .at(stamp_ns(&msg.header.stamp));
        let (out, drops) = normalise(&msg, pose.as_ref(), &limits);
        for (reason, n) in &drops {
            builder.counter(&format!("dropped_{reason}")).add(*n);
            tracing::warn!("dropped {n} object(s): {reason}");
        }
        converted.inc();
        if let Err(e) = publisher.publish(out).await {
            tracing::warn!("publish on {output}: {e}");
        }
    }
    Ok(())
}
