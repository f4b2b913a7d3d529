//! Damped Newton with a backtracking (Armijo) line search for [`crate::Objective`].
//!
//! The Hessian is block diagonal, so a Newton step on the 12 variables is six independent
//! 2 x 2 solves; each block is iterated on its own until it converges. Inside an
//! obstacle the cost is not convex: the step uses the Hessian with its eigenvalues
//! replaced by their absolute values (floored), which is always a descent direction, and
//! at a stationary point that is not a minimum (a waypoint at the centre of a symmetric
//! obstacle) it steps along the direction of negative curvature.

use nalgebra::{Matrix2, Vector2};

use crate::objective::Objective;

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
