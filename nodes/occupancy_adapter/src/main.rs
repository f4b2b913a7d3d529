//! `occupancy_adapter` executable: subscribes `OccupancyForecast`, publishes the normalised `WorldOccupancy`, counts dropped
//! items per reason on `/diagnostics`. The conversion is in the library.

use agent_driver_interfaces::agent_driver_msgs::msg::OccupancyForecast;
use agent_driver_interfaces::agent_driver_msgs::msg::WorldOccupancy;
use agent_driver_interfaces::topics;
use agent_driver_occupancy_adapter::normalise;
use agent_driver_runtime::relay::run_normaliser;
use agent_driver_runtime::{ParamSchema, ParamSpec, RosNode};
use anyhow::Context as _;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let node = RosNode::builder("occupancy_adapter")
        .schema(
            ParamSchema::new()
                .param(ParamSpec::new("input_topic", topics::OCCUPANCY).description("input topic"))
                .param(
                    ParamSpec::new("output_topic", topics::WORLD_OCCUPANCY)
                        .description("normalised output topic"),
                ),
        )
        .build()
        .context("cannot start occupancy_adapter")?;
    let input: String = node.param("input_topic")?;
    let output: String = node.param("output_topic")?;
    run_normaliser::<OccupancyForecast, WorldOccupancy, _>(&node, &input, &output, normalise)
        .await?;
    Ok(())
}
