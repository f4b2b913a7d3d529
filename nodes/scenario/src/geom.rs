//! Plane geometry: vectors, poses, polylines with arc length, oriented boxes.

use std::ops::{Add, Mul, Sub};

/// A point or vector in the plane.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct V2 {
    /// x
    pub x: f64,
    /// y
    pub y: f64,
}

/// Shorthand constructor.
pub fn v2(x: f64, y: f64) -> V2 {
    V2 { x, y }
}

impl Add for V2 {
    type Output = V2;
    fn add(self, o: V2) -> V2 {
        v2(self.x + o.x, self.y + o.y)
    }
}
impl Sub for V2 {
    type Output = V2;
    fn sub(self, o: V2) -> V2 {
        v2(self.x - o.x, self.y - o.y)
    }
}
impl Mul<f64> for V2 {
    type Output = V2;
    fn mul(self, k: f64) -> V2 {
        v2(self.x * k, self.y * k)
    }
}

impl V2 {
    /// Dot product.
    pub fn dot(self, o: V2) -> f64 {
        self.x * o.x + self.y * o.y
    }
    /// z of the cross product.
    pub fn cross(self, o: V2) -> f64 {
        self.x * o.y - self.y * o.x
    }
    /// Length.
    pub fn norm(self) -> f64 {
        self.dot(self).sqrt()
    }
    /// Unit vector at angle `a`.
    pub fn unit(a: f64) -> V2 {
        v2(a.cos(), a.sin())
    }
    /// Rotated by `a` (counter-clockwise).
    pub fn rot(self, a: f64) -> V2 {
        let (s, c) = a.sin_cos();
        v2(c * self.x - s * self.y, s * self.x + c * self.y)
    }
    /// Left normal (rotated by +90 degrees).
    pub fn perp(self) -> V2 {
        v2(-self.y, self.x)
    }
}

/// Angle wrapped into (-pi, pi].
pub fn wrap(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a <= -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

/// A planar pose.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Pose2 {
    /// position
    pub p: V2,
    /// heading (rad, counter-clockwise from x)
    pub yaw: f64,
}

impl Pose2 {
    /// A world point in this pose's frame.
    pub fn to_local(&self, q: V2) -> V2 {
        (q - self.p).rot(-self.yaw)
    }
    /// A point of this pose's frame in the world.
    pub fn to_world(&self, q: V2) -> V2 {
        self.p + q.rot(self.yaw)
    }
}

/// A polyline with cumulative arc length.
#[derive(Debug, Clone)]
pub struct Polyline {
    /// vertices
    pub pts: Vec<V2>,
    /// arc length at each vertex
    pub s: Vec<f64>,
}

impl Polyline {
    /// From vertices (at least two distinct ones).
    pub fn new(pts: Vec<V2>) -> Self {
        let mut clean: Vec<V2> = Vec::with_capacity(pts.len());
        for p in pts {
            if clean.last().is_none_or(|q: &V2| (p - *q).norm() > 1e-6) {
                clean.push(p);
            }
        }
        let mut s = Vec::with_capacity(clean.len());
        let mut acc = 0.0;
        for (i, p) in clean.iter().enumerate() {
            if i > 0 {
                acc += (*p - clean[i - 1]).norm();
            }
            s.push(acc);
        }
        Polyline { pts: clean, s }
    }

    /// Straight line from `a` to `b`, a vertex every `step` metres.
    pub fn line(a: V2, b: V2, step: f64) -> Self {
        let n = (((b - a).norm() / step).ceil() as usize).max(1);
        Polyline::new(
            (0..=n)
                .map(|i| a + (b - a) * (i as f64 / n as f64))
                .collect(),
        )
    }

    /// Total length.
    pub fn length(&self) -> f64 {
        *self.s.last().unwrap_or(&0.0)
    }

    /// Point and heading at arc length `s` (extrapolated straight beyond the ends).
    pub fn at(&self, s: f64) -> (V2, f64) {
        let n = self.pts.len();
        let mut i = match self.s.binary_search_by(|x| x.total_cmp(&s)) {
            Ok(i) => i,
            Err(i) => i.saturating_sub(1),
        };
        i = i.min(n - 2);
        let a = self.pts[i];
        let b = self.pts[i + 1];
        let seg = self.s[i + 1] - self.s[i];
        let t = (s - self.s[i]) / seg;
        let d = b - a;
        (a + d * t, d.y.atan2(d.x))
    }

    /// Pose at arc length `s`, shifted `d` metres to the left.
    pub fn pose_at(&self, s: f64, d: f64) -> Pose2 {
        let (p, yaw) = self.at(s);
        Pose2 {
            p: p + V2::unit(yaw).perp() * d,
            yaw,
        }
    }

    /// Arc length and signed lateral offset (left positive) of the nearest point.
    pub fn project(&self, q: V2) -> (f64, f64) {
        self.project_within(q, f64::NEG_INFINITY, f64::INFINITY)
    }

    /// Like [`Polyline::project`], searching only the segments that overlap arc lengths
    /// [s_lo, s_hi] (a point that is known to be near that stretch).
    pub fn project_within(&self, q: V2, s_lo: f64, s_hi: f64) -> (f64, f64) {
        let mut best = (f64::INFINITY, 0.0, 0.0);
        let n = self.pts.len();
        let i_lo = self
            .s
            .partition_point(|x| *x < s_lo)
            .saturating_sub(1)
            .min(n - 2);
        let i_hi = self
            .s
            .partition_point(|x| *x <= s_hi)
            .clamp(i_lo + 1, n - 1);
        for i in i_lo..i_hi {
            let a = self.pts[i];
            let d = self.pts[i + 1] - a;
            let len2 = d.dot(d);
            let mut t = (q - a).dot(d) / len2;
            if i > 0 {
                t = t.max(0.0);
            }
            if i + 2 < n {
                t = t.min(1.0);
            }
            let foot = a + d * t;
            let dist = (q - foot).norm();
            if dist < best.0 {
                let len = len2.sqrt();
                best = (dist, self.s[i] + t * len, d.cross(q - a) / len);
            }
        }
        (best.1, best.2)
    }

    /// The polyline shifted `d` metres to the left.
    pub fn offset(&self, d: f64) -> Polyline {
        let n = self.pts.len();
        let pts = (0..n)
            .map(|i| {
                let a = self.pts[i.saturating_sub(1)];
                let b = self.pts[(i + 1).min(n - 1)];
                let dir = b - a;
                self.pts[i] + dir.perp() * (d / dir.norm())
            })
            .collect();
        Polyline::new(pts)
    }

    /// The same points in reverse order.
    pub fn reversed(&self) -> Polyline {
        Polyline::new(self.pts.iter().rev().copied().collect())
    }

    /// Joins another polyline onto the end.
    pub fn join(&self, o: &Polyline) -> Polyline {
        let mut pts = self.pts.clone();
        pts.extend_from_slice(&o.pts);
        Polyline::new(pts)
    }
}

/// Circular arc around `c` of radius `r` from angle `a0` to `a1`, a vertex every ~`step` m.
pub fn arc(c: V2, r: f64, a0: f64, a1: f64, step: f64) -> Polyline {
    let n = (((a1 - a0).abs() * r / step).ceil() as usize).max(2);
    Polyline::new(
        (0..=n)
            .map(|i| c + V2::unit(a0 + (a1 - a0) * i as f64 / n as f64) * r)
            .collect(),
    )
}

/// Cubic Bezier curve with `n` segments.
pub fn bezier(p0: V2, p1: V2, p2: V2, p3: V2, n: usize) -> Polyline {
    Polyline::new(
        (0..=n)
            .map(|i| {
                let t = i as f64 / n as f64;
                let u = 1.0 - t;
                p0 * (u * u * u)
                    + p1 * (3.0 * u * u * t)
                    + p2 * (3.0 * u * t * t)
                    + p3 * (t * t * t)
            })
            .collect(),
    )
}

/// An oriented box (rectangle): centre, heading, length along the heading, width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OBox {
    /// centre and heading
    pub pose: Pose2,
    /// extent along the heading
    pub length: f64,
    /// extent across the heading
    pub width: f64,
}

impl OBox {
    /// The four corners, counter-clockwise.
    pub fn corners(&self) -> [V2; 4] {
        let hl = self.length / 2.0;
        let hw = self.width / 2.0;
        [v2(hl, hw), v2(-hl, hw), v2(-hl, -hw), v2(hl, -hw)].map(|c| self.pose.to_world(c))
    }

    /// Whether `q` lies inside (borders included).
    pub fn contains(&self, q: V2) -> bool {
        let l = self.pose.to_local(q);
        l.x.abs() <= self.length / 2.0 && l.y.abs() <= self.width / 2.0
    }

    /// Whether two boxes overlap (separating axis test).
    pub fn overlaps(&self, o: &OBox) -> bool {
        let a = self.corners();
        let b = o.corners();
        for axis_yaw in [
            self.pose.yaw,
            self.pose.yaw + std::f64::consts::FRAC_PI_2,
            o.pose.yaw,
            o.pose.yaw + std::f64::consts::FRAC_PI_2,
        ] {
            let ax = V2::unit(axis_yaw);
            let (mut amin, mut amax) = (f64::INFINITY, f64::NEG_INFINITY);
            let (mut bmin, mut bmax) = (f64::INFINITY, f64::NEG_INFINITY);
            for c in a {
                let p = c.dot(ax);
                amin = amin.min(p);
                amax = amax.max(p);
            }
            for c in b {
                let p = c.dot(ax);
                bmin = bmin.min(p);
                bmax = bmax.max(p);
            }
            if amax < bmin || bmax < amin {
                return false;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polyline_projection_and_offset() {
        let l = Polyline::line(v2(0.0, 0.0), v2(10.0, 0.0), 1.0);
        assert!((l.length() - 10.0).abs() < 1e-9);
        let (s, d) = l.project(v2(3.0, 2.0));
        assert!((s - 3.0).abs() < 1e-9 && (d - 2.0).abs() < 1e-9);
        let (s, _) = l.project(v2(-2.0, 0.0));
        assert!((s + 2.0).abs() < 1e-9, "extrapolated before the start: {s}");
        let o = l.offset(-3.5);
        assert!((o.pts[4].y + 3.5).abs() < 1e-9);
        let p = l.pose_at(5.0, 1.0);
        assert!((p.p.x - 5.0).abs() < 1e-9 && (p.p.y - 1.0).abs() < 1e-9);
        let c = arc(v2(0.0, 0.0), 10.0, 0.0, 1.0, 0.5);
        assert!((c.length() - 10.0).abs() < 0.01);
    }

    #[test]
    fn box_overlap() {
        let a = OBox {
            pose: Pose2 {
                p: v2(0.0, 0.0),
                yaw: 0.0,
            },
            length: 4.0,
            width: 2.0,
        };
        let mut b = a;
        b.pose.p = v2(3.9, 0.0);
        assert!(a.overlaps(&b));
        b.pose.p = v2(4.1, 0.0);
        assert!(!a.overlaps(&b));
        b.pose.yaw = 0.7;
        b.pose.p = v2(0.0, 2.2);
        assert!(a.overlaps(&b));
        assert!(a.contains(v2(1.9, 0.9)) && !a.contains(v2(2.1, 0.0)));
    }
}
