//! `map_adapter` executable: subscribes `BevMap`, publishes the normalised `WorldMap`, counts dropped
//! items per reason on `/diagnostics`. The conversion is in the library.

use agent_driver_interfaces::agent_driver_msgs::msg::BevMap;
use agent_driver_interfaces::agent_driver_msgs::msg::WorldMap;
use agent_driver_map_adapter::{normalise, MapAdapterParams};
use agent_driver_runtime::relay::run_normaliser;
use agent_driver_runtime::{params, ParamSchema, RosNode};
use anyhow::Context as _;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let node = RosNode::builder("map_adapter")
        .schema(ParamSchema::of::<MapAdapterParams>()?)
        .build()
        .context("cannot start map_adapter")?;
    let MapAdapterParams {
        input_topic: input,
        output_topic: output,
    } = params::config(node.params())?;
    run_normaliser::<BevMap, WorldMap, _>(&node, &input, &output, normalise).await?;
    Ok(())
}
