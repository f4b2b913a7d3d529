//! `prediction_adapter` executable: PredictedObjects -> `/agent_driver/world/predictions`,
//! dropped items counted on `/diagnostics`.

use std::time::Duration;

use agent_driver_interfaces::agent_driver_msgs::msg::WorldPredictions;
use agent_driver_interfaces::autoware_perception_msgs::msg::PredictedObjects;
use agent_driver_prediction_adapter::{normalise, Resample};
use agent_driver_runtime::diagnostics::{Diagnostics, Level};
use agent_driver_runtime::{logging, qos, ParamSchema, ParamSpec, RosArgs, RosNode};
use anyhow::Context as _;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let (ros_args, _own) = RosArgs::from_env().context("bad command line")?;
    logging::try_init(&ros_args);
    let node = RosNode::builder("prediction_adapter")
        .args(ros_args)
        .schema(
            ParamSchema::new()
                .param(ParamSpec::new(
                    "input_topic",
                    "/perception/object_recognition/objects",
                ))
                .param(ParamSpec::new(
                    "output_topic",
                    "/agent_driver/world/predictions",
                ))
                .param(ParamSpec::new("resample_dt", 0.5).range_f64(0.05, 5.0))
                .param(ParamSpec::new("max_steps", 12_i64).range_i64(1, 100))
                .param(ParamSpec::new("max_range", 200.0).range_f64(1.0, 10000.0)),
        )
        .build()
        .context("cannot start prediction_adapter")?;
    let input: String = node.param("input_topic")?;
    let output: String = node.param("output_topic")?;
    let max_steps: i64 = node.param("max_steps")?;
    let r = Resample {
        dt: node.param("resample_dt")?,
        max_steps: max_steps as usize,
        max_range: node.param("max_range")?,
    };
    let sub = node.subscription::<PredictedObjects>(&input, qos::default())?;
    let publisher = node.publisher::<WorldPredictions>(&output, qos::default())?;
    let diagnostics = Diagnostics::new(&node, "normalise")?;
    let builder = diagnostics.builder().clone();
    let converted = diagnostics.counter("converted");
    diagnostics.spawn_periodic(Duration::from_secs(1), || (Level::Ok, "running".into()));
    loop {
        let msg = tokio::select! {
            _ = node.wait_for_shutdown() => break,
            (msg, _info) = sub.recv() => msg,
        };
        let (out, drops) = normalise(&msg, &r);
        for (reason, n) in &drops {
            builder.counter(&format!("dropped_{reason}")).add(*n);
            tracing::warn!("dropped {n} item(s): {reason}");
        }
        converted.inc();
        if let Err(e) = publisher.publish(out).await {
            tracing::warn!("publish on {output}: {e}");
        }
    }
    Ok(())
}
