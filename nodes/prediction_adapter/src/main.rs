//! `prediction_adapter` executable: PredictedObjects -> `/agent_driver/world/predictions`,
//! dropped items counted on `/diagnostics`.

use agent_driver_interfaces::agent_driver_msgs::msg::WorldPredictions;
use agent_driver_interfaces::autoware_perception_msgs::msg::PredictedObjects;
use agent_driver_interfaces::topics;
use agent_driver_prediction_adapter::{normalise, Resample};
use agent_driver_runtime::relay::run_normaliser;
use agent_driver_runtime::{ParamSchema, ParamSpec, RosNode};
use anyhow::Context as _;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let node = RosNode::builder("prediction_adapter")
        .schema(
            ParamSchema::new()
                .param(ParamSpec::new("input_topic", topics::PREDICTIONS))
                .param(ParamSpec::new("output_topic", topics::WORLD_PREDICTIONS))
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
    run_normaliser::<PredictedObjects, WorldPredictions, _>(&node, &input, &output, |msg| {
        normalise(msg, &r)
    })
    .await?;
    Ok(())
}
