//! The embedded motion plan: the ego's kinematics blended with the retrieved
//! experience's path, timed by an intelligent-driver-model rollout behind whatever is (or
//! will shortly be) in that path.

use agent_driver_tools::frame::Vec2;
use serde::Serialize;

use super::{EmbeddedParams, SeenObject};
use crate::ego::EgoState;
use crate::motion::{Waypoints, DT, WAYPOINTS};

/// A polyline from the ego (origin) through `pts`, walked by arc length.
struct Path {
    pts: Vec<Vec2>,
    cum: Vec<f64>,
}

impl Path {
    fn new(w: &Waypoints) -> Path {
        let mut pts = vec![Vec2::default()];
        let mut cum = vec![0.0];
        for p in w {
            let last = *pts.last().unwrap_or(&Vec2::default());
            let d = last.distance(*p);
            if d > 1e-6 {
                cum.push(cum.last().copied().unwrap_or(0.0) + d);
                pts.push(*p);
            }
        }
        Path { pts, cum }
    }

    fn length(&self) -> f64 {
        self.cum.last().copied().unwrap_or(0.0)
    }

    /// The point at arc length `s`, continuing straight past the end.
    fn at(&self, s: f64) -> Vec2 {
        let n = self.pts.len();
        if n < 2 {
            return Vec2::new(s.max(0.0), 0.0);
        }
        let i = match self.cum.iter().position(|c| *c >= s) {
            Some(0) => 1,
            Some(i) => i,
            None => n - 1,
        };
        let (a, b) = (self.pts[i - 1], self.pts[i]);
        let seg = self.cum[i] - self.cum[i - 1];
        let w = (s - self.cum[i - 1]) / seg;
        Vec2::new(a.x + (b.x - a.x) * w, a.y + (b.y - a.y) * w)
    }

    /// The path's sideways offset where it reaches `x` forward (straight on past the end).
    fn lateral_at(&self, x: f64) -> f64 {
        let n = self.pts.len();
        if n < 2 {
            return 0.0;
        }
        for i in 1..n {
            let (a, b) = (self.pts[i - 1], self.pts[i]);
            if x <= b.x && b.x > a.x {
                let w = ((x - a.x) / (b.x - a.x)).clamp(0.0, 1.0);
                return a.y + (b.y - a.y) * w;
            }
        }
        let (a, b) = (self.pts[n - 2], self.pts[n - 1]);
        if b.x - a.x > 1e-6 {
            b.y + (b.y - a.y) / (b.x - a.x) * (x - b.x)
        } else {
            b.y
        }
    }
}

/// The kinematic forecast: constant yaw rate, speed changing by `accel_gain` x the
/// measured forward acceleration (never below zero).
pub fn kinematic_plan(ego: &EgoState, p: &EmbeddedParams) -> Waypoints {
    let mut v = ego.speed();
    let a = ego.acceleration.x * p.accel_gain;
    let w = if v > 0.5 { ego.yaw_rate } else { 0.0 };
    let (mut x, mut y, mut th) = (0.0_f64, 0.0_f64, 0.0_f64);
    let h = 0.05;
    let per = (DT / h).round() as usize;
    let mut out = [Vec2::default(); WAYPOINTS];
    for slot in out.iter_mut() {
        for _ in 0..per {
            v = (v + a * h).max(0.0);
            x += v * th.cos() * h;
            y += v * th.sin() * h;
            th += w * h;
        }
        *slot = Vec2::new(x, y);
    }
    out
}

/// Blends the kinematic forecast with an experience's driven trajectory (base_link of
/// its own frame) by `weight` in [0, 1].
pub fn blend(kin: &Waypoints, exp: Option<&Waypoints>, weight: f64) -> Waypoints {
    let Some(e) = exp else { return *kin };
    let w = weight.clamp(0.0, 1.0);
    std::array::from_fn(|i| {
        Vec2::new(
            kin[i].x * (1.0 - w) + e[i].x * w,
            kin[i].y * (1.0 - w) + e[i].y * w,
        )
    })
}

/// What the motion planner decided about the leading object, for the trace.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LeaderNote {
    /// Id of the object that constrained the plan most, if any.
    pub object: Option<u32>,
    /// Its class.
    pub category: String,
    /// Metres the plan was shortened at 3 s compared with the free path.
    pub shortened_by: f64,
}

/// The embedded motion plan: `base` (kinematics blended with experience) gives the path
/// and the free timing; an IDM rollout behind the objects in that path limits how far
/// along it the ego gets at each step.
pub fn motion_plan(
    ego: &EgoState,
    base: &Waypoints,
    objects: &[SeenObject],
    p: &EmbeddedParams,
) -> (Waypoints, LeaderNote) {
    let path = Path::new(base);
    let free: Vec<f64> = {
        let mut s = 0.0;
        let mut prev = Vec2::default();
        base.iter()
            .map(|q| {
                s += prev.distance(*q);
                prev = *q;
                s
            })
            .collect()
    };
    let v_free_end = if WAYPOINTS >= 2 {
        (free[WAYPOINTS - 1] - free[WAYPOINTS - 2]) / DT
    } else {
        ego.speed()
    };
    let v_des = ego.speed().max(v_free_end).max(1.0);
    // the object's extent across and along the path (path taken as straight here)
    let extents = |o: &SeenObject| {
        let (sn, cs) = o.yaw.sin_cos();
        (
            0.5 * (o.width * cs.abs() + o.length * sn.abs()),
            0.5 * (o.length * cs.abs() + o.width * sn.abs()),
        )
    };
    let idm = |v: f64, gap: f64, vl: f64| {
        let dv = v - vl;
        let s_star = p.idm_min_gap
            + (v * p.idm_headway + v * dv / (2.0 * (p.idm_accel * p.idm_decel).sqrt())).max(0.0);
        p.idm_accel * (1.0 - (v / v_des).powi(4) - (s_star / gap.max(0.05)).powi(2))
    };
    // look-ahead offsets: now, then every 0.5 s up to `anticipation`
    let mut look = vec![0.0];
    let mut d = 0.5;
    while d <= p.anticipation + 1e-9 {
        look.push(d);
        d += 0.5;
    }
    let h = 0.05;
    let per = (DT / h).round() as usize;
    let (mut s, mut v) = (0.0_f64, ego.speed());
    let mut limited = [0.0; WAYPOINTS];
    let mut any_leader = false;
    let mut leader_id: Option<(u32, String)> = None;
    let hl = p.ego_length / 2.0;
    for (k, slot) in limited.iter_mut().enumerate() {
        for j in 0..per {
            let tau = (k * per + j) as f64 * h;
            let mut a = p.idm_accel * (1.0 - (v / v_des).powi(4));
            let mut worst: Option<(u32, &str)> = None;
            for o in objects {
                let (hwo, hlo) = extents(o);
                for d in &look {
                    let q = o.at(tau + d);
                    if (q.y - path.lateral_at(q.x)).abs() > p.ego_width / 2.0 + p.path_margin + hwo
                    {
                        continue;
                    }
                    let gap = q.x - hlo - s - hl;
                    if q.x <= s || gap > 80.0 || gap < -hl - hlo {
                        continue;
                    }
                    // a future position counts only while the ego could get there
                    if *d > 0.0 && gap > v * d + 12.0 {
                        continue;
                    }
                    let vl = ((o.at(tau + d + 0.1).x - q.x) / 0.1).max(0.0);
                    any_leader = true;
                    let acc = idm(v, gap, vl);
                    if acc < a {
                        a = acc;
                        worst = Some((o.id, &o.category));
                    }
                }
            }
            if let (Some((id, cat)), true) = (worst, a < 0.0) {
                if leader_id.is_none() {
                    leader_id = Some((id, cat.to_string()));
                }
            }
            let a = a.clamp(-p.idm_max_decel, p.idm_accel);
            v = (v + a * h).max(0.0);
            s += v * h;
        }
        *slot = s;
    }
    if !any_leader {
        return (*base, LeaderNote::default());
    }
    let mut out = [Vec2::default(); WAYPOINTS];
    let mut last = 0.0_f64;
    for k in 0..WAYPOINTS {
        let sk = free[k].min(limited[k]).max(last);
        last = sk;
        out[k] = if (sk - free[k]).abs() < 1e-9 {
            base[k]
        } else {
            path.at(sk.min(path.length().max(sk)))
        };
    }
    let note = LeaderNote {
        shortened_by: (free[WAYPOINTS - 1] - last).max(0.0),
        object: leader_id.as_ref().map(|l| l.0),
        category: leader_id.map(|l| l.1).unwrap_or_default(),
    };
    (out, note)
}
