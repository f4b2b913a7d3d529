//! The embedded motion plan: the ego's kinematics blended with the retrieved
//! experience's path, timed by an intelligent-driver-model rollout behind whatever is (or
//! will shortly be) in that path.

use agent_driver_tools::frame::Vec2;
use serde::Serialize;

use super::{EmbeddedParams, SeenObject};
use crate::ego::{EgoState, Goal};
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

/// An object's half extent across and along the path (the path taken as straight).
fn extents(o: &SeenObject) -> (f64, f64) {
    let (sn, cs) = o.yaw.sin_cos();
    (
        0.5 * (o.width * cs.abs() + o.length * sn.abs()),
        0.5 * (o.length * cs.abs() + o.width * sn.abs()),
    )
}

/// The nearest object that is not in `base`'s path now but whose track comes within
/// `margin` metres sideways of the ego's box on that path in the next 3 s, ahead and
/// within reach (the path's length plus `look_ahead_min`): a pedestrian about to cross,
/// a car cutting in, cross traffic. The IDM rollout only anticipates `anticipation`
/// seconds and only what it could reach; such an object is a reason a remembered scene
/// may have braked for.
fn entering_path<'o>(
    base: &Waypoints,
    objects: &'o [SeenObject],
    margin: f64,
    p: &EmbeddedParams,
) -> Option<&'o SeenObject> {
    let path = Path::new(base);
    let reach = path.length() + p.look_ahead_min;
    let half = p.ego_width / 2.0;
    // sideways from the path, or from straight ahead (the kinematic path bends with a
    // yaw rate that may be noise: a car closing in on the lane must count either way)
    let off = |q: Vec2| (q.y - path.lateral_at(q.x)).abs().min(q.y.abs());
    objects
        .iter()
        .filter(|o| {
            let (hwo, _) = extents(o);
            let now = o.at(0.0);
            let in_path_now =
                now.x > 0.0 && (now.y - path.lateral_at(now.x)).abs() <= half + p.path_margin + hwo;
            // people on foot or on two wheels can step out where a car could not, and a
            // car standing at the kerb can hide one
            let standing = o.at(0.0).distance(o.at(0.5)) / 0.5 < p.experience_blocked_speed;
            let margin = if is_vulnerable(&o.category) || standing {
                margin.max(p.experience_vulnerable_margin)
            } else {
                margin
            };
            !in_path_now
                && (0..=WAYPOINTS).any(|k| {
                    let q = o.at(k as f64 * DT);
                    q.x > 0.0 && q.x < reach && off(q) <= half + hwo + margin
                })
        })
        .min_by(|a, b| a.position.x.total_cmp(&b.position.x))
}

/// The nearest object in `path` now, ahead of the ego within 80 m: (gap between the
/// boxes along the path, its speed along it from its prediction or velocity).
fn leader_ahead(path: &Path, objects: &[SeenObject], p: &EmbeddedParams) -> Option<(f64, f64)> {
    leader_ahead_moving(path, objects, p).map(|(gap, v, _)| (gap, v))
}

/// [`leader_ahead`] with the leader's sideways speed, m/s.
fn leader_ahead_moving(
    path: &Path,
    objects: &[SeenObject],
    p: &EmbeddedParams,
) -> Option<(f64, f64, f64)> {
    let hl = p.ego_length / 2.0;
    objects
        .iter()
        .filter_map(|o| {
            let (hwo, hlo) = extents(o);
            let q = o.at(0.0);
            let gap = q.x - hlo - hl;
            let beside =
                (q.y - path.lateral_at(q.x)).abs() > p.ego_width / 2.0 + p.path_margin + hwo;
            // its speed along x: now, and at the end of the horizon as forecast (the
            // lower: a leader forecast to slow down is not one pulling away)
            let now = (o.at(0.1).x - q.x) / 0.1;
            let end = (o.at(3.0).x - o.at(2.5).x) / 0.5;
            (!beside && q.x > 0.0 && gap <= 80.0 && gap >= -hl - hlo)
                .then(|| (gap, now.min(end).max(0.0), (o.at(0.1).y - q.y).abs() / 0.1))
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
}

/// Pedestrians, cyclists and riders: road users who may step into the path.
fn is_vulnerable(category: &str) -> bool {
    matches!(
        category,
        "pedestrian" | "bicycle" | "cyclist" | "motorcycle" | "bicyclist" | "motorcyclist"
    )
}

/// Cumulative arc length from the ego at each waypoint.
fn arc_lengths(w: &Waypoints) -> [f64; WAYPOINTS] {
    let mut s = 0.0;
    let mut prev = Vec2::default();
    std::array::from_fn(|i| {
        s += prev.distance(w[i]);
        prev = w[i];
        s
    })
}

/// Speed over the last step of a plan, m/s.
fn end_speed(w: &Waypoints) -> f64 {
    if WAYPOINTS >= 2 {
        w[WAYPOINTS - 1].distance(w[WAYPOINTS - 2]) / DT
    } else {
        w[0].distance(Vec2::default()) / DT
    }
}

/// Blends the experience into the kinematic forecast with separate weights for its path
/// shape (`lateral`: where the waypoints lie) and its timing (`longitudinal`: how far
/// along that path the ego gets at each step). Equal weights are [`blend`] itself.
pub fn blend_gated(
    kin: &Waypoints,
    exp: Option<&Waypoints>,
    lateral: f64,
    longitudinal: f64,
) -> Waypoints {
    let Some(e) = exp else { return *kin };
    let (wt, wl) = (lateral.clamp(0.0, 1.0), longitudinal.clamp(0.0, 1.0));
    if (wt - wl).abs() < 1e-12 {
        return blend(kin, exp, wt);
    }
    let shape = Path::new(&blend(kin, exp, wt));
    let (sk, se) = (arc_lengths(kin), arc_lengths(e));
    std::array::from_fn(|i| shape.at(sk[i] * (1.0 - wl) + se[i] * wl))
}

/// How the retrieved experience is weighted into the embedded plan, and why.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ExperienceGate {
    /// The weight the memory's match gives it (`experience_weight` x score).
    pub weight: f64,
    /// The weight of its path shape (sideways) after the gating.
    pub lateral: f64,
    /// The weight of its timing (speed profile) after the gating.
    pub longitudinal: f64,
    /// The speed change over 3 s the current scene asks for: the IDM rollout of the
    /// kinematic forecast behind what is in its path, m/s (0 on a free road).
    pub scene_dv: f64,
    /// The experience's speed at 3 s minus the ego's speed now, m/s.
    pub experience_dv: f64,
    /// The part of the experience's speed change the scene gives no reason for, m/s.
    pub mismatch: f64,
    /// Why, in words (the trace's note).
    pub reason: String,
}

/// Gates the experience's longitudinal part by how well the current scene matches it.
///
/// The scene's demand is what the motion planner itself would do with no experience
/// (the kinematics timed by the IDM behind the objects in the path); the experience's
/// speed change over 3 s is compared with it. Braking where the scene brakes at least as
/// hard, or speeding up where the scene does at least as much, matches (the IDM keeps
/// the plan behind the objects either way); so does braking harder than the scene while
/// an object not in the path now may enter it within 3 s (a pedestrian at the kerb, a
/// car cutting in: what the remembered scene may have braked for and the IDM only
/// partly anticipates), or behind a leader whose gap and speed against the ego are those
/// of the leader in the remembered scene (read from its description). Any other
/// difference is a mismatch, and the
/// timing's weight falls linearly to zero at `experience_speed_mismatch` m/s. So a
/// braking memory on a free road, or an accelerating one behind a close leader, drops out
/// of the speed profile. The path shape keeps its weight where the way ahead is blocked
/// by a standing object or the mission goal turns; otherwise its sideways move at 3 s
/// (against the kinematic path) takes the weight down linearly to zero at
/// `experience_lateral_mismatch` metres, so a remembered lane change does not steer the
/// ego out of a clear lane.
pub fn gate_experience(
    ego: &EgoState,
    (kin, objects): (&Waypoints, &[SeenObject]),
    (exp, remembered): (&Waypoints, &[SeenObject]),
    weight: f64,
    p: &EmbeddedParams,
) -> ExperienceGate {
    let v0 = ego.speed();
    let (scene, note) = motion_plan(ego, kin, objects, p);
    let scene_dv = end_speed(&scene) - v0;
    let experience_dv = end_speed(exp) - v0;
    let brakes_within = experience_dv < 0.0 && scene_dv <= experience_dv;
    let speeds_within = experience_dv > 0.0 && scene_dv >= experience_dv;
    // braking for what may enter the path (which the IDM does not fully anticipate)
    let entering = entering_path(kin, objects, p.experience_reason_margin, p);
    let brakes_for_entering = experience_dv < scene_dv && entering.is_some();
    // braking behind a leader like the one the remembered scene had (gap, and speed
    // against the ego's): the memory may know how such leaders go on (they brake)
    let now_leader = leader_ahead(&Path::new(kin), objects, p);
    let then_leader = leader_ahead(&Path::new(exp), remembered, p);
    let then_speed = exp[0].distance(Vec2::default()) / DT;
    let same_leader = match (now_leader, then_leader) {
        (Some((g, vl)), Some((ge, vle))) => {
            (g - ge).abs() <= p.experience_leader_gap_tol
                && ((vl - v0) - (vle - then_speed)).abs() <= p.experience_leader_speed_tol
        }
        _ => false,
    };
    let brakes_for_leader = experience_dv < scene_dv && same_leader;
    // braking in a remembered scene that showed no reason for it either (no leader, nothing
    // entering its path): what it braked for was not in the perception (the road layout,
    // something hidden), so the two scenes cannot be told apart by what they show
    let then_entering = entering_path(exp, remembered, p.experience_reason_margin, p);
    let unexplained = p.experience_keep_unexplained
        && experience_dv < scene_dv
        && then_leader.is_none()
        && then_entering.is_none();
    let mismatch = if brakes_within
        || speeds_within
        || brakes_for_entering
        || brakes_for_leader
        || unexplained
    {
        0.0
    } else {
        (experience_dv - scene_dv).abs()
    };
    let w = weight.clamp(0.0, 1.0);
    let factor = if p.experience_speed_mismatch > 0.0 {
        (1.0 - mismatch / p.experience_speed_mismatch).clamp(0.0, 1.0)
    } else {
        1.0
    };
    let longitudinal = w * factor;
    // the path shape: a sideways move of the experience is kept where the way ahead is
    // blocked (the object that slows the scene stands) or the mission goal turns; going
    // forward on a clear way, it counts only as far as it stays near the kinematic path
    let standing = note
        .object
        .and_then(|id| objects.iter().find(|o| o.id == id))
        .map(|o| {
            let (a, b) = (o.at(0.0), o.at(0.1));
            a.distance(b) / 0.1 < p.experience_blocked_speed
        });
    let sideways = (exp[WAYPOINTS - 1].y - kin[WAYPOINTS - 1].y).abs();
    let (lateral, lateral_why) = if p.experience_lateral_mismatch <= 0.0 {
        (w, "lateral gating off".to_string())
    } else if ego.goal != Goal::Forward {
        (w, "the mission goal turns".to_string())
    } else if standing == Some(true) {
        (w, "the way ahead is blocked".to_string())
    } else {
        let f = (1.0 - sideways / p.experience_lateral_mismatch).clamp(0.0, 1.0);
        (
            w * f,
            format!(
                "the way ahead is clear and it moves {sideways:.2} m sideways of {:.2}",
                p.experience_lateral_mismatch
            ),
        )
    };
    let scene_why = match (&note.object, note.follows_at) {
        (Some(id), _) => format!("slowing for {} (id {id})", note.category),
        (None, Some(vl)) => format!("following a leader at {vl:.2} m/s"),
        (None, None) => "free road: nothing in the path slows the ego".to_string(),
    };
    let exp_why = if let (true, Some(o)) = (brakes_for_entering, entering) {
        format!(
            "brakes, and {} (id {}) may enter the path",
            o.category, o.id
        )
    } else if let (true, Some((g, vl)), Some((ge, vle))) =
        (brakes_for_leader, now_leader, then_leader)
    {
        format!(
            "brakes behind a leader like its own: {g:.1} m at {:+.1} m/s, it had {ge:.1} m at \
             {:+.1} m/s",
            vl - v0,
            vle - then_speed
        )
    } else if unexplained {
        "brakes where its own scene showed no reason either".to_string()
    } else if mismatch == 0.0 {
        "matches the scene".to_string()
    } else if experience_dv < scene_dv {
        "brakes more than the scene asks".to_string()
    } else {
        "speeds up more than the scene allows".to_string()
    };
    let reason = format!(
        "experience gating: weight {w:.2} -> longitudinal {longitudinal:.2}, lateral \
         {lateral:.2}; the scene asks {scene_dv:+.2} m/s over 3 s ({scene_why}), the \
         experience {experience_dv:+.2} m/s ({exp_why}, mismatch {mismatch:.2} m/s of \
         {:.2}); sideways: {lateral_why}",
        p.experience_speed_mismatch
    );
    ExperienceGate {
        weight: w,
        lateral,
        longitudinal,
        scene_dv,
        experience_dv,
        mismatch,
        reason,
    }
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
    /// The speed of the nearest object in the path ahead when it let the desired speed
    /// rise above the free path's (following a leader that drives away), m/s.
    pub follows_at: Option<f64>,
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
    let free = arc_lengths(base);
    let v_free_end = if WAYPOINTS >= 2 {
        (free[WAYPOINTS - 1] - free[WAYPOINTS - 2]) / DT
    } else {
        ego.speed()
    };
    let mut v_des = ego.speed().max(v_free_end).max(1.0);
    // the speed the ego cruised at over its history (the IDM's desired speed: behind a
    // slower leader the ego has slowed, and wants its cruise speed back once the leader
    // lets it, as a driver does; on its own it stays free-path timed)
    let cruise = ego
        .history
        .windows(2)
        .map(|w| w[0].distance(w[1]) / DT)
        .fold(0.0_f64, f64::max)
        .min(p.follow_max_speed);
    let hl = p.ego_length / 2.0;
    // Following: behind the nearest object in the path now, when it pulls away (faster
    // than the ego by `follow_min_lead`) and is farther than the headway gap at the
    // ego's speed (so the ego does not close up on a leader that may brake), the desired
    // speed may rise to a little above the leader's (as a driver who would go faster
    // than the queue), so the IDM settles at the leader's speed and a gap of at least
    // the headway instead of staying at the ego's own (lower) speed; the IDM's
    // interaction term still decides how close it gets.
    let nearest_ahead = leader_ahead(&path, objects, p);
    let mut follows_at = None;
    let room = p.idm_min_gap + ego.speed() * p.idm_headway;
    // the cruise speed only while the leader (if any) is beyond the headway gap: closer,
    // e.g. after a cut-in, the ego's own speed stays the desired one
    if p.history_cruise && cruise > v_des && nearest_ahead.is_none_or(|(gap, _)| gap > room) {
        v_des = cruise;
    }
    // nor behind a leader still moving sideways (cutting in: it may brake as it settles)
    let settled = leader_ahead_moving(&path, objects, p).is_some_and(|(_, _, vy)| vy < 0.5);
    if let Some((_, vl)) = nearest_ahead
        .filter(|(gap, vl)| *vl > ego.speed() + p.follow_min_lead && *gap > room && settled)
    {
        let want = (vl + p.follow_speed_margin).min(p.follow_max_speed);
        if want > v_des {
            v_des = want;
            follows_at = Some(vl);
        }
    }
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
        // behind a leader that let the desired speed rise, the IDM decides how far the ego
        // gets (past the free path's end if need be); otherwise the free path caps it
        let sk = if follows_at.is_some() {
            limited[k]
        } else {
            free[k].min(limited[k])
        }
        .max(last);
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
        follows_at,
    };
    (out, note)
}
