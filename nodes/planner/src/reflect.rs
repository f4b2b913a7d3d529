//! Self-reflection, as the planner calls it: `agent_driver_reflection` checks the motion
//! plan for collisions and, when it flags, optimises the waypoints (from the ego's speed,
//! [`reflect_from`]).

pub use agent_driver_reflection::{
    colliding_steps, reflect, reflect_from, ReflectionCost, ReflectionOutcome, ReflectionParams,
};
