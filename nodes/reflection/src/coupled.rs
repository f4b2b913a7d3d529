//! The coupled cost ([`crate::ReflectionCost::Coupled`]): the whole 12-variable trajectory
//! at once, with terms that link neighbouring waypoints so the optimised plan is drivable.
//!
//! With `p_-1 = (-v0 DT, 0)`, `p_0 = 0` (the ego now, moving at `(v0, 0)`) and
//! `p_t = tau_t` (t = 1 ... 6, DT = `collision.waypoint_dt`):
//!
//! ```text
//! J(tau) = sum_t w_al (u_t . d_t)^2 + w_lat (n_t . d_t)^2              tracking, d_t = tau_t - tau_hat_t
//!          (w_al = track_along behind the planned waypoint, track_ahead ahead of it)
//!        + s * alpha / (sqrt(2 pi) sigma) * sum_t sum_{o in O_t} exp(-|tau_t - o|^2 / (2 sigma^2))
//!        + w_drv * sum_t sum_{q in D_t} exp(-|tau_t - q|^2 / (2 sigma^2))  non-drivable cells
//!        + sum_t w_a |a_t|^2 + W (|a_t| - A)_+^2                       a_t = (p_t - 2 p_t-1 + p_t-2) / DT^2
//!        + sum_{t>=2} w_j |j_t|^2 + W (|j_t| - J)_+^2                  j_t = (a_t - a_t-1) / DT
//!        + sum_t w_rev ((-u_t . (p_t - p_t-1))_+^2 + (-(x_t + 0.5))_+^2) no turning back, not behind the ego
//!        + sum_t sum_{j=1,2} 10 w_rev (-(p_t - p_t-1) . (p_t-j - p_t-j-1))_+^2  no step against the two before
//! ```
//!
//! `u_t` is the unit direction of the planned step into waypoint t (the previous one, or
//! straight ahead, where the planned step is shorter than 0.25 m), `n_t` its normal: a
//! human brakes before swerving, so along-track deviation is cheap and lateral deviation
//! dear. `O_t` is the reference's obstacle set ([`crate::Objective`]); `D_t` the cells of
//! the map's `drivable` layer at most 0.5 (not drivable) within `drivable_radius_m` of the
//! planned waypoint. The hinges `(.)_+^2` grow steeply past the comfort values `A`, `J`,
//! which is what keeps the result inside the planner's plausibility limits; the quadratic
//! terms alone would trade a little smoothness for any amount of repulsion.
//!
//! Every term but the repulsions and the step-against-step hinge is convex (quadratics and
//! squared hinges of norms or of linear functions), so their Hessian is exact and positive
//! semi-definite; the repulsions add one 2 x 2 block per waypoint, which the solver makes
//! positive definite, and the bilinear hinge's Hessian is split into its Gauss-Newton part
//! (positive semi-definite) and an indefinite rest that only the exact Newton step uses.

use agent_driver_tools::frame::{layer, Frame, Vec2};
use agent_driver_tools::grid::Grid;
use nalgebra::{Matrix2, SMatrix, SVector, Vector2};

use crate::objective::Objective;
use crate::{ReflectionParams, WAYPOINTS};

/// The 12 variables `(x1, y1, ..., x6, y6)`.
pub type Vector12 = SVector<f64, 12>;
/// A 12 x 12 matrix over [`Vector12`].
pub type Matrix12 = SMatrix<f64, 12, 12>;

/// A drivable-layer cell at most this is not drivable (the tools' `drivable_threshold`).
const DRIVABLE_THRESHOLD: f32 = 0.5;
/// Waypoints may lie this far behind the ego before the reverse hinge acts, metres (the
/// plausibility check allows 1 m).
const BEHIND_SLACK: f64 = 0.5;
/// Factor on `reverse_weight` for a step turning back against the previous step (the
/// hinge is on a product of two steps, m^2, so it needs more weight to bite on the
/// half-metre steps of a near stop).
const TURN_WEIGHT: f64 = 10.0;
/// A planned step shorter than this has no direction of its own, metres.
const MIN_DIRECTED_STEP: f64 = 0.25;

/// Value, gradient, the convex part of the Hessian and the repulsion blocks at one point.
#[derive(Clone, Debug)]
pub(crate) struct Eval {
    pub value: f64,
    pub gradient: Vector12,
    /// Hessian of every term but the repulsions (exact, positive semi-definite).
    pub convex: Matrix12,
    /// The rest of the turning-back hinge's Hessian (its Gauss-Newton part is in
    /// `convex`): indefinite, so only the exact Newton step uses it.
    pub indefinite: Matrix12,
    /// Hessian of each waypoint's repulsion (exact, may be indefinite).
    pub blocks: [Matrix2<f64>; WAYPOINTS],
}

/// The coupled cost of one reflection problem.
#[derive(Clone, Debug)]
pub struct Coupled {
    reference: Objective,
    targets: [Vector2<f64>; WAYPOINTS],
    along: [Vector2<f64>; WAYPOINTS],
    drivable: [Vec<Vector2<f64>>; WAYPOINTS],
    v0: f64,
    dt: f64,
    w_along: f64,
    w_ahead: f64,
    w_lateral: f64,
    w_accel: f64,
    w_jerk: f64,
    accel_comfort: f64,
    jerk_comfort: f64,
    w_limit: f64,
    w_reverse: f64,
    w_drivable: f64,
    repulsion_scale: f64,
    inv_sigma_sq: f64,
}

/// One linear combination of positions `sum_m c_m p_{k_m}` (k from -1).
#[derive(Clone, Copy)]
struct Lin<const N: usize> {
    k: [i32; N],
    c: [f64; N],
}

fn planned_directions(planned: &[Vec2; WAYPOINTS]) -> [Vector2<f64>; WAYPOINTS] {
    let mut prev = Vector2::new(0.0, 0.0);
    let mut dir = Vector2::new(1.0, 0.0);
    std::array::from_fn(|i| {
        let p = Vector2::new(planned[i].x, planned[i].y);
        let step = p - prev;
        let n = step.norm();
        if n.is_finite() && n > MIN_DIRECTED_STEP {
            dir = step / n;
        }
        prev = p;
        dir
    })
}

/// Centres of the cells of `grid` at most [`DRIVABLE_THRESHOLD`] within `radius` of
/// `centre` (unknown cells count as neither).
fn off_road_cells(grid: &Grid, centre: Vector2<f64>, radius: f64) -> Vec<Vector2<f64>> {
    let meta = grid.meta();
    let mut out = Vec::new();
    let (gs, gc) = meta.origin_yaw.sin_cos();
    let dx = centre.x - meta.origin.x;
    let dy = centre.y - meta.origin.y;
    let gx = (gc * dx + gs * dy) / meta.resolution;
    let gy = (-gs * dx + gc * dy) / meta.resolution;
    let rc = radius / meta.resolution;
    if !(gx.is_finite() && gy.is_finite() && rc.is_finite()) {
        return out;
    }
    let lo = |v: f64| (v - rc - 1.0).floor().max(0.0) as usize;
    let hi = |v: f64, n: usize| ((v + rc + 1.0).ceil().max(0.0) as usize).min(n);
    let (c0, c1) = (lo(gx), hi(gx, meta.width));
    let (r0, r1) = (lo(gy), hi(gy, meta.height));
    let r2 = radius * radius;
    for row in r0..r1 {
        for col in c0..c1 {
            let v = grid.at_cell(col, row);
            if v.is_nan() || v > DRIVABLE_THRESHOLD {
                continue;
            }
            let q = meta.centre_of(col, row);
            let q = Vector2::new(q.x, q.y);
            if (q - centre).norm_squared() <= r2 {
                out.push(q);
            }
        }
    }
    out
}

/// Adds a term's gradient `gr` and Hessian `hr` with respect to its residual
/// `r = sum_m c_m p_{k_m}` to the 12-variable gradient and Hessian (p_-1 and p_0 are
/// constants).
fn scatter<const N: usize>(
    lin: &Lin<N>,
    gr: Vector2<f64>,
    hr: &Matrix2<f64>,
    g: &mut Vector12,
    h: &mut Matrix12,
) {
    for m in 0..N {
        if lin.k[m] < 1 {
            continue;
        }
        let a = 2 * (lin.k[m] as usize - 1);
        g[a] += lin.c[m] * gr.x;
        g[a + 1] += lin.c[m] * gr.y;
        for l in 0..N {
            if lin.k[l] < 1 {
                continue;
            }
            let b = 2 * (lin.k[l] as usize - 1);
            let mut view = h.fixed_view_mut::<2, 2>(a, b);
            view += hr * (lin.c[m] * lin.c[l]);
        }
    }
}

/// `w |r|^2 + W (|r| - lim)_+^2`: value, gradient and Hessian in `r`.
fn norm_terms(r: Vector2<f64>, w: f64, w_lim: f64, lim: f64) -> (f64, Vector2<f64>, Matrix2<f64>) {
    let mut value = w * r.norm_squared();
    let mut g = r * (2.0 * w);
    let mut h = Matrix2::identity() * (2.0 * w);
    let n = r.norm();
    if n > lim && w_lim > 0.0 {
        let over = n - lim;
        let u = r / n;
        let uu = u * u.transpose();
        value += w_lim * over * over;
        g += u * (2.0 * w_lim * over);
        h += (uu + (Matrix2::identity() - uu) * (over / n)) * (2.0 * w_lim);
    }
    (value, g, h)
}

impl Coupled {
    /// The coupled cost for `planned` (finite waypoints, base_link) in `frame`, the ego
    /// starting at `start_speed` m/s along x, under `params`.
    ///
    /// ```
    /// use agent_driver_reflection::{Coupled, ReflectionParams};
    /// use agent_driver_tools::frame::{Frame, Vec2};
    /// // a plan at a steady 2 m/s from 2 m/s: no deviation, no acceleration, nothing to pay
    /// let plan: [Vec2; 6] = std::array::from_fn(|i| Vec2::new((i + 1) as f64, 0.0));
    /// let j = Coupled::new(&Frame::default(), &plan, 2.0, &ReflectionParams::default());
    /// assert_eq!(j.value(&plan), 0.0);
    /// ```
    pub fn new(
        frame: &Frame,
        planned: &[Vec2; WAYPOINTS],
        start_speed: f64,
        params: &ReflectionParams,
    ) -> Coupled {
        let reference = Objective::new(frame, planned, params);
        let targets = planned.map(|p| Vector2::new(p.x, p.y));
        let drivable_grid = frame.map.as_ref().and_then(|m| m.get(layer::DRIVABLE));
        let drivable = std::array::from_fn(|i| match drivable_grid {
            Some(g) if params.drivable_weight > 0.0 && planned[i].is_finite() => {
                off_road_cells(g, targets[i], params.drivable_radius_m)
            }
            _ => Vec::new(),
        });
        Coupled {
            reference,
            targets,
            along: planned_directions(planned),
            drivable,
            v0: if start_speed.is_finite() {
                start_speed.max(0.0)
            } else {
                0.0
            },
            dt: params.collision.waypoint_dt,
            w_along: params.track_along,
            w_ahead: params.track_ahead,
            w_lateral: params.track_lateral,
            w_accel: params.accel_weight,
            w_jerk: params.jerk_weight,
            accel_comfort: params.accel_comfort,
            jerk_comfort: params.jerk_comfort,
            w_limit: params.limit_weight,
            w_reverse: params.reverse_weight,
            w_drivable: params.drivable_weight,
            repulsion_scale: 1.0,
            inv_sigma_sq: 1.0 / (params.sigma * params.sigma),
        }
    }

    /// Multiplies the obstacle repulsion's weight (continuation: 1 at first).
    pub fn set_repulsion_scale(&mut self, scale: f64) {
        self.repulsion_scale = scale;
    }

    /// Gathers the obstacle sets again around `centres` (the reference's rule, centred on
    /// the current waypoints instead of the planned ones): after braking, the planned
    /// waypoints' sets may no longer reach the obstacle the plan now stops behind.
    /// The cells gathered before stay (each cell once), so the input's obstacles still
    /// count.
    pub fn regather(
        &mut self,
        frame: &Frame,
        centres: &[Vec2; WAYPOINTS],
        params: &ReflectionParams,
    ) {
        let mut around = Objective::new(frame, centres, params);
        let r2 = params.radius_m * params.radius_m;
        for (i, c) in centres.iter().enumerate() {
            let c = Vector2::new(c.x, c.y);
            // the cells within the radius of the new centre were gathered again
            let kept: Vec<Vector2<f64>> = self
                .reference
                .obstacle_set(i)
                .iter()
                .filter(|q| (*q - c).norm_squared() > r2)
                .copied()
                .collect();
            around.extend_set(i, kept);
        }
        self.reference = around;
    }

    /// Obstacle cells over all waypoints, as [`Objective::obstacle_count`].
    pub fn obstacle_count(&self) -> usize {
        self.reference.obstacle_count()
    }

    /// Non-drivable map cells over all waypoints (a cell near two waypoints counts twice).
    pub fn off_road_count(&self) -> usize {
        self.drivable.iter().map(Vec::len).sum()
    }

    /// The planned waypoints, the solver's start.
    pub(crate) fn targets(&self) -> [Vector2<f64>; WAYPOINTS] {
        self.targets
    }

    fn pos(&self, x: &[Vector2<f64>; WAYPOINTS], k: i32) -> Vector2<f64> {
        match k {
            -1 => Vector2::new(-self.v0 * self.dt, 0.0),
            0 => Vector2::zeros(),
            _ => x[k as usize - 1],
        }
    }

    fn eval_lin<const N: usize>(
        &self,
        x: &[Vector2<f64>; WAYPOINTS],
        lin: &Lin<N>,
    ) -> Vector2<f64> {
        let mut r = Vector2::zeros();
        for m in 0..N {
            r += self.pos(x, lin.k[m]) * lin.c[m];
        }
        r
    }

    fn accel(&self, t: usize) -> Lin<3> {
        let s = 1.0 / (self.dt * self.dt);
        let t = t as i32;
        Lin {
            k: [t, t - 1, t - 2],
            c: [s, -2.0 * s, s],
        }
    }

    fn jerk(&self, t: usize) -> Lin<4> {
        let s = 1.0 / (self.dt * self.dt * self.dt);
        let t = t as i32;
        Lin {
            k: [t, t - 1, t - 2, t - 3],
            c: [s, -3.0 * s, 3.0 * s, -s],
        }
    }

    /// One waypoint's repulsion (obstacles scaled, plus off-road cells) at `p`.
    fn repulsion(
        &self,
        step: usize,
        p: Vector2<f64>,
        with_derivatives: bool,
    ) -> (f64, Vector2<f64>, Matrix2<f64>) {
        let half = 0.5 * self.inv_sigma_sq;
        let s2 = self.inv_sigma_sq;
        let mut value = 0.0;
        let mut g = Vector2::zeros();
        let mut h = Matrix2::zeros();
        let weights = [
            self.reference.weight() * self.repulsion_scale,
            self.w_drivable,
        ];
        for (set, w) in [self.reference.obstacle_set(step), &self.drivable[step]]
            .into_iter()
            .zip(weights)
        {
            if w == 0.0 || set.is_empty() {
                continue;
            }
            let (mut e_sum, mut gs, mut outer) = (0.0, Vector2::zeros(), Matrix2::zeros());
            for o in set {
                let d = p - o;
                let e = (-d.norm_squared() * half).exp();
                e_sum += e;
                if with_derivatives {
                    gs -= d * (e * s2);
                    outer += d * d.transpose() * (e * s2 * s2);
                }
            }
            value += w * e_sum;
            if with_derivatives {
                g += gs * w;
                h += (outer - Matrix2::identity() * (s2 * e_sum)) * w;
            }
        }
        (value, g, h)
    }

    /// The reverse hinges of waypoint `t` (from 1): against the planned step direction,
    /// against the previous step, and behind the ego; adds their gradient and Hessian
    /// (convex part, indefinite rest) to `acc` when given.
    fn reverse_terms(
        &self,
        x: &[Vector2<f64>; WAYPOINTS],
        t: usize,
        acc: &mut Option<(&mut Vector12, &mut Matrix12, &mut Matrix12)>,
    ) -> f64 {
        let mut value = 0.0;
        if self.w_reverse == 0.0 {
            return value;
        }
        // s = (p_t - p_t-1) . (p_t-j - p_t-j-1), j = 1, 2: negative when the step turns
        // back by more than 90 degrees against one of the two steps before it (the second
        // one too, as the check skips a pause of tiny steps); s is bilinear, so its hinge
        // W s^2 has a Gauss-Newton part 2W grad(s) grad(s)^T and an indefinite rest
        // 2W s Hess(s)
        for j in 1..=2i32 {
            let ti = t as i32;
            if ti - j - 1 < -1 {
                continue;
            }
            let k = [ti, ti - 1, ti - j, ti - j - 1];
            let (ca, cb) = ([1.0, -1.0, 0.0, 0.0], [0.0, 0.0, 1.0, -1.0]);
            let a = self.pos(x, k[0]) - self.pos(x, k[1]);
            let b = self.pos(x, k[2]) - self.pos(x, k[3]);
            let sv = a.dot(&b);
            if sv >= 0.0 {
                continue;
            }
            let w = self.w_reverse * TURN_WEIGHT;
            value += w * sv * sv;
            let Some((g, h, rest)) = acc else {
                continue;
            };
            let ds: [Vector2<f64>; 4] = std::array::from_fn(|m| b * ca[m] + a * cb[m]);
            for m in 0..4 {
                if k[m] < 1 {
                    continue;
                }
                let i = 2 * (k[m] as usize - 1);
                g[i] += 2.0 * w * sv * ds[m].x;
                g[i + 1] += 2.0 * w * sv * ds[m].y;
                for l in 0..4 {
                    if k[l] < 1 {
                        continue;
                    }
                    let jj = 2 * (k[l] as usize - 1);
                    let mut gn = h.fixed_view_mut::<2, 2>(i, jj);
                    gn += ds[m] * ds[l].transpose() * (2.0 * w);
                    let c = ca[m] * cb[l] + cb[m] * ca[l];
                    if c != 0.0 {
                        let mut r = rest.fixed_view_mut::<2, 2>(i, jj);
                        r += Matrix2::identity() * (2.0 * w * sv * c);
                    }
                }
            }
        }
        let u = self.along[t - 1];
        let step = Lin {
            k: [t as i32, t as i32 - 1],
            c: [1.0, -1.0],
        };
        let s = u.dot(&self.eval_lin(x, &step));
        if s < 0.0 {
            value += self.w_reverse * s * s;
            if let Some((g, h, _)) = acc {
                let gr = u * (2.0 * self.w_reverse * s);
                let hr = u * u.transpose() * (2.0 * self.w_reverse);
                scatter(&step, gr, &hr, g, h);
            }
        }
        let behind = x[t - 1].x + BEHIND_SLACK;
        if behind < 0.0 {
            value += self.w_reverse * behind * behind;
            if let Some((g, h, _)) = acc {
                let e = Vector2::new(1.0, 0.0);
                let point = Lin {
                    k: [t as i32],
                    c: [1.0],
                };
                let hr = e * e.transpose() * (2.0 * self.w_reverse);
                scatter(&point, e * (2.0 * self.w_reverse * behind), &hr, g, h);
            }
        }
        value
    }

    /// The tracking term's Hessian at deviation `d` of waypoint `i`: piecewise
    /// quadratic along the planned direction (behind the planned waypoint `w_along`,
    /// ahead of it `w_ahead`; value and gradient are continuous where they meet).
    fn tracking(&self, i: usize, d: Vector2<f64>) -> Matrix2<f64> {
        let u = self.along[i];
        let n = Vector2::new(-u.y, u.x);
        let w_along = if u.dot(&d) > 0.0 {
            self.w_ahead
        } else {
            self.w_along
        };
        (u * u.transpose() * w_along + n * n.transpose() * self.w_lateral) * 2.0
    }

    /// The cost at `x` (no derivatives: the line search's evaluation).
    pub(crate) fn value_at(&self, x: &[Vector2<f64>; WAYPOINTS]) -> f64 {
        let mut f = 0.0;
        for i in 0..WAYPOINTS {
            let d = x[i] - self.targets[i];
            f += 0.5 * d.dot(&(self.tracking(i, d) * d));
            f += self.repulsion(i, x[i], false).0;
            let t = i + 1;
            let a = self.eval_lin(x, &self.accel(t));
            f += norm_terms(a, self.w_accel, self.w_limit, self.accel_comfort).0;
            if t >= 2 {
                let j = self.eval_lin(x, &self.jerk(t));
                f += norm_terms(j, self.w_jerk, self.w_limit, self.jerk_comfort).0;
            }
            f += self.reverse_terms(x, t, &mut None);
        }
        f
    }

    /// Value, gradient, convex Hessian and repulsion blocks at `x`.
    pub(crate) fn eval(&self, x: &[Vector2<f64>; WAYPOINTS]) -> Eval {
        let mut value = 0.0;
        let mut g = Vector12::zeros();
        let mut h = Matrix12::zeros();
        let mut rest = Matrix12::zeros();
        let mut blocks = [Matrix2::zeros(); WAYPOINTS];
        for i in 0..WAYPOINTS {
            let d = x[i] - self.targets[i];
            let ht = self.tracking(i, d);
            let gt = ht * d;
            value += 0.5 * d.dot(&gt);
            let point = Lin {
                k: [i as i32 + 1],
                c: [1.0],
            };
            scatter(&point, gt, &ht, &mut g, &mut h);
            let (rv, rg, rh) = self.repulsion(i, x[i], true);
            value += rv;
            g[2 * i] += rg.x;
            g[2 * i + 1] += rg.y;
            blocks[i] = rh;
            let t = i + 1;
            let lin = self.accel(t);
            let (v, gr, hr) = norm_terms(
                self.eval_lin(x, &lin),
                self.w_accel,
                self.w_limit,
                self.accel_comfort,
            );
            value += v;
            scatter(&lin, gr, &hr, &mut g, &mut h);
            if t >= 2 {
                let lin = self.jerk(t);
                let (v, gr, hr) = norm_terms(
                    self.eval_lin(x, &lin),
                    self.w_jerk,
                    self.w_limit,
                    self.jerk_comfort,
                );
                value += v;
                scatter(&lin, gr, &hr, &mut g, &mut h);
            }
            value += self.reverse_terms(x, t, &mut Some((&mut g, &mut h, &mut rest)));
        }
        Eval {
            value,
            gradient: g,
            convex: h,
            indefinite: rest,
            blocks,
        }
    }

    /// The cost of trajectory `tau`.
    pub fn value(&self, tau: &[Vec2; WAYPOINTS]) -> f64 {
        self.value_at(&tau.map(|p| Vector2::new(p.x, p.y)))
    }

    /// Gradient over the 12 variables `(x1, y1, x2, y2, ...)`.
    pub fn gradient(&self, tau: &[Vec2; WAYPOINTS]) -> Vector12 {
        self.eval(&tau.map(|p| Vector2::new(p.x, p.y))).gradient
    }

    /// Hessian over the 12 variables (banded: neighbours up to three steps apart couple).
    pub fn hessian(&self, tau: &[Vec2; WAYPOINTS]) -> Matrix12 {
        let e = self.eval(&tau.map(|p| Vector2::new(p.x, p.y)));
        let mut h = e.convex + e.indefinite;
        for (i, b) in e.blocks.iter().enumerate() {
            let mut view = h.fixed_view_mut::<2, 2>(2 * i, 2 * i);
            view += b;
        }
        h
    }
}
