//! `occupancy_adapter` executable: subscribes `OccupancyForecast`, publishes the normalised `WorldOccupancy`, counts dropped
//! items per reason on `/diagnostics`. The conversion is in the library.

use agent_driver_interfaces::agent_driver_msgs::msg::OccupancyForecast;
use agent_driver_interfaces::agent_driver_msgs::msg::WorldOccupancy;
use agent_driver_occupancy_adapter::{normalise, OccupancyAdapterParams};
use agent_driver_runtime::relay::run_normaliser;
use agent_driver_runtime::{params, ParamSchema, RosNode};
use anyhow::Context as _;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let node = RosNode::builder("occupancy_adapter")
        .schema(ParamSchema::of::<OccupancyAdapterParams>()?)
        .build()
        .context("cannot start occupancy_adapter")?;
    let OccupancyAdapterParams {
        input_topic: input,
        output_topic: output,
    } = params::config(node.params())?;
    run_normaliser::<OccupancyForecast, WorldOccupancy, _>(&node, &input, &output, normalise)
        .await?;
    Ok(())
}
