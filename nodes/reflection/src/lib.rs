//! Self-reflection of the planner (the paper's third pillar): check the planned
//! trajectory for collisions with the same library code the tool-server answers
//! `check_collision_for_planned_trajectory` with, and when a waypoint collides, move the
//! waypoints away from nearby obstacles by minimising
//! `|tau - tau_hat|^2 + alpha / (sqrt(2 pi) sigma) * sum exp(-d^2 / (2 sigma^2))`
//! (the reference's cost, adopted from UniAD) with a damped Newton method, then check again.
//!
//! No DDS here; the planner calls [`reflect`] once per frame. Frames are `base_link`
//! (REP 103: x forward, y left); waypoint `i` is at `(i + 1) * 0.5` s.
//!
//! ```
//! use agent_driver_reflection::{reflect, ReflectionParams};
//! use agent_driver_tools::frame::{Frame, Object, Vec2};
//! // a parked car straight ahead, in the way of a plan that drives through it
//! let car = Object { id: 7, category: "car".into(), position: Vec2::new(6.0, 0.0), yaw: 0.0,
//!     length: 4.5, width: 1.9, velocity: Vec2::default() };
//! let frame = Frame { objects: Some(vec![car]), ..Frame::default() };
//! let plan = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0].map(|x| Vec2::new(x, 0.0));
//! let out = reflect(&frame, &plan, &ReflectionParams::default());
//! assert!(out.collided_before && out.optimised);
//! assert!(out.cost_after < out.cost_before);
//! ```

#![warn(missing_docs)]

pub mod objective;
mod solver;

use agent_driver_tools::frame::{Frame, Vec2};
use agent_driver_tools::occupancy::{check_collision, CollisionReport};
use agent_driver_tools::params::CollisionParams;
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use thiserror::Error;

pub use objective::Objective;

/// Waypoints of a plan (3 s at 0.5 s).
pub const WAYPOINTS: usize = 6;

/// Parameters of self-reflection. The defaults are the reference's batch setting (the one
/// behind its released results): sigma 1.265, alpha 7.89, filter range 5.0 m, margin 0.0.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReflectionParams {
    /// Width of the Gaussian repulsion of each obstacle cell, metres (reference 1.265).
    pub sigma: f64,
    /// Weight of the repulsion (reference 7.89); the cost uses alpha / (sqrt(2 pi) sigma).
    pub alpha: f64,
    /// Only cells within this distance of a planned waypoint repel it, metres (reference 5.0).
    pub radius_m: f64,
    /// Safety margin of the collision check, metres (reference batch 0.0); it replaces
    /// `collision.safety_margin`.
    pub margin_m: f64,
    /// Newton iterations per waypoint at most (the reference's IPOPT needed 7-23, median 10).
    pub max_iterations: usize,
    /// Newton stops when the gradient norm of a waypoint's cost is at most this.
    pub tolerance: f64,
    /// Cells under predicted object boxes repel too, besides occupied forecast cells
    /// (the reference: forecast cells only, i.e. `false`). Each cell counts once.
    pub object_cells: bool,
    /// Geometry of the collision check (ego box, thresholds, `waypoint_dt`); its
    /// `occupied_threshold` also selects the obstacle cells of the cost. `safety_margin`
    /// here is ignored in favour of `margin_m`.
    pub collision: CollisionParams,
}

impl Default for ReflectionParams {
    fn default() -> Self {
        ReflectionParams {
            sigma: 1.265,
            alpha: 7.89,
            radius_m: 5.0,
            margin_m: 0.0,
            max_iterations: 30,
            tolerance: 1e-8,
            object_cells: true,
            collision: CollisionParams {
                safety_margin: 0.0,
                ..CollisionParams::default()
            },
        }
    }
}

/// A parameter of [`ReflectionParams`] that cannot be used.
#[derive(Clone, Debug, Error, PartialEq)]
#[error("reflection parameter {name} must be {want}, got {got}")]
pub struct ReflectionError {
    /// Field name, dotted for nested fields.
    pub name: &'static str,
    /// What would be accepted.
    pub want: &'static str,
    /// The value given.
    pub got: String,
}

impl ReflectionParams {
    /// Checks every value, naming the first unusable one.
    ///
    /// ```
    /// let p = agent_driver_reflection::ReflectionParams { sigma: 0.0, ..Default::default() };
    /// assert_eq!(p.validate().unwrap_err().name, "sigma");
    /// ```
    pub fn validate(&self) -> Result<(), ReflectionError> {
        let c = &self.collision;
        let ranges: [(&'static str, f64, f64, f64, &'static str); 9] = [
            ("sigma", self.sigma, 1e-3, 1e3, "in [0.001, 1000] m"),
            ("alpha", self.alpha, 0.0, 1e6, "in [0, 1e6]"),
            ("radius_m", self.radius_m, 1e-3, 1e3, "in [0.001, 1000] m"),
            ("margin_m", self.margin_m, 0.0, 1e3, "in [0, 1000] m"),
            ("tolerance", self.tolerance, 1e-15, 1.0, "in [1e-15, 1]"),
            (
                "collision.ego_length",
                c.ego_length,
                1e-3,
                1e3,
                "in [0.001, 1000] m",
            ),
            (
                "collision.ego_width",
                c.ego_width,
                1e-3,
                1e3,
                "in [0.001, 1000] m",
            ),
            (
                "collision.waypoint_dt",
                c.waypoint_dt,
                1e-3,
                1e3,
                "in [0.001, 1000] s",
            ),
            (
                "collision.ego_centre_forward_offset",
                c.ego_centre_forward_offset,
                -1e3,
                1e3,
                "in [-1000, 1000] m",
            ),
        ];
        for (name, v, lo, hi, want) in ranges {
            if !(lo..=hi).contains(&v) {
                return Err(ReflectionError {
                    name,
                    want,
                    got: v.to_string(),
                });
            }
        }
        if !(0.0..1.0).contains(&c.occupied_threshold) {
            return Err(ReflectionError {
                name: "collision.occupied_threshold",
                want: "in [0, 1)",
                got: c.occupied_threshold.to_string(),
            });
        }
        if self.max_iterations == 0 || self.max_iterations > 10_000 {
            return Err(ReflectionError {
                name: "max_iterations",
                want: "in 1..=10000",
                got: self.max_iterations.to_string(),
            });
        }
        Ok(())
    }

    /// The parameters the collision check runs with (`margin_m` as its safety margin).
    pub fn check_params(&self) -> CollisionParams {
        CollisionParams {
            safety_margin: self.margin_m,
            ..self.collision.clone()
        }
    }
}

/// What self-reflection did with one plan.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReflectionOutcome {
    /// The plan to use: the input unchanged unless `optimised`.
    pub waypoints: [Vec2; WAYPOINTS],
    /// Whether the input collided (or could not be checked: see `checked`).
    pub collided_before: bool,
    /// Whether `waypoints` collide (equals `collided_before` when not optimised).
    pub collided_after: bool,
    /// Whether `waypoints` come from the optimisation.
    pub optimised: bool,
    /// Newton iterations of the slowest waypoint (0 when not optimised).
    pub iterations: usize,
    /// Indices (from 0) of the colliding input waypoints.
    pub colliding_steps_before: Vec<usize>,
    /// Indices (from 0) of the colliding output waypoints.
    pub colliding_steps_after: Vec<usize>,
    /// One line for the trace: what was found and done, and why.
    pub detail: String,
    /// Whether the check ran: finite waypoints, usable parameters, and an occupancy
    /// forecast or detections to check against. A plan that could not be checked for
    /// bad input is reported as colliding, so it is never taken as clear.
    pub checked: bool,
    /// Every waypoint's Newton iteration met the tolerance (true when not optimised).
    pub converged: bool,
    /// Obstacle cells in the cost, summed over waypoints (0 when not optimised).
    pub obstacle_cells: usize,
    /// Cost of the input (0 when not optimised).
    pub cost_before: f64,
    /// Cost of `waypoints` (0 when not optimised).
    pub cost_after: f64,
}

impl ReflectionOutcome {
    fn kept(planned: &[Vec2; WAYPOINTS], collided: Vec<usize>, detail: String) -> Self {
        ReflectionOutcome {
            waypoints: *planned,
            collided_before: !collided.is_empty(),
            collided_after: !collided.is_empty(),
            optimised: false,
            iterations: 0,
            colliding_steps_before: collided.clone(),
            colliding_steps_after: collided,
            detail,
            checked: true,
            converged: true,
            obstacle_cells: 0,
            cost_before: 0.0,
            cost_after: 0.0,
        }
    }
}

fn flagged(report: &CollisionReport) -> Vec<usize> {
    report
        .steps
        .iter()
        .filter(|s| s.flagged)
        .map(|s| s.index)
        .collect()
}

/// Why each flagged waypoint collides, for the detail line ("2 (occupied cells, object
/// 7)"); waypoints are counted from 1 in text, as in the paper's prompts and the tools.
fn reasons(report: &CollisionReport) -> String {
    let mut parts = Vec::new();
    for s in report.steps.iter().filter(|s| s.flagged) {
        let mut why = Vec::new();
        if s.occupied_cells > 0 {
            why.push(format!("{} occupied cells", s.occupied_cells));
        }
        for id in &s.objects {
            why.push(format!("object {id}"));
        }
        parts.push(format!("{} ({})", s.index + 1, why.join(", ")));
    }
    parts.join("; ")
}

/// Checks `planned` against `frame` and, when a waypoint collides, optimises the waypoints
/// away from nearby obstacle cells and checks the result again. Never panics: bad input
/// gives an outcome whose `detail` says what was wrong.
///
/// ```
/// use agent_driver_reflection::{reflect, ReflectionParams};
/// use agent_driver_tools::frame::{Frame, Vec2};
/// let plan = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0].map(|x| Vec2::new(x, 0.0));
/// let out = reflect(&Frame::default(), &plan, &ReflectionParams::default());
/// assert!(!out.collided_before && !out.optimised && !out.checked);
/// assert_eq!(out.waypoints, plan);
/// ```
pub fn reflect(
    frame: &Frame,
    planned: &[Vec2; WAYPOINTS],
    params: &ReflectionParams,
) -> ReflectionOutcome {
    if let Err(e) = params.validate() {
        let mut out = ReflectionOutcome::kept(
            planned,
            (0..WAYPOINTS).collect(),
            format!("not checked: {e}"),
        );
        out.checked = false;
        return out;
    }
    let bad: Vec<usize> = (0..WAYPOINTS)
        .filter(|i| !planned[*i].is_finite())
        .collect();
    if !bad.is_empty() {
        let mut out = ReflectionOutcome::kept(
            planned,
            bad.clone(),
            format!("not checked: waypoints {bad:?} are not finite numbers"),
        );
        out.checked = false;
        return out;
    }

    let check = params.check_params();
    let before = check_collision(frame, planned, &check);
    let steps_before = flagged(&before);
    if steps_before.is_empty() {
        let mut out = if !before.occupancy_checked && !before.objects_checked {
            let mut o = ReflectionOutcome::kept(
                planned,
                Vec::new(),
                "not checked: the frame has no occupancy forecast and no detections".into(),
            );
            o.checked = false;
            o
        } else {
            ReflectionOutcome::kept(planned, Vec::new(), "no collision: plan kept".into())
        };
        out.detail.push_str(&missing(&before));
        return out;
    }
    let why = reasons(&before);

    let objective = Objective::new(frame, planned, params);
    let cells = objective.obstacle_count();
    if cells == 0 {
        let mut out = ReflectionOutcome::kept(
            planned,
            steps_before,
            format!(
                "collision at waypoint {why}, but no obstacle cell lies within {} m of any waypoint: plan kept",
                params.radius_m
            ),
        );
        out.detail.push_str(&missing(&before));
        return out;
    }

    let settings = solver::Settings {
        max_iterations: params.max_iterations,
        tolerance: params.tolerance,
        max_step: params.sigma,
    };
    let mut waypoints = *planned;
    let mut iterations = 0;
    let mut converged = true;
    for (i, w) in waypoints.iter_mut().enumerate() {
        let r = solver::minimise_block(&objective, i, &settings);
        // the line search only accepts finite points of lower cost; keep the guard anyway
        if r.point.x.is_finite() && r.point.y.is_finite() {
            *w = Vec2::new(r.point.x, r.point.y);
        }
        iterations = iterations.max(r.iterations);
        converged &= r.converged;
    }
    let cost_before = objective.value(planned);
    let cost_after = objective.value(&waypoints);
    let after = check_collision(frame, &waypoints, &check);
    let steps_after = flagged(&after);
    let shift = planned
        .iter()
        .zip(&waypoints)
        .map(|(a, b)| Vector2::new(a.x - b.x, a.y - b.y).norm())
        .fold(0.0, f64::max);
    let mut detail = format!(
        "collision at waypoint {why}; optimised over {cells} obstacle cells in {iterations} Newton iterations{} (cost {cost_before:.3} -> {cost_after:.3}, largest shift {shift:.2} m); ",
        if converged { "" } else { " without converging" },
    );
    if steps_after.is_empty() {
        detail.push_str("optimised plan is clear");
    } else {
        detail.push_str(&format!(
            "optimised plan still collides at waypoint {}",
            reasons(&after)
        ));
    }
    detail.push_str(&missing(&before));
    ReflectionOutcome {
        waypoints,
        collided_before: true,
        collided_after: !steps_after.is_empty(),
        optimised: true,
        iterations,
        colliding_steps_before: steps_before,
        colliding_steps_after: steps_after,
        detail,
        checked: true,
        converged,
        obstacle_cells: cells,
        cost_before,
        cost_after,
    }
}

/// The waypoints (indices from 0) that [`reflect`]'s collision check flags in `planned`:
/// the same check, margin and geometry. Every waypoint when `params` are unusable, the
/// non-finite ones when some are not finite (so a plan that cannot be checked is never
/// taken as clear), none when the frame has neither forecast nor detections.
///
/// ```
/// use agent_driver_reflection::{colliding_steps, ReflectionParams};
/// use agent_driver_tools::frame::{Frame, Object, Vec2};
/// let car = Object { id: 7, category: "car".into(), position: Vec2::new(6.0, 0.0), yaw: 0.0,
///     length: 4.5, width: 1.9, velocity: Vec2::default() };
/// let frame = Frame { objects: Some(vec![car]), ..Frame::default() };
/// let plan = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0].map(|x| Vec2::new(x, 0.0));
/// assert_eq!(colliding_steps(&frame, &plan, &ReflectionParams::default()), vec![1, 2, 3, 4, 5]);
/// ```
pub fn colliding_steps(
    frame: &Frame,
    planned: &[Vec2; WAYPOINTS],
    params: &ReflectionParams,
) -> Vec<usize> {
    if params.validate().is_err() {
        return (0..WAYPOINTS).collect();
    }
    let bad: Vec<usize> = (0..WAYPOINTS)
        .filter(|i| !planned[*i].is_finite())
        .collect();
    if !bad.is_empty() {
        return bad;
    }
    flagged(&check_collision(frame, planned, &params.check_params()))
}

/// " (no occupancy forecast in this frame)" and the like, or "".
fn missing(report: &CollisionReport) -> String {
    match (report.occupancy_checked, report.objects_checked) {
        (true, false) => " (no detections in this frame)".into(),
        (false, true) => " (no occupancy forecast in this frame)".into(),
        _ => String::new(),
    }
}
