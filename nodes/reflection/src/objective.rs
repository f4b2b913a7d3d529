//! The cost self-reflection minimises, after UniAD's collision optimiser as the reference
//! uses it:
//!
//! `J(tau) = sum_t |tau_t - tau_hat_t|^2 + w * sum_t sum_{o in O_t} exp(-|tau_t - o|^2 / (2 sigma^2))`,
//! with `w = alpha / (sqrt(2 pi) sigma)`.
//!
//! `O_t` is fixed before solving: the centres of the occupied cells (and, with
//! [`crate::ReflectionParams::object_cells`], of the cells under predicted object boxes)
//! within `radius_m` of the *planned* waypoint `tau_hat_t`, in the occupancy frame nearest
//! to the waypoint's time (the last frame beyond the horizon). Each term involves one
//! waypoint only, so the 12 x 12 Hessian is block diagonal with one 2 x 2 block per waypoint.

use agent_driver_tools::frame::{Frame, Mode, Vec2};
use agent_driver_tools::grid::{Grid, GridMeta};
use agent_driver_tools::prediction::position_at;
use nalgebra::{Matrix2, SMatrix, SVector, Vector2};

use crate::{ReflectionParams, WAYPOINTS};

/// Value, gradient and Hessian of one waypoint's part of the cost.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Local {
    pub value: f64,
    pub gradient: Vector2<f64>,
    pub hessian: Matrix2<f64>,
}

/// The cost of one reflection problem: targets, fixed obstacle sets and weights.
#[derive(Clone, Debug)]
pub struct Objective {
    targets: [Vector2<f64>; WAYPOINTS],
    obstacles: [Vec<Vector2<f64>>; WAYPOINTS],
    weight: f64,
    inv_sigma_sq: f64,
}

/// A predicted object box at one time, for the cell test.
struct BoxAt {
    centre: Vector2<f64>,
    sin: f64,
    cos: f64,
    half_l: f64,
    half_w: f64,
    reach: f64,
}

impl BoxAt {
    fn contains(&self, q: Vector2<f64>) -> bool {
        let d = q - self.centre;
        let along = self.cos * d.x + self.sin * d.y;
        let across = -self.sin * d.x + self.cos * d.y;
        along.abs() <= self.half_l && across.abs() <= self.half_w
    }
}

/// Where an object's box is at `t` seconds: the best mode's interpolated position (its
/// last waypoint beyond the prediction), or where it is now without a prediction, as
/// `agent_driver_tools::occupancy::check_collision` places it.
fn object_position(now: Vec2, mode: Option<&Mode>, t: f64) -> Option<Vec2> {
    let at = match mode {
        Some(m) => position_at(now, m, t).or_else(|| m.waypoints.last().copied()),
        None => Some(now),
    };
    at.filter(|p| p.is_finite())
}

fn boxes_at(frame: &Frame, t: f64, near: Vector2<f64>, radius: f64) -> Vec<BoxAt> {
    let mut out = Vec::new();
    for o in frame.objects.iter().flatten() {
        if !(o.position.is_finite() && o.length > 0.0 && o.width > 0.0 && o.yaw.is_finite()) {
            continue;
        }
        let mode = frame.prediction(o.id).and_then(|p| p.best());
        let Some(at) = object_position(o.position, mode, t) else {
            continue;
        };
        let centre = Vector2::new(at.x, at.y);
        let reach = (o.length / 2.0).hypot(o.width / 2.0);
        // boxes that cannot reach the disc around the waypoint add no cell
        if (centre - near).norm() > radius + reach {
            continue;
        }
        let (sin, cos) = o.yaw.sin_cos();
        out.push(BoxAt {
            centre,
            sin,
            cos,
            half_l: o.length / 2.0,
            half_w: o.width / 2.0,
            reach,
        });
    }
    out
}

/// Cell centres within `radius` of `centre` that are occupied in `grid` or lie in a box.
fn obstacle_cells(
    meta: &GridMeta,
    grid: Option<&Grid>,
    boxes: &[BoxAt],
    centre: Vector2<f64>,
    radius: f64,
    threshold: f32,
) -> Vec<Vector2<f64>> {
    let mut out = Vec::new();
    if grid.is_none() && boxes.is_empty() {
        return out;
    }
    // cell-index window of the disc, in the grid's own axes
    let (gs, gc) = meta.origin_yaw.sin_cos();
    let dx = centre.x - meta.origin.x;
    let dy = centre.y - meta.origin.y;
    let gx = (gc * dx + gs * dy) / meta.resolution;
    let gy = (-gs * dx + gc * dy) / meta.resolution;
    let rc = radius / meta.resolution;
    let lo = |v: f64| (v - rc - 1.0).floor().max(0.0) as usize;
    let hi = |v: f64, n: usize| ((v + rc + 1.0).ceil().max(0.0) as usize).min(n);
    let (c0, c1) = (lo(gx), hi(gx, meta.width));
    let (r0, r1) = (lo(gy), hi(gy, meta.height));
    let r2 = radius * radius;
    for row in r0..r1 {
        for col in c0..c1 {
            let q = meta.centre_of(col, row);
            let q = Vector2::new(q.x, q.y);
            if (q - centre).norm_squared() > r2 {
                continue;
            }
            // a cell counts once, whether the forecast, a box or both cover it
            let occupied = grid.is_some_and(|g| g.at_cell(col, row) > threshold)
                || boxes
                    .iter()
                    .any(|b| (q - b.centre).norm() <= b.reach && b.contains(q));
            if occupied {
                out.push(q);
            }
        }
    }
    out
}

impl Objective {
    /// The cost for `planned` (finite waypoints, base_link) in `frame` under `params`.
    ///
    /// ```
    /// use agent_driver_reflection::{Objective, ReflectionParams};
    /// use agent_driver_tools::frame::{Frame, Vec2};
    /// let plan = [Vec2::new(1.0, 0.0); 6];
    /// let j = Objective::new(&Frame::default(), &plan, &ReflectionParams::default());
    /// assert_eq!(j.obstacle_count(), 0);
    /// assert_eq!(j.value(&plan), 0.0);
    /// ```
    pub fn new(frame: &Frame, planned: &[Vec2; WAYPOINTS], params: &ReflectionParams) -> Objective {
        let sigma = params.sigma;
        let threshold = params.collision.occupied_threshold as f32;
        let dt = params.collision.waypoint_dt;
        let targets = planned.map(|p| Vector2::new(p.x, p.y));
        let obstacles = std::array::from_fn(|i| {
            let target = targets[i];
            if !(target.x.is_finite() && target.y.is_finite()) {
                return Vec::new();
            }
            let t = (i + 1) as f64 * dt;
            let grid = frame
                .occupancy
                .as_ref()
                .and_then(|occ| occ.index_at(t, true).and_then(|k| occ.grids.get(k)));
            let boxes = if params.object_cells {
                boxes_at(frame, t, target, params.radius_m)
            } else {
                Vec::new()
            };
            // without a forecast, object boxes are rasterised on the reference lattice
            let meta = grid.map_or_else(GridMeta::reference, |g| *g.meta());
            obstacle_cells(&meta, grid, &boxes, target, params.radius_m, threshold)
        });
        Objective {
            targets,
            obstacles,
            weight: params.alpha / ((2.0 * std::f64::consts::PI).sqrt() * sigma),
            inv_sigma_sq: 1.0 / (sigma * sigma),
        }
    }

    /// Obstacle cell centres of waypoint `step` (empty past the last waypoint).
    pub fn obstacles(&self, step: usize) -> Vec<Vec2> {
        self.obstacles
            .get(step)
            .map(|o| o.iter().map(|q| Vec2::new(q.x, q.y)).collect())
            .unwrap_or_default()
    }

    /// Obstacle cells over all waypoints (a cell near two waypoints counts twice).
    pub fn obstacle_count(&self) -> usize {
        self.obstacles.iter().map(Vec::len).sum()
    }

    /// Obstacle cell centres of waypoint `step`, for the coupled cost.
    pub(crate) fn obstacle_set(&self, step: usize) -> &[Vector2<f64>] {
        &self.obstacles[step]
    }

    /// Adds cells to waypoint `step`'s set (the coupled cost's continuation).
    pub(crate) fn extend_set(&mut self, step: usize, cells: Vec<Vector2<f64>>) {
        self.obstacles[step].extend(cells);
    }

    /// The repulsion's weight `alpha / (sqrt(2 pi) sigma)`.
    pub(crate) fn weight(&self) -> f64 {
        self.weight
    }

    /// The planned waypoint `step` the cost pulls towards.
    pub(crate) fn target(&self, step: usize) -> Vector2<f64> {
        self.targets[step]
    }

    /// One waypoint's part of the cost at `p`.
    pub(crate) fn local_value(&self, step: usize, p: Vector2<f64>) -> f64 {
        let half = 0.5 * self.inv_sigma_sq;
        let mut repulsion = 0.0;
        for o in &self.obstacles[step] {
            repulsion += (-(p - o).norm_squared() * half).exp();
        }
        (p - self.targets[step]).norm_squared() + self.weight * repulsion
    }

    /// One waypoint's part of the cost with its gradient and Hessian at `p`.
    pub(crate) fn local(&self, step: usize, p: Vector2<f64>) -> Local {
        let half = 0.5 * self.inv_sigma_sq;
        let s2 = self.inv_sigma_sq;
        let mut e_sum = 0.0;
        let mut g = Vector2::zeros();
        let mut outer = Matrix2::zeros();
        for o in &self.obstacles[step] {
            let d = p - o;
            let e = (-d.norm_squared() * half).exp();
            e_sum += e;
            g -= d * (e * s2);
            outer += d * d.transpose() * (e * s2 * s2);
        }
        let delta = p - self.targets[step];
        Local {
            value: delta.norm_squared() + self.weight * e_sum,
            gradient: 2.0 * delta + self.weight * g,
            hessian: Matrix2::identity() * (2.0 - self.weight * s2 * e_sum) + outer * self.weight,
        }
    }

    /// The cost of trajectory `tau`.
    pub fn value(&self, tau: &[Vec2; WAYPOINTS]) -> f64 {
        (0..WAYPOINTS)
            .map(|i| self.local_value(i, Vector2::new(tau[i].x, tau[i].y)))
            .sum()
    }

    /// Gradient over the 12 variables `(x0, y0, x1, y1, ...)`.
    pub fn gradient(&self, tau: &[Vec2; WAYPOINTS]) -> SVector<f64, 12> {
        let mut g = SVector::<f64, 12>::zeros();
        for (i, w) in tau.iter().enumerate() {
            let l = self.local(i, Vector2::new(w.x, w.y));
            g[2 * i] = l.gradient.x;
            g[2 * i + 1] = l.gradient.y;
        }
        g
    }

    /// Hessian over the 12 variables (block diagonal: one 2 x 2 block per waypoint).
    pub fn hessian(&self, tau: &[Vec2; WAYPOINTS]) -> SMatrix<f64, 12, 12> {
        let mut h = SMatrix::<f64, 12, 12>::zeros();
        for (i, w) in tau.iter().enumerate() {
            let l = self.local(i, Vector2::new(w.x, w.y));
            h.fixed_view_mut::<2, 2>(2 * i, 2 * i).copy_from(&l.hessian);
        }
        h
    }
}
