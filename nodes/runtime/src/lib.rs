//! The shared ROS 2 runtime of every agent_driver node, so that no node repeats glue.
//!
//! * [`args`]: `--ros-args` as `ros2 run` / `ros2 launch` pass it (params files, `-p`,
//!   remaps, `__ns`, `__node`, log levels); other arguments go back to the node's CLI.
//! * [`names`]: `~`, relative and remapped names resolved to absolute ones.
//! * [`params`]: a per-node schema, typed access and validation that names the parameter.
//! * [`env`]: `ROS_DOMAIN_ID`, localhost-only discovery, `RMW_IMPLEMENTATION` → service mapping.
//! * [`qos`]: presets named like ROS's.
//! * [`node`]: [`RosNode`], the DDS node (ros2-client) with its parameter
//!   services usable by `ros2 param` on either RMW, `use_sim_time` via
//!   `rosgraph_msgs/Clock`, `/rosout`, typed endpoints and service calls with timeouts.
//! * [`paths`]: where path parameter defaults live (the package's share directory or
//!   the checkout for shipped data, `$ROS_HOME/agent_driver` for state), so a node
//!   started with no arguments works from any directory.
//! * [`diagnostics`], [`shutdown`], [`logging`].
//!
//! A node's `main` looks like this:
//!
//! ```no_run
//! use std::time::Duration;
//! use agent_driver_interfaces::std_msgs::msg::String as StringMsg;
//! use agent_driver_runtime::{args::RosArgs, params::{ParamSchema, ParamSpec}, qos, RosNode};
//!
//! #[tokio::main]
//! async fn main() -> anyhow::Result<()> {
//!     // ROS arguments out, the node's own arguments (for clap) back.
//!     let (ros_args, _own_args) = RosArgs::from_env()?;
//!     let node = RosNode::builder("talker")
//!         .args(ros_args)
//!         .schema(ParamSchema::new().param(ParamSpec::new("rate_hz", 2.0).range_f64(0.1, 100.0)))
//!         .build()?; // fails here, naming the parameter, on a bad value
//!     let rate: f64 = node.param("rate_hz")?;
//!     let out = node.publisher::<StringMsg>("chatter", qos::default())?;
//!     let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate));
//!     // until SIGINT / SIGTERM; subscriptions have `recv_until_shutdown` and
//!     // `RosNode::spawn_subscriber` for the same
//!     while node.until_shutdown(tick.tick()).await.is_some() {
//!         out.publish(StringMsg { data: "hello".into() }).await?;
//!     }
//!     Ok(())
//! }
//! ```
//!
//! DDS-touching tests are `#[ignore]`d and run inside a network namespace:
//! `../shared/tools/netns-run cargo test -p agent_driver_runtime -- --ignored`.

#![warn(missing_docs)]

pub mod args;
pub mod diagnostics;
pub mod env;
pub mod error;
pub mod logging;
pub mod names;
pub mod node;
pub mod param_services;
pub mod params;
pub mod paths;
pub mod qos;
pub mod relay;
pub mod shutdown;
pub mod value;

pub use args::RosArgs;
pub use env::RosEnv;
pub use error::{CallError, NodeError, PublishError, ServeError};
pub use node::{
    RosContext, RosNode, RosNodeBuilder, RosPublisher, RosServiceClient, RosServiceServer,
    RosSubscription,
};
pub use params::{ParamSchema, ParamSpec, Params};
pub use paths::{PackageDirs, PathBase};
pub use ros2_client::ServiceMapping;
pub use shutdown::Shutdown;
pub use value::{ParamType, ParamValue};
