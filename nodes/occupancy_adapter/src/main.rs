//! `occupancy_adapter` executable: subscribes `OccupancyForecast`, publishes the normalised `WorldOccupancy`, counts dropped
//! items per reason on `/diagnostics`. The conversion is in the library.

use std::time::Duration;

use agent_driver_interfaces::agent_driver_msgs::msg::OccupancyForecast;
use agent_driver_interfaces::agent_driver_msgs::msg::WorldOccupancy;
use agent_driver_runtime::diagnostics::{Diagnostics, Level};
use agent_driver_runtime::{logging, qos, ParamSchema, ParamSpec, RosArgs, RosNode};
use anyhow::Context as _;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let (ros_args, _own) = RosArgs::from_env().context("bad command line")?;
    logging::try_init(&ros_args);
    let node = RosNode::builder("occupancy_adapter")
        .args(ros_args)
        .schema(
            ParamSchema::new()
                .param(
                    ParamSpec::new("input_topic", "/perception/occupancy/forecast")
                        .description("input topic"),
                )
                .param(
                    ParamSpec::new("output_topic", "/agent_driver/world/occupancy")
                        .description("normalised output topic"),
                ),
        )
        .build()
        .context("cannot start occupancy_adapter")?;
    let input: String = node.param("input_topic")?;
    let output: String = node.param("output_topic")?;
    let sub = node.subscription::<OccupancyForecast>(&input, qos::default())?;
    let publisher = node.publisher::<WorldOccupancy>(&output, qos::default())?;
    let diagnostics = Diagnostics::new(&node, "normalise")?;
    let converted = diagnostics.counter("converted");
    let builder = diagnostics.builder().clone();
    diagnostics.spawn_periodic(Duration::from_secs(1), || (Level::Ok, "running".into()));
    tracing::info!("occupancy_adapter: {input} -> {output}");
    loop {
        let msg = tokio::select! {
            _ = node.wait_for_shutdown() => break,
            (msg, _info) = sub.recv() => msg,
        };
        let (out, drops) = agent_driver_occupancy_adapter::normalise(&msg);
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
