//! `map_adapter` executable: subscribes `BevMap`, publishes the normalised `WorldMap`, counts dropped
//! items per reason on `/diagnostics`. The conversion is in the library.

use agent_driver_interfaces::agent_driver_msgs::msg::BevMap;
use agent_driver_interfaces::agent_driver_msgs::msg::WorldMap;
use agent_driver_interfaces::topics;
use agent_driver_map_adapter::normalise;
use agent_driver_runtime::relay::run_normaliser;
use agent_driver_runtime::{ParamSchema, ParamSpec, RosNode};
use anyhow::Context as _;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let node = RosNode::builder("map_adapter")
        .schema(
            ParamSchema::new()
                .param(ParamSpec::new("input_topic", topics::BEV_MAP).description("input topic"))
                .param(
                    ParamSpec::new("output_topic", topics::WORLD_MAP)
                        .description("normalised output topic"),
                ),
        )
        .build()
        .context("cannot start map_adapter")?;
    let input: String = node.param("input_topic")?;
    let output: String = node.param("output_topic")?;
    run_normaliser::<BevMap, WorldMap, _>(&node, &input, &output, normalise).await?;
    Ok(())
}
