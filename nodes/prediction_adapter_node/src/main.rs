//! `prediction_adapter` executable: PredictedObjects -> `/agent_driver/world/predictions`,
//! dropped items counted on `/diagnostics`.

use agent_driver_interfaces::agent_driver_msgs::msg::WorldPredictions;
use agent_driver_interfaces::autoware_perception_msgs::msg::PredictedObjects;
use agent_driver_prediction_adapter::{normalise, PredictionAdapterParams};
use agent_driver_runtime::relay::run_normaliser;
use agent_driver_runtime::{params, ParamSchema, RosNode};
use anyhow::Context as _;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let node = RosNode::builder("prediction_adapter")
        .schema(ParamSchema::of::<PredictionAdapterParams>()?)
        .build()
        .context("cannot start prediction_adapter")?;
    let cfg: PredictionAdapterParams = params::config(node.params())?;
    let r = cfg.resample();
    let (input, output) = (cfg.input_topic, cfg.output_topic);
    run_normaliser::<PredictedObjects, WorldPredictions, _>(&node, &input, &output, |msg| {
        normalise(msg, &r)
    })
    .await?;
    Ok(())
}
