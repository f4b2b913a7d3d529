//! Self-reflection, as the planner calls it: collision check of the motion plan and,
//! when it flags, optimisation of the waypoints.
//!
//! This module mirrors the API of `agent_driver_reflection` (`reflect(frame, planned,
//! params) -> ReflectionOutcome`). Until that crate is part of the workspace it checks
//! only (with the tool library's `check_collision`) and leaves the waypoints as planned.

use agent_driver_tools::frame::Vec2;
use agent_driver_tools::occupancy::check_collision;
use agent_driver_tools::params::CollisionParams;
use agent_driver_tools::Frame;

/// Parameters of self-reflection.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReflectionParams {
    /// The collision check.
    pub collision: CollisionParams,
}

/// What self-reflection did.
#[derive(Clone, Debug, PartialEq)]
pub struct ReflectionOutcome {
    /// The waypoints after reflection.
    pub waypoints: [Vec2; 6],
    /// Whether the plan collided before.
    pub collided_before: bool,
    /// Whether the result still collides.
    pub collided_after: bool,
    /// Whether the waypoints were optimised.
    pub optimised: bool,
    /// Optimiser iterations.
    pub iterations: usize,
    /// Flagged waypoint indices before.
    pub colliding_steps_before: Vec<usize>,
    /// Flagged waypoint indices after.
    pub colliding_steps_after: Vec<usize>,
    /// One line for the trace.
    pub detail: String,
}

/// Checks `planned` against the frame (occupancy forecast and object boxes).
pub fn reflect(frame: &Frame, planned: &[Vec2; 6], params: &ReflectionParams) -> ReflectionOutcome {
    let report = check_collision(frame, planned, &params.collision);
    let steps: Vec<usize> = report
        .steps
        .iter()
        .filter(|s| s.flagged)
        .map(|s| s.index)
        .collect();
    let collided = !steps.is_empty();
    let detail = if collided {
        format!("collision check flags waypoints {steps:?}; no optimiser in this build")
    } else {
        "collision check: no waypoint collides".to_string()
    };
    ReflectionOutcome {
        waypoints: *planned,
        collided_before: collided,
        collided_after: collided,
        optimised: false,
        iterations: 0,
        colliding_steps_before: steps.clone(),
        colliding_steps_after: steps,
        detail,
    }
}
