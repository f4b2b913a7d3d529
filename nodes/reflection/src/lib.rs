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

pub mod coupled;
pub mod objective;
mod solver;

use agent_driver_tools::frame::{Frame, Vec2};
use agent_driver_tools::occupancy::{check_collision, CollisionReport};
use agent_driver_tools::params::CollisionParams;
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use thiserror::Error;

pub use coupled::Coupled;
pub use objective::Objective;

/// Waypoints of a plan (3 s at 0.5 s).
pub const WAYPOINTS: usize = 6;

/// Which cost self-reflection minimises.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReflectionCost {
    /// The reference's (UniAD's): tracking plus repulsion, each waypoint on its own.
    Reference,
    /// The whole trajectory at once, with acceleration, jerk, reversal and off-road terms
    /// that couple neighbouring waypoints ([`Coupled`]).
    #[default]
    Coupled,
}

impl ReflectionCost {
    /// The name in YAML / JSON (`reference`, `coupled`).
    pub fn as_str(self) -> &'static str {
        match self {
            ReflectionCost::Reference => "reference",
            ReflectionCost::Coupled => "coupled",
        }
    }
}

/// Parameters of self-reflection. The repulsion's defaults are the reference's batch
/// setting (the one behind its released results): sigma 1.265, alpha 7.89, filter range
/// 5.0 m, margin 0.0; the coupled cost's weights are tuned on `bags/val` and
/// `bags/val_extra` (docs/reflection.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReflectionParams {
    /// The cost to minimise: `coupled` (default) or `reference`.
    pub cost: ReflectionCost,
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
    /// Coupled: weight of the deviation from the planned waypoint along the planned
    /// direction, 1/m^2 (cheap: braking along the path is the first resort).
    pub track_along: f64,
    /// Coupled: weight of the deviation across the planned direction, 1/m^2.
    pub track_lateral: f64,
    /// Coupled: weight of the deviation along the planned direction when the waypoint is
    /// *ahead* of the planned one, 1/m^2: escaping an obstacle by speeding up costs what
    /// swerving does, not what braking does.
    pub track_ahead: f64,
    /// Coupled: weight of |a_t|^2, the step sequence's acceleration (s^4/m^2).
    pub accel_weight: f64,
    /// Coupled: weight of |j_t|^2, the step sequence's jerk (s^6/m^2).
    pub jerk_weight: f64,
    /// Coupled: |a_t| beyond this (m/s^2) pays `limit_weight` per (m/s^2)^2; below the
    /// plausibility limit (4 m/s^2) for a margin.
    pub accel_comfort: f64,
    /// Coupled: |j_t| beyond this (m/s^3) pays `limit_weight` per (m/s^3)^2; below the
    /// plausibility limit (10 m/s^3).
    pub jerk_comfort: f64,
    /// Coupled: weight of the hinges beyond `accel_comfort` and `jerk_comfort`.
    pub limit_weight: f64,
    /// Coupled: weight of the hinges on a step against the planned direction and on a
    /// waypoint more than 0.5 m behind the ego, 1/m^2.
    pub reverse_weight: f64,
    /// Coupled: weight of each non-drivable map cell's Gaussian repulsion (width `sigma`);
    /// 0 turns the term off.
    pub drivable_weight: f64,
    /// Coupled: non-drivable cells within this distance of a planned waypoint repel it, m.
    pub drivable_radius_m: f64,
    /// Coupled: when the optimised plan still collides, re-solve from it this many times
    /// more, the repulsion weight multiplied by `retry_factor` each time.
    pub retries: usize,
    /// Coupled: the gap ahead the optimisation aims for, metres: it re-solves (up to
    /// `retries`) while the result is flagged by the collision check with the ego box
    /// reaching this much further forward, so a plan does not stop a hair behind where the
    /// forecast puts the car ahead (which may brake harder than forecast). The plan is
    /// still judged by the check itself; 0 aims for that alone.
    pub clearance_m: f64,
    /// Coupled: factor on the repulsion weight per retry.
    pub retry_factor: f64,
    /// Geometry of the collision check (ego box, thresholds, `waypoint_dt`); its
    /// `occupied_threshold` also selects the obstacle cells of the cost. `safety_margin`
    /// here is ignored in favour of `margin_m`.
    pub collision: CollisionParams,
}

impl Default for ReflectionParams {
    fn default() -> Self {
        ReflectionParams {
            cost: ReflectionCost::Coupled,
            track_along: 0.1,
            track_lateral: 8.0,
            track_ahead: 2.0,
            accel_weight: 0.05,
            jerk_weight: 0.002,
            accel_comfort: 3.0,
            jerk_comfort: 7.0,
            limit_weight: 20.0,
            reverse_weight: 100.0,
            drivable_weight: 0.0,
            drivable_radius_m: 2.0,
            retries: 3,
            clearance_m: 4.0,
            retry_factor: 3.0,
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
        let coupled: [(&'static str, f64, f64, f64, &'static str); 14] = [
            ("track_along", self.track_along, 1e-6, 1e6, "in [1e-6, 1e6]"),
            ("track_ahead", self.track_ahead, 1e-6, 1e6, "in [1e-6, 1e6]"),
            (
                "track_lateral",
                self.track_lateral,
                1e-6,
                1e6,
                "in [1e-6, 1e6]",
            ),
            ("accel_weight", self.accel_weight, 0.0, 1e6, "in [0, 1e6]"),
            ("jerk_weight", self.jerk_weight, 0.0, 1e6, "in [0, 1e6]"),
            (
                "accel_comfort",
                self.accel_comfort,
                0.0,
                100.0,
                "in [0, 100] m/s^2",
            ),
            (
                "jerk_comfort",
                self.jerk_comfort,
                0.0,
                1000.0,
                "in [0, 1000] m/s^3",
            ),
            ("limit_weight", self.limit_weight, 0.0, 1e6, "in [0, 1e6]"),
            (
                "reverse_weight",
                self.reverse_weight,
                0.0,
                1e6,
                "in [0, 1e6]",
            ),
            (
                "drivable_weight",
                self.drivable_weight,
                0.0,
                1e6,
                "in [0, 1e6]",
            ),
            (
                "drivable_radius_m",
                self.drivable_radius_m,
                1e-3,
                1e3,
                "in [0.001, 1000] m",
            ),
            ("retry_factor", self.retry_factor, 1.0, 1e3, "in [1, 1000]"),
            ("retries", self.retries as f64, 0.0, 10.0, "in 0..=10"),
            ("clearance_m", self.clearance_m, 0.0, 10.0, "in [0, 10] m"),
        ];
        for (name, v, lo, hi, want) in ranges.into_iter().chain(coupled) {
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

    /// These parameters with the ego box reaching `clearance_m` further forward: the
    /// gap ahead the coupled stages (and the planner's braking candidate) aim for. Plans
    /// are still judged by `self`'s own check.
    ///
    /// ```
    /// let p = agent_driver_reflection::ReflectionParams::default();
    /// let aim = p.with_gap_ahead();
    /// assert_eq!(aim.collision.ego_length, p.collision.ego_length + p.clearance_m);
    /// ```
    pub fn with_gap_ahead(&self) -> ReflectionParams {
        let mut q = self.clone();
        q.collision.ego_length += self.clearance_m;
        q.collision.ego_centre_forward_offset += self.clearance_m / 2.0;
        q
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
    /// Cost of `waypoints` (0 when not optimised). The coupled cost's figures are at the
    /// last stage's repulsion weight.
    pub cost_after: f64,
    /// The cost that was minimised.
    pub cost: ReflectionCost,
    /// Solves run: 1, plus the coupled cost's retries at a raised repulsion weight (0 when
    /// not optimised).
    pub stages: usize,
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
            cost: ReflectionCost::Reference,
            stages: 0,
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

/// [`reflect_from`] with the start speed read off the plan: |tau_1| / DT (the speed of its
/// first step).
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
    let dt = params.collision.waypoint_dt;
    let speed = planned[0].x.hypot(planned[0].y) / dt;
    reflect_from(frame, planned, speed, params)
}

/// Checks `planned` against `frame` and, when a waypoint collides, optimises the waypoints
/// away from nearby obstacle cells with `params.cost` and checks the result again; the
/// ego moves at `start_speed` m/s along x now (the coupled cost's acceleration starts
/// from it). Never panics, never loops on NaN: bad input gives an outcome whose `detail`
/// says what was wrong, and the waypoints are always the input or finite.
///
/// ```
/// use agent_driver_reflection::{reflect_from, ReflectionParams};
/// use agent_driver_tools::frame::{Frame, Object, Vec2};
/// // 8 m/s straight into a car parked 18 m ahead: the coupled cost brakes behind it
/// let car = Object { id: 7, category: "car".into(), position: Vec2::new(18.0, 0.0), yaw: 0.0,
///     length: 4.5, width: 1.9, velocity: Vec2::default() };
/// let frame = Frame { objects: Some(vec![car]), ..Frame::default() };
/// let plan: [Vec2; 6] = std::array::from_fn(|i| Vec2::new(4.0 * (i + 1) as f64, 0.0));
/// let out = reflect_from(&frame, &plan, 8.0, &ReflectionParams::default());
/// assert!(out.collided_before && out.optimised && !out.collided_after, "{}", out.detail);
/// assert!(out.waypoints[5].x < 14.0 && out.waypoints[5].y.abs() < 0.5, "{:?}", out.waypoints);
/// ```
pub fn reflect_from(
    frame: &Frame,
    planned: &[Vec2; WAYPOINTS],
    start_speed: f64,
    params: &ReflectionParams,
) -> ReflectionOutcome {
    let mut out = reflect_inner(frame, planned, start_speed, params);
    out.cost = params.cost;
    out
}

fn reflect_inner(
    frame: &Frame,
    planned: &[Vec2; WAYPOINTS],
    start_speed: f64,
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

    match params.cost {
        ReflectionCost::Reference => reference(frame, planned, params, &before, steps_before, why),
        ReflectionCost::Coupled => coupled(
            frame,
            planned,
            start_speed,
            params,
            &before,
            steps_before,
            why,
        ),
    }
}

/// The reference's optimisation of a flagged plan, waypoint by waypoint.
fn reference(
    frame: &Frame,
    planned: &[Vec2; WAYPOINTS],
    params: &ReflectionParams,
    before: &CollisionReport,
    steps_before: Vec<usize>,
    why: String,
) -> ReflectionOutcome {
    let check = params.check_params();
    let objective = Objective::new(frame, planned, params);
    let cells = objective.obstacle_count();
    if cells == 0 {
        return no_obstacle_cells(planned, steps_before, &why, params, before);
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
    let shift = largest_shift(planned, &waypoints);
    let mut detail = format!(
        "collision at waypoint {why}; optimised over {cells} obstacle cells in {iterations} Newton iterations{} (cost {cost_before:.3} -> {cost_after:.3}, largest shift {shift:.2} m); ",
        if converged { "" } else { " without converging" },
    );
    detail.push_str(&after_verdict(&after, before));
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
        cost: ReflectionCost::Reference,
        stages: 1,
    }
}

/// Decelerations (m/s^2) of the braked starts the coupled solver may begin from.
const BRAKING_STARTS: [f64; 3] = [1.0, 2.0, 3.0];

/// `planned`'s path driven from `speed` with a constant deceleration `decel` (stopping
/// where the speed reaches 0), never ahead of the plan's own progress along the path.
fn retimed(
    planned: &[Vec2; WAYPOINTS],
    speed: f64,
    decel: f64,
    dt: f64,
) -> [Vector2<f64>; WAYPOINTS] {
    let pts: Vec<Vector2<f64>> = std::iter::once(Vector2::zeros())
        .chain(planned.iter().map(|p| Vector2::new(p.x, p.y)))
        .collect();
    let lengths: Vec<f64> = pts.windows(2).map(|w| (w[1] - w[0]).norm()).collect();
    let v0 = if speed.is_finite() {
        speed.max(0.0)
    } else {
        0.0
    };
    let stop = v0 / decel;
    let mut along = 0.0;
    std::array::from_fn(|i| {
        along += lengths[i];
        let t = (i + 1) as f64 * dt;
        let tb = t.min(stop);
        let s = (v0 * tb - 0.5 * decel * tb * tb).min(along);
        // the point at arc length s along the polyline
        let mut rest = s;
        for (k, l) in lengths.iter().enumerate() {
            if rest <= *l {
                return if *l > 0.0 {
                    pts[k] + (pts[k + 1] - pts[k]) * (rest / l)
                } else {
                    pts[k]
                };
            }
            rest -= l;
        }
        pts[WAYPOINTS]
    })
}

/// The coupled optimisation of a flagged plan: all waypoints at once, re-solved at a raised
/// repulsion weight while the result still collides (`retries`).
fn coupled(
    frame: &Frame,
    planned: &[Vec2; WAYPOINTS],
    start_speed: f64,
    params: &ReflectionParams,
    before: &CollisionReport,
    steps_before: Vec<usize>,
    why: String,
) -> ReflectionOutcome {
    let check = params.check_params();
    // what the stages aim for: clear with a gap of `clearance_m` ahead of the ego box
    let aim = params.with_gap_ahead().check_params();
    let mut objective = Coupled::new(frame, planned, start_speed, params);
    let cells = objective.obstacle_count();
    if cells == 0 {
        return no_obstacle_cells(planned, steps_before, &why, params, before);
    }
    let settings = solver::Settings {
        max_iterations: params.max_iterations,
        tolerance: params.tolerance,
        // braking moves late waypoints several metres: a longer trust bound than the
        // reference's, still on the Gaussians' scale
        max_step: 2.0 * params.sigma,
    };
    // the solver starts from the plan or from its path braked at a constant deceleration,
    // whichever costs least: from inside an obstacle the descent may otherwise settle on
    // a swerve where braking along the path is cheaper (a human brakes before swerving)
    let mut x = objective.targets();
    let mut best = objective.value_at(&x);
    for decel in BRAKING_STARTS {
        let braked = retimed(planned, start_speed, decel, params.collision.waypoint_dt);
        let v = objective.value_at(&braked);
        if v < best {
            (x, best) = (braked, v);
        }
    }
    let (mut iterations, mut converged, mut stages) = (0, true, 0);
    let mut scale = 1.0;
    let mut waypoints = *planned;
    let mut steps_after = steps_before.clone();
    for stage in 0..=params.retries {
        if stage > 0 {
            scale *= params.retry_factor;
            objective.set_repulsion_scale(scale);
            objective.regather(frame, &waypoints, params);
            // from the last point, unless the raised weight makes it dearer than the
            // input (so the reported cost never rises above the input's)
            let start = objective.targets();
            if objective.value_at(&start) < objective.value_at(&x) {
                x = start;
            }
        }
        let r = solver::minimise_full(&objective, x, &settings);
        stages += 1;
        iterations += r.iterations;
        converged = r.converged;
        if !r.point.iter().all(|p| p.x.is_finite() && p.y.is_finite()) {
            break;
        }
        x = r.point;
        let candidate = x.map(|p| Vec2::new(p.x, p.y));
        let steps = flagged(&check_collision(frame, &candidate, &check));
        // a later stage that pushes a clear plan into a collision does not replace it
        if !(steps_after.is_empty() && !steps.is_empty() && stage > 0) {
            waypoints = candidate;
            steps_after = steps;
        }
        if steps_after.is_empty()
            && (params.clearance_m <= 0.0
                || flagged(&check_collision(frame, &waypoints, &aim)).is_empty())
        {
            break;
        }
    }
    let optimised = stages > 0 && waypoints != *planned;
    if !optimised {
        let mut out = ReflectionOutcome::kept(
            planned,
            steps_before,
            format!("collision at waypoint {why}; the coupled optimisation found no better plan: plan kept"),
        );
        out.detail.push_str(&missing(before));
        return out;
    }
    let cost_before = objective.value(planned);
    let cost_after = objective.value(&waypoints);
    let after = check_collision(frame, &waypoints, &check);
    let shift = largest_shift(planned, &waypoints);
    let off_road = objective.off_road_count();
    let mut detail = format!(
        "collision at waypoint {why}; coupled optimisation over {cells} obstacle cells{} in {iterations} Newton iterations{}, {stages} stage{}{} (cost {cost_before:.3} -> {cost_after:.3}, largest shift {shift:.2} m); ",
        if off_road > 0 { format!(" and {off_road} off-road cells") } else { String::new() },
        if converged { "" } else { " without converging" },
        if stages == 1 { "" } else { "s" },
        if stages > 1 { format!(" (repulsion x{scale})") } else { String::new() },
    );
    detail.push_str(&after_verdict(&after, before));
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
        cost: ReflectionCost::Coupled,
        stages,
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

/// A flagged plan kept because no obstacle cell is near enough to optimise away from.
fn no_obstacle_cells(
    planned: &[Vec2; WAYPOINTS],
    steps_before: Vec<usize>,
    why: &str,
    params: &ReflectionParams,
    before: &CollisionReport,
) -> ReflectionOutcome {
    let mut out = ReflectionOutcome::kept(
        planned,
        steps_before,
        format!(
            "collision at waypoint {why}, but no obstacle cell lies within {} m of any waypoint: plan kept",
            params.radius_m
        ),
    );
    out.detail.push_str(&missing(before));
    out
}

/// How far the optimisation moved the furthest-moved waypoint, metres.
fn largest_shift(planned: &[Vec2; WAYPOINTS], optimised: &[Vec2; WAYPOINTS]) -> f64 {
    planned
        .iter()
        .zip(optimised)
        .map(|(a, b)| Vector2::new(a.x - b.x, a.y - b.y).norm())
        .fold(0.0, f64::max)
}

/// The end of the detail line: the optimised plan's check, and what the frame lacked.
fn after_verdict(after: &CollisionReport, before: &CollisionReport) -> String {
    let verdict = if flagged(after).is_empty() {
        "optimised plan is clear".to_string()
    } else {
        format!(
            "optimised plan still collides at waypoint {}",
            reasons(after)
        )
    };
    verdict + &missing(before)
}

/// " (no occupancy forecast in this frame)" and the like, or "".
fn missing(report: &CollisionReport) -> String {
    match (report.occupancy_checked, report.objects_checked) {
        (true, false) => " (no detections in this frame)".into(),
        (false, true) => " (no occupancy forecast in this frame)".into(),
        _ => String::new(),
    }
}
