//! Shared ROS 2 runtime for agent_driver nodes (work in progress).

pub mod args;
pub mod env;
pub mod names;
pub mod params;
pub mod qos;
pub mod value;
