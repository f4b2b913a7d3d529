//! Damped Newton with a backtracking (Armijo) line search for [`crate::Objective`].
//!
//! The Hessian is block diagonal, so a Newton step on the 12 variables is six independent
//! 2 x 2 solves; each block is iterated on its own until it converges. Inside an
//! obstacle the cost is not convex: the step uses the Hessian with its eigenvalues
//! replaced by their absolute values (floored), which is always a descent direction, and
//! at a stationary point that is not a minimum (a waypoint at the centre of a symmetric
//! obstacle) it steps along the direction of negative curvature.

use nalgebra::{Matrix2, Vector2};

use crate::coupled::{Coupled, Matrix12, Vector12};
use crate::objective::Objective;
use crate::WAYPOINTS;

/// Result of minimising one waypoint's block.
#[derive(Clone, Copy, Debug)]
pub(crate) struct BlockResult {
    pub point: Vector2<f64>,
    pub iterations: usize,
    pub converged: bool,
}

/// Settings of the solver.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Settings {
    pub max_iterations: usize,
    /// Converged when the gradient norm is at most this (and the Hessian is PSD).
    pub tolerance: f64,
    /// Longest step, metres (a trust bound: the Gaussians change on the sigma scale).
    pub max_step: f64,
}

/// Eigenvalues (ascending) and unit eigenvectors of a symmetric 2 x 2 matrix, closed form
/// (no iteration, so non-finite input cannot make it loop).
fn eigen2(h: &Matrix2<f64>) -> ([f64; 2], [Vector2<f64>; 2]) {
    let (a, b, d) = (h[(0, 0)], 0.5 * (h[(0, 1)] + h[(1, 0)]), h[(1, 1)]);
    let mean = 0.5 * (a + d);
    let r = (0.5 * (a - d)).hypot(b);
    let theta = 0.5 * (2.0 * b).atan2(a - d);
    let (s, c) = theta.sin_cos();
    // (c, s) belongs to the larger eigenvalue
    (
        [mean - r, mean + r],
        [Vector2::new(-s, c), Vector2::new(c, s)],
    )
}

/// Armijo backtracking from `p` along `d`; the accepted point and its value, if any.
fn line_search(
    j: &Objective,
    step: usize,
    p: Vector2<f64>,
    f: f64,
    slope: f64,
    d: Vector2<f64>,
) -> Option<(Vector2<f64>, f64)> {
    let mut a = 1.0;
    for _ in 0..40 {
        let cand = p + d * a;
        let fc = j.local_value(step, cand);
        if fc.is_finite() && fc < f && fc <= f + 1e-4 * a * slope {
            return Some((cand, fc));
        }
        a *= 0.5;
    }
    None
}

/// Minimises waypoint `step`'s block, starting at its planned point.
pub(crate) fn minimise_block(j: &Objective, step: usize, s: &Settings) -> BlockResult {
    let mut p = j.target(step);
    let mut local = j.local(step, p);
    let mut iterations = 0;
    let mut converged = false;
    while iterations < s.max_iterations {
        let g = local.gradient;
        if !(g.x.is_finite() && g.y.is_finite() && local.hessian.iter().all(|v| v.is_finite())) {
            break;
        }
        let (lambda, v) = eigen2(&local.hessian);
        let scale = 1.0 + lambda[0].abs().max(lambda[1].abs());
        let mut candidates: [Option<Vector2<f64>>; 2] = [None, None];
        if g.norm() <= s.tolerance {
            if lambda[0] >= -1e-9 * scale {
                converged = true;
                break;
            }
            // stationary but not a minimum: leave along negative curvature, either way
            candidates = [Some(v[0] * s.max_step), Some(-v[0] * s.max_step)];
        } else {
            let floor = 1e-8 * scale;
            let mut d = Vector2::zeros();
            for k in 0..2 {
                d -= v[k] * (v[k].dot(&g) / lambda[k].abs().max(floor));
            }
            let n = d.norm();
            if n > s.max_step {
                d *= s.max_step / n;
            }
            candidates[0] = Some(d);
        }
        let accepted = candidates
            .into_iter()
            .flatten()
            .find_map(|d| line_search(j, step, p, local.value, g.dot(&d), d));
        let Some((next, _)) = accepted else {
            // no decrease along the step: numerically at the minimum when the gradient
            // is tiny against the cost's scale
            converged = g.norm() <= 1e-6 * (1.0 + local.value.abs());
            break;
        };
        iterations += 1;
        let moved = (next - p).norm();
        p = next;
        local = j.local(step, p);
        if moved <= 1e-12 * (1.0 + p.norm()) {
            converged = true;
            break;
        }
    }
    if !converged && iterations == s.max_iterations {
        // the cap was reached: converged only if this last point satisfies the test
        let (lambda, _) = eigen2(&local.hessian);
        converged = local.gradient.norm() <= s.tolerance && lambda[0] >= -1e-9;
    }
    BlockResult {
        point: p,
        iterations,
        converged,
    }
}

/// Result of minimising the coupled cost over all 12 variables.
#[derive(Clone, Copy, Debug)]
pub(crate) struct FullResult {
    pub point: [Vector2<f64>; WAYPOINTS],
    pub iterations: usize,
    pub converged: bool,
}

fn to_vec(x: &[Vector2<f64>; WAYPOINTS]) -> Vector12 {
    Vector12::from_fn(|i, _| x[i / 2][i % 2])
}

fn add(x: &[Vector2<f64>; WAYPOINTS], d: &Vector12, a: f64) -> [Vector2<f64>; WAYPOINTS] {
    std::array::from_fn(|i| x[i] + Vector2::new(d[2 * i], d[2 * i + 1]) * a)
}

/// Scales `d` so that no waypoint moves farther than `max_step`.
fn cap(d: &mut Vector12, max_step: f64) {
    let longest = (0..WAYPOINTS)
        .map(|i| d[2 * i].hypot(d[2 * i + 1]))
        .fold(0.0, f64::max);
    if longest > max_step {
        *d *= max_step / longest;
    }
}

/// A 2 x 2 symmetric block with its eigenvalues replaced by their absolute values,
/// floored at `floor`.
fn abs_block(b: &Matrix2<f64>, floor: f64) -> Matrix2<f64> {
    let (lambda, v) = eigen2(b);
    let mut out = Matrix2::zeros();
    for k in 0..2 {
        out += v[k] * v[k].transpose() * lambda[k].abs().max(floor);
    }
    out
}

/// Armijo backtracking over all waypoints.
fn line_search_full(
    j: &Coupled,
    x: &[Vector2<f64>; WAYPOINTS],
    f: f64,
    slope: f64,
    d: &Vector12,
) -> Option<([Vector2<f64>; WAYPOINTS], f64)> {
    let mut a = 1.0;
    for _ in 0..30 {
        let cand = add(x, d, a);
        let fc = j.value_at(&cand);
        if fc.is_finite() && fc < f && fc <= f + 1e-4 * a * slope {
            return Some((cand, fc));
        }
        a *= 0.5;
    }
    None
}

/// Minimises the coupled cost from `start`: Newton steps on the 12 variables with the
/// repulsion blocks made positive definite (absolute eigenvalues), Levenberg-Marquardt
/// damping where the Cholesky factorisation still fails, a trust bound of `max_step` per
/// waypoint and an Armijo line search; the steepest descent is the fallback direction, and
/// at a stationary point that is not a minimum it leaves along negative curvature.
pub(crate) fn minimise_full(
    j: &Coupled,
    start: [Vector2<f64>; WAYPOINTS],
    s: &Settings,
) -> FullResult {
    let mut x = start;
    let mut iterations = 0;
    let mut converged = false;
    while iterations < s.max_iterations {
        let e = j.eval(&x);
        let g = e.gradient;
        if !(e.value.is_finite()
            && g.iter().all(|v| v.is_finite())
            && e.convex.iter().all(|v| v.is_finite())
            && e.blocks.iter().all(|b| b.iter().all(|v| v.is_finite())))
        {
            break;
        }
        let mut true_h = e.convex + e.indefinite;
        for (i, b) in e.blocks.iter().enumerate() {
            let mut view = true_h.fixed_view_mut::<2, 2>(2 * i, 2 * i);
            view += b;
        }
        let scale = 1.0 + true_h.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut directions: [Option<Vector12>; 3] = [None, None, None];
        if g.norm() <= s.tolerance {
            let eig = true_h.symmetric_eigen();
            let (k, lowest) = eig.eigenvalues.iter().copied().enumerate().fold(
                (0, f64::INFINITY),
                |b, (i, l)| if l < b.1 { (i, l) } else { b },
            );
            if lowest.is_nan() || lowest >= -1e-9 * scale {
                converged = true;
                break;
            }
            let mut v: Vector12 = eig.eigenvectors.column(k).into_owned();
            let n = (0..WAYPOINTS)
                .map(|i| v[2 * i].hypot(v[2 * i + 1]))
                .fold(0.0, f64::max);
            if n > 0.0 {
                v *= s.max_step / n;
            }
            directions[0] = Some(v);
            directions[1] = Some(-v);
        } else {
            let floor = 1e-8 * scale;
            // where the whole Hessian is positive definite, its own Newton step converges
            // quadratically; else the blocks are made definite (absolute eigenvalues)
            let mut h: Matrix12 = e.convex;
            let exact = true_h.cholesky().and_then(|c| {
                let mut d = -c.solve(&g);
                d.iter().all(|v| v.is_finite()).then(|| {
                    cap(&mut d, s.max_step);
                    d
                })
            });
            for (i, b) in e.blocks.iter().enumerate() {
                let mut view = h.fixed_view_mut::<2, 2>(2 * i, 2 * i);
                view += abs_block(b, floor);
            }
            let mut damping = 0.0;
            for _ in 0..8 {
                if exact.is_some() {
                    directions[0] = exact;
                    break;
                }
                let damped = h + Matrix12::identity() * damping;
                if let Some(c) = damped.cholesky() {
                    let mut d = -c.solve(&g);
                    if d.iter().all(|v| v.is_finite()) {
                        cap(&mut d, s.max_step);
                        directions[0] = Some(d);
                        break;
                    }
                }
                damping = if damping == 0.0 {
                    1e-6 * scale
                } else {
                    damping * 100.0
                };
            }
            let mut d = -g;
            cap(&mut d, s.max_step);
            directions[1] = Some(d);
        }
        let accepted = directions
            .into_iter()
            .flatten()
            .find_map(|d| line_search_full(j, &x, e.value, g.dot(&d), &d));
        let Some((next, _)) = accepted else {
            converged = g.norm() <= 1e-6 * (1.0 + e.value.abs());
            break;
        };
        iterations += 1;
        let moved = (to_vec(&next) - to_vec(&x)).norm();
        x = next;
        if moved <= 1e-12 * (1.0 + to_vec(&x).norm()) {
            converged = true;
            break;
        }
    }
    if !converged && iterations == s.max_iterations {
        converged = j.eval(&x).gradient.norm() <= s.tolerance;
    }
    FullResult {
        point: x,
        iterations,
        converged,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_form_eigen_matches_definition() {
        for h in [
            Matrix2::new(3.0, 1.0, 1.0, -2.0),
            Matrix2::new(2.0, 0.0, 0.0, 2.0),
            Matrix2::new(-1.0, 4.0, 4.0, 0.5),
            Matrix2::new(0.0, -2.0, -2.0, 5.0),
        ] {
            let (l, v) = eigen2(&h);
            assert!(l[0] <= l[1]);
            for k in 0..2 {
                assert!((v[k].norm() - 1.0).abs() < 1e-12);
                let r = h * v[k] - v[k] * l[k];
                assert!(r.norm() < 1e-12, "{h} {k} {r}");
            }
        }
    }
}
