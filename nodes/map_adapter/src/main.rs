//! `map_adapter` executable: subscribes `BevMap`, publishes the normalised `WorldMap`, counts dropped
//! items per reason on `/diagnostics`. The conversion is in the library.

use agent_driver_interfaces::agent_driver_msgs::msg::BevMap;
use agent_driver_interfaces::agent_driver_msgs::msg::WorldMap;
use agent_driver_map_adapter::normalise;
use agent_driver_runtime::relay::run_normaliser;
use agent_driver_runtime::{logging, ParamSchema, ParamSpec, RosArgs, RosNode};
use anyhow::Context as _;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let (ros_args, _own) = RosArgs::from_env().context("bad command line")?;
    logging::try_init(&ros_args);
    let node = RosNode::builder("map_adapter")
        .args(ros_args)
        .schema(
            ParamSchema::new()
                .param(
                    ParamSpec::new("input_topic", "/perception/map/bev").description("input topic"),
                )
                .param(
                    ParamSpec::new("output_topic", "/agent_driver/world/map")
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
