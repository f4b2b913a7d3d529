//! Scene families: the road layout, the traffic and the events of one scene.

use std::f64::consts::FRAC_PI_2;

use crate::geom::{arc, bezier, v2, OBox, Polyline, Pose2, V2};
use crate::map::{Area, RoadMap, LANE_WIDTH, SHOULDER};
use crate::rng::Rng;
use crate::sim::{Agent, Kind, LaneMotion, Motion, StopGo, WalkMotion, World};

/// Ego box length (the reference's CAR_LENGTH).
pub const EGO_LENGTH: f64 = 4.084;
/// Ego box width (the reference's CAR_WIDTH).
pub const EGO_WIDTH: f64 = 1.85;

/// The kinds of scenes the generator makes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Family {
    /// the vehicle ahead brakes hard
    LeadBrake,
    /// a vehicle from the neighbouring lane cuts in close ahead
    CutIn,
    /// parked cars partly in the lane and a stopped vehicle blocking it
    Parked,
    /// pedestrians crossing at a crosswalk
    Crosswalk,
    /// a pedestrian crossing mid-block from between parked cars
    Jaywalk,
    /// a four-way intersection: left/right turn or straight, oncoming and crossing traffic
    Intersection,
    /// a curved road with oncoming traffic and a cyclist ahead
    Curve,
    /// nothing in the way: a straight or gently curved road at 5..18 m/s; the expert keeps
    /// its speed (lateral acceleration in the bends at most 1.5 m/s^2)
    FreeRoad,
    /// a leader faster than the ego pulls away; the expert speeds up to the leader's speed
    FollowFaster,
    /// a slower leader ahead; the expert closes in and settles at its speed and a headway gap
    FollowSlower,
    /// the leader brakes to a stop, stands, and drives off; the expert stops behind it and
    /// drives off after it
    StopAndGo,
    /// a vehicle stands in the ego lane and the next lane is free; the expert changes lane
    LaneChange,
    /// a stopped or slow vehicle in the ego lane within 3 s at the current speed: a plan
    /// that keeps speed straight ahead collides; the expert brakes or swerves
    NaiveCollision,
}

/// The families of `bags/val` and `bags/train` (and the default `--mix`), in a fixed order.
pub const CLASSIC_FAMILIES: [Family; 7] = [
    Family::LeadBrake,
    Family::CutIn,
    Family::Parked,
    Family::Crosswalk,
    Family::Jaywalk,
    Family::Intersection,
    Family::Curve,
];

/// The families added for free driving, following and naive-plan collisions (issue #16),
/// in `bags/val_extra` and `bags/train_extra`.
pub const EXTRA_FAMILIES: [Family; 6] = [
    Family::FreeRoad,
    Family::FollowFaster,
    Family::FollowSlower,
    Family::StopAndGo,
    Family::LaneChange,
    Family::NaiveCollision,
];

/// Every family, in a fixed order (the classic ones first).
pub const FAMILIES: [Family; 13] = [
    Family::LeadBrake,
    Family::CutIn,
    Family::Parked,
    Family::Crosswalk,
    Family::Jaywalk,
    Family::Intersection,
    Family::Curve,
    Family::FreeRoad,
    Family::FollowFaster,
    Family::FollowSlower,
    Family::StopAndGo,
    Family::LaneChange,
    Family::NaiveCollision,
];

impl Family {
    /// The name used in `--mix` and in scene tokens.
    pub fn name(self) -> &'static str {
        match self {
            Family::LeadBrake => "lead_brake",
            Family::CutIn => "cut_in",
            Family::Parked => "parked",
            Family::Crosswalk => "crosswalk",
            Family::Jaywalk => "jaywalk",
            Family::Intersection => "intersection",
            Family::Curve => "curve",
            Family::FreeRoad => "free_road",
            Family::FollowFaster => "follow_faster",
            Family::FollowSlower => "follow_slower",
            Family::StopAndGo => "stop_and_go",
            Family::LaneChange => "lane_change",
            Family::NaiveCollision => "naive_collision",
        }
    }
    /// Whether the family is one of [`EXTRA_FAMILIES`] (their variants are chosen by their
    /// own acceptance rule, not by naive-plan conflicts).
    pub fn is_extra(self) -> bool {
        EXTRA_FAMILIES.contains(&self)
    }
    /// Parses a family name.
    pub fn from_name(s: &str) -> Option<Family> {
        FAMILIES.iter().copied().find(|f| f.name() == s)
    }
}

/// The static map and the initial world of one scene.
#[derive(Debug, Clone)]
pub struct Scene {
    /// family
    pub family: Family,
    /// roads
    pub map: RoadMap,
    /// agents (index 0 = ego)
    pub world: World,
}

struct Builder<'a> {
    rng: &'a mut Rng,
    map: RoadMap,
    agents: Vec<Agent>,
}

fn size(kind: Kind, rng: &mut Rng) -> (f64, f64, f64) {
    match kind {
        Kind::Car => (
            rng.range(4.2, 4.9),
            rng.range(1.8, 2.0),
            rng.range(1.45, 1.7),
        ),
        Kind::Truck => (
            rng.range(6.5, 9.0),
            rng.range(2.3, 2.5),
            rng.range(2.8, 3.4),
        ),
        Kind::Bus => (
            rng.range(10.5, 12.5),
            rng.range(2.5, 2.6),
            rng.range(3.0, 3.3),
        ),
        Kind::Cyclist => (1.8, 0.7, 1.7),
        Kind::Pedestrian => (
            rng.range(0.5, 0.75),
            rng.range(0.5, 0.7),
            rng.range(1.55, 1.9),
        ),
    }
}

fn lane_motion(path: &Polyline, s: f64, d: f64, v: f64, v0: f64) -> LaneMotion {
    LaneMotion {
        path: path.clone(),
        s,
        v,
        d,
        d_target: d,
        vlat: 0.0,
        v0,
        a_max: 1.5,
        b: 3.0,
        headway: 1.2,
        s0: 2.5,
        brake_at: None,
        change_at: None,
        parked: false,
        stop_go: None,
        pass_gap: 30.0,
    }
}

impl Builder<'_> {
    fn ego(&mut self, path: &Polyline, s: f64, v: f64) {
        let mut m = lane_motion(path, s, 0.0, v, v);
        m.a_max = 1.8;
        m.b = 2.5;
        m.headway = 1.4;
        m.s0 = 3.0;
        self.agents.insert(
            0,
            Agent {
                id: 0,
                kind: Kind::Car,
                length: EGO_LENGTH,
                width: EGO_WIDTH,
                height: 1.6,
                motion: Motion::Lane(m),
            },
        );
    }

    fn add(&mut self, kind: Kind, m: LaneMotion) -> usize {
        let (l, w, h) = size(kind, self.rng);
        let id = self.agents.len() as u32 + 1;
        self.agents.push(Agent {
            id,
            kind,
            length: l,
            width: w,
            height: h,
            motion: Motion::Lane(m),
        });
        self.agents.len() - 1
    }

    fn vehicle(&mut self, path: &Polyline, s: f64, v: f64) -> usize {
        let kind = match self.rng.index(10) {
            0 => Kind::Truck,
            1 => Kind::Bus,
            _ => Kind::Car,
        };
        let v0 = v * self.rng.range(1.0, 1.15);
        self.add(kind, lane_motion(path, s, 0.0, v, v0))
    }

    fn parked(&mut self, kind: Kind, path: &Polyline, s: f64, d: f64) -> usize {
        let mut m = lane_motion(path, s, d, 0.0, 0.0);
        m.parked = true;
        self.add(kind, m)
    }

    fn walker(&mut self, from: V2, to: V2, speed: f64, start: f64) {
        let (l, w, h) = size(Kind::Pedestrian, self.rng);
        let id = self.agents.len() as u32 + 1;
        self.agents.push(Agent {
            id,
            kind: Kind::Pedestrian,
            length: l,
            width: w,
            height: h,
            motion: Motion::Walk(WalkMotion {
                from,
                to,
                speed,
                start,
            }),
        });
    }

    /// Traffic in a lane: vehicles spaced 18..40 m apart over [s0, s1].
    fn stream(&mut self, path: &Polyline, s0: f64, s1: f64, v: f64, skip: impl Fn(f64) -> bool) {
        let mut s = s0 + self.rng.range(0.0, 20.0);
        while s < s1 {
            if !skip(s) {
                self.vehicle(path, s, v);
            }
            s += self.rng.range(18.0, 40.0) + v * 1.2;
        }
    }

    /// A crosswalk across a road at arc length `s` of `reference`, spanning `[-right, left]`.
    fn crosswalk(&mut self, reference: &Polyline, s: f64, right: f64, left: f64) -> (V2, V2) {
        let (p, yaw) = reference.at(s);
        let n = V2::unit(yaw).perp();
        let centre = p + n * ((left - right) / 2.0);
        self.map.crossings.push(OBox {
            pose: Pose2 { p: centre, yaw },
            length: 4.0,
            width: left + right,
        });
        (p - n * (right + 1.5), p + n * (left + 1.5))
    }

    fn finish(self, family: Family, ego_lanes: Vec<f64>) -> Scene {
        let mut agents = self.agents;
        for (i, a) in agents.iter_mut().enumerate() {
            a.id = i as u32;
        }
        Scene {
            family,
            map: self.map,
            world: World {
                agents,
                ego_lanes,
                t: 0.0,
            },
        }
    }
}

fn straight(len: f64) -> Polyline {
    Polyline::line(v2(-60.0, 0.0), v2(len, 0.0), 2.0)
}

/// Builds one scene of `family` from `rng`; `duration` is the simulated time in seconds.
pub fn build(family: Family, rng: &mut Rng, duration: f64) -> Scene {
    let mut b = Builder {
        rng,
        map: RoadMap::default(),
        agents: Vec::new(),
    };
    let v_ego = b.rng.range(8.0, 13.0);
    let reach = 60.0 + v_ego * duration + 120.0;
    let right_edge = |n: usize| n as f64 * LANE_WIDTH + SHOULDER;
    match family {
        Family::LeadBrake | Family::CutIn => {
            let reference = if b.rng.chance(0.5) {
                straight(reach)
            } else {
                let r = b.rng.range(300.0, 600.0) * if b.rng.chance(0.5) { 1.0 } else { -1.0 };
                let len = reach + 60.0;
                arc(
                    v2(-60.0, r),
                    r.abs(),
                    -FRAC_PI_2 * r.signum(),
                    -FRAC_PI_2 * r.signum() + len / r,
                    2.0,
                )
            };
            let n_back = 1 + b.rng.index(2);
            let (fwd, back) = b.map.add_road(&reference, 2, n_back);
            let lane = b.rng.index(2);
            let other = 1 - lane;
            let ego_path = fwd[lane].clone();
            b.ego(&ego_path, 60.0, v_ego);
            let shift = if other < lane {
                LANE_WIDTH
            } else {
                -LANE_WIDTH
            };
            if family == Family::LeadBrake {
                let gap = b.rng.range(12.0, 22.0);
                let lead = b.vehicle(&ego_path, 60.0 + gap + 4.5, v_ego);
                let tb = b.rng.range(1.5, (duration - 5.0).max(2.0));
                let decel = b.rng.range(5.5, 7.5);
                if let Motion::Lane(m) = &mut b.agents[lead].motion {
                    m.v0 = v_ego;
                    m.brake_at = Some((tb, decel));
                }
                if b.rng.chance(0.7) {
                    b.vehicle(&ego_path, 60.0 - 25.0 - v_ego, v_ego);
                }
                let other_path = fwd[other].clone();
                let v_o = v_ego * b.rng.range(0.8, 1.1);
                b.stream(&other_path, 40.0, 60.0 + reach * 0.5, v_o, |s| {
                    (s - 60.0).abs() < 30.0
                });
            } else {
                let other_path = fwd[other].clone();
                let ahead = b.rng.range(2.0, 8.0);
                let v_c = v_ego - b.rng.range(1.5, 4.5);
                let cutter = b.vehicle(&other_path, 60.0 + EGO_LENGTH + ahead, v_c);
                let tc = b.rng.range(1.0, (duration - 6.0).max(1.5));
                if let Motion::Lane(m) = &mut b.agents[cutter].motion {
                    m.v0 = v_c;
                    m.change_at = Some((tc, -shift));
                    // cut-in drivers accelerate little while merging
                    m.a_max = 1.0;
                }
                if b.rng.chance(0.6) {
                    let s_lead = 60.0 + b.rng.range(45.0, 70.0);
                    b.vehicle(&ego_path, s_lead, v_ego * 0.95);
                }
                b.stream(&other_path, 60.0 + 40.0, 60.0 + reach * 0.5, v_c, |_| false);
            }
            for l in &back {
                let v_b = b.rng.range(9.0, 14.0);
                b.stream(l, 0.0, reach + 60.0, v_b, |_| false);
            }
            b.finish(family, vec![0.0, shift])
        }
        Family::Parked | Family::Jaywalk => {
            let reference = straight(reach);
            let n_fwd = if family == Family::Parked {
                2
            } else {
                1 + b.rng.index(2)
            };
            let n_back = 1 + b.rng.index(2);
            let (fwd, back) = b.map.add_road(&reference, n_fwd, n_back);
            let ego_path = fwd[n_fwd - 1].clone();
            b.ego(&ego_path, 60.0, v_ego);
            let kerb = -right_edge(n_fwd);
            // parked cars on the shoulder, some reaching into the lane
            let intrude_max = if family == Family::Parked { 0.8 } else { 0.25 };
            let mut s = 60.0 + b.rng.range(15.0, 25.0);
            let mut slots = Vec::new();
            while s < 60.0 + reach * 0.6 {
                let w = 1.9;
                let intr = b.rng.range(0.0, intrude_max);
                // lane-relative offset so that the inner edge reaches `intr` into the lane
                let d = -LANE_WIDTH / 2.0 - w / 2.0 + intr;
                let kind = if b.rng.chance(0.15) {
                    Kind::Truck
                } else {
                    Kind::Car
                };
                b.parked(kind, &ego_path, s, d);
                slots.push(s);
                s += b.rng.range(7.0, 14.0);
            }
            let shift = LANE_WIDTH;
            let ego_lanes = if n_fwd == 2 {
                vec![0.0, shift]
            } else {
                vec![0.0]
            };
            if family == Family::Parked {
                // a vehicle standing in the lane (broken down, unloading)
                let sb = 60.0 + b.rng.range(35.0, 60.0);
                let kind = if b.rng.chance(0.5) {
                    Kind::Truck
                } else {
                    Kind::Car
                };
                let db = b.rng.range(-0.3, 0.3);
                b.parked(kind, &ego_path, sb, db);
                let left = fwd[0].clone();
                let v_l = v_ego * b.rng.range(0.9, 1.2);
                b.stream(&left, -20.0, 60.0 + reach * 0.6, v_l, |s| {
                    (s - 60.0).abs() < 9.0
                });
            } else {
                // the jaywalker steps out between two parked cars
                let k = b.rng.index(slots.len().saturating_sub(1).max(1));
                let sj = if slots.len() >= 2 {
                    (slots[k] + slots[k + 1]) / 2.0
                } else {
                    60.0 + 35.0
                };
                let sj = sj.clamp(60.0 + 20.0, 60.0 + 20.0 + v_ego * 4.0);
                let (p, yaw) = reference.at(sj);
                let n = V2::unit(yaw).perp();
                let from = p + n * (kerb - 0.5);
                let to = p + n * (right_edge(n_back) + 1.0);
                let speed = b.rng.range(1.2, 2.2);
                let t_arrive = (sj - 60.0) / v_ego;
                let start = (t_arrive - b.rng.range(1.0, 3.5)).max(0.0);
                b.walker(from, to, speed, start);
                // someone crossing from the far side too, sometimes
                if b.rng.chance(0.5) {
                    let sj2 = sj + b.rng.range(15.0, 30.0);
                    let (p2, _) = reference.at(sj2);
                    let sp2 = b.rng.range(1.0, 1.6);
                    let st2 = start + b.rng.range(0.0, 3.0);
                    b.walker(
                        p2 + n * (right_edge(n_back) + 1.0),
                        p2 + n * (kerb - 1.0),
                        sp2,
                        st2,
                    );
                }
            }
            for l in &back {
                let v_b = b.rng.range(9.0, 13.0);
                b.stream(l, 0.0, reach + 60.0, v_b, |_| false);
            }
            // pedestrians walking along the sidewalk
            for _ in 0..1 + b.rng.index(3) {
                let s0 = 60.0 + b.rng.range(-20.0, 60.0);
                let side = if b.rng.chance(0.5) {
                    kerb - 1.5
                } else {
                    right_edge(n_back) + 1.5
                };
                let (p, yaw) = reference.at(s0);
                let n = V2::unit(yaw).perp();
                let dir = if b.rng.chance(0.5) { 1.0 } else { -1.0 };
                let from = p + n * side;
                let sp = b.rng.range(1.0, 1.5);
                b.walker(from, from + V2::unit(yaw) * (dir * 40.0), sp, 0.0);
            }
            b.finish(family, ego_lanes)
        }
        Family::Crosswalk => {
            let reference = straight(reach);
            let n_fwd = 1 + b.rng.index(2);
            let n_back = 1 + b.rng.index(2);
            let (fwd, back) = b.map.add_road(&reference, n_fwd, n_back);
            let lane = b.rng.index(n_fwd);
            let ego_path = fwd[lane].clone();
            b.ego(&ego_path, 60.0, v_ego);
            let sc = 60.0 + b.rng.range(25.0, 50.0);
            let (rside, lside) = b.crosswalk(&reference, sc, right_edge(n_fwd), right_edge(n_back));
            let t_arrive = (sc - 60.0) / v_ego;
            for k in 0..1 + b.rng.index(4) {
                let speed = b.rng.range(1.0, 1.6);
                let jitter = v2(0.0, 0.0) + V2::unit(0.0) * b.rng.range(-1.5, 1.5);
                let (from, to) = if b.rng.chance(0.5) {
                    (rside, lside)
                } else {
                    (lside, rside)
                };
                let start = (t_arrive - b.rng.range(0.5, 4.0) + k as f64 * 0.8).max(0.0);
                b.walker(from + jitter, to + jitter, speed, start);
            }
            // a cyclist riding on the shoulder
            if b.rng.chance(0.6) {
                let last = fwd[n_fwd - 1].clone();
                let mut m = lane_motion(
                    &last,
                    60.0 + b.rng.range(10.0, 30.0),
                    -LANE_WIDTH / 2.0 - 0.8,
                    4.5,
                    5.0,
                );
                m.s0 = 2.0;
                b.add(Kind::Cyclist, m);
            }
            if n_fwd == 2 {
                let other = fwd[1 - lane].clone();
                b.stream(&other, 0.0, 60.0 + reach * 0.5, v_ego, |s| {
                    (s - 60.0).abs() < 20.0
                });
            }
            for l in &back {
                let v_b = b.rng.range(8.0, 12.0);
                b.stream(l, 0.0, reach + 60.0, v_b, |_| false);
            }
            let ego_lanes = vec![0.0];
            b.finish(family, ego_lanes)
        }
        Family::Curve => {
            let r = b.rng.range(45.0, 110.0);
            let left = b.rng.chance(0.5);
            let sign = if left { 1.0 } else { -1.0 };
            let angle = b.rng.range(1.0, 1.7);
            // the bend starts 20..30 m ahead of the ego
            let a = Polyline::line(v2(-60.0, 0.0), v2(20.0, 0.0), 2.0);
            let c = v2(20.0, sign * r);
            let a0 = -sign * FRAC_PI_2;
            let bend = arc(c, r, a0, a0 + sign * angle, 2.0);
            let end_yaw = sign * angle;
            let end = *bend.pts.last().unwrap_or(&v2(0.0, 0.0));
            let tail = Polyline::line(end, end + V2::unit(end_yaw) * reach, 2.0);
            let reference = a.join(&bend).join(&tail);
            let n_fwd = 1 + b.rng.index(2);
            let n_back = 1 + b.rng.index(2);
            let (fwd, back) = b.map.add_road(&reference, n_fwd, n_back);
            let ego_path = fwd[n_fwd - 1].clone();
            let s_ego = 60.0 - b.rng.range(0.0, 10.0);
            b.ego(&ego_path, s_ego, v_ego);
            // sometimes a cyclist near the right edge of the ego lane, in the bend
            if b.rng.chance(0.6) {
                let sc = 60.0 + b.rng.range(25.0, 45.0);
                let vc = b.rng.range(4.0, 5.5);
                let mut m = lane_motion(&ego_path, sc, -0.9, vc, vc);
                m.s0 = 2.0;
                b.add(Kind::Cyclist, m);
            }
            if n_fwd == 2 {
                let o = fwd[0].clone();
                b.stream(&o, 0.0, 60.0 + reach * 0.5, v_ego, |s| {
                    (s - 60.0).abs() < 15.0
                });
            }
            for l in &back {
                let v_b = b.rng.range(8.0, 12.0);
                b.stream(l, 0.0, reach + 120.0, v_b, |_| false);
            }
            let lanes = if n_fwd == 2 {
                vec![0.0, LANE_WIDTH]
            } else {
                vec![0.0]
            };
            b.finish(family, lanes)
        }
        Family::Intersection => intersection(b, v_ego, duration),
        Family::FreeRoad
        | Family::FollowFaster
        | Family::FollowSlower
        | Family::StopAndGo
        | Family::LaneChange
        | Family::NaiveCollision => extra(b, family, duration),
    }
}

/// Sets the ego's desired speed (the speed limit it would drive at on a free road).
fn set_ego_v0(b: &mut Builder<'_>, v0: f64) {
    if let Motion::Lane(m) = &mut b.agents[0].motion {
        m.v0 = v0;
    }
}

/// A vehicle in lane `path` whose rear is `gap` ahead of the front of an ego at arc
/// length `s_ego`, driving at `v` with desired speed exactly `v0`.
fn vehicle_ahead(
    b: &mut Builder<'_>,
    kind: Kind,
    path: &Polyline,
    s_ego: f64,
    gap: f64,
    v: f64,
    v0: f64,
) -> usize {
    let (l, w, h) = size(kind, b.rng);
    let id = b.agents.len() as u32 + 1;
    let mut m = lane_motion(path, s_ego + EGO_LENGTH / 2.0 + gap + l / 2.0, 0.0, v, v0);
    if v0 == 0.0 {
        m.parked = true;
    }
    b.agents.push(Agent {
        id,
        kind,
        length: l,
        width: w,
        height: h,
        motion: Motion::Lane(m),
    });
    b.agents.len() - 1
}

/// The families of [`EXTRA_FAMILIES`]: plain roads where the interest is the ego's speed
/// and gap, not dense traffic. Their random draws come after `build`'s first draw, so the
/// classic families are untouched by them.
fn extra(mut b: Builder<'_>, family: Family, duration: f64) -> Scene {
    let v = match family {
        Family::FreeRoad => b.rng.range(5.0, 18.0),
        Family::FollowFaster => b.rng.range(6.0, 11.0),
        Family::FollowSlower => b.rng.range(10.0, 14.0),
        Family::StopAndGo => b.rng.range(6.0, 11.0),
        _ => b.rng.range(8.0, 14.0),
    };
    let reach = 60.0 + (v + 4.0) * duration + 140.0;
    // free road: half of the scenes bend, at most 1.5 m/s^2 of lateral acceleration
    let reference = if family == Family::FreeRoad && b.rng.chance(0.5) {
        let r_min = (v * v / 1.5).max(150.0);
        let r = b.rng.range(r_min, r_min.max(500.0) + 100.0);
        let sign = if b.rng.chance(0.5) { 1.0 } else { -1.0 };
        let angle = (reach / r).min(1.4);
        let a = Polyline::line(v2(-60.0, 0.0), v2(20.0, 0.0), 2.0);
        let a0 = -sign * FRAC_PI_2;
        let bend = arc(v2(20.0, sign * r), r, a0, a0 + sign * angle, 2.0);
        let end = *bend.pts.last().unwrap_or(&v2(0.0, 0.0));
        let tail = Polyline::line(end, end + V2::unit(sign * angle) * reach, 2.0);
        a.join(&bend).join(&tail)
    } else {
        straight(reach)
    };
    let n_fwd = match family {
        Family::LaneChange => 2,
        Family::StopAndGo => 1,
        _ => 1 + b.rng.index(2),
    };
    let n_back = 1 + b.rng.index(2);
    let (fwd, back) = b.map.add_road(&reference, n_fwd, n_back);
    // the ego drives in the rightmost lane; the lane to its left is `LANE_WIDTH` away
    let ego_path = fwd[n_fwd - 1].clone();
    let s_ego = 60.0;
    b.ego(&ego_path, s_ego, v);
    let mut ego_lanes = vec![0.0];
    match family {
        Family::FreeRoad => {}
        Family::FollowFaster => {
            let v_l = v + b.rng.range(2.0, 4.0);
            let gap = 3.0 + v * b.rng.range(1.2, 1.8);
            vehicle_ahead(&mut b, Kind::Car, &ego_path, s_ego, gap, v_l, v_l);
            // the ego may drive a little faster than the leader: it settles at the
            // leader's speed, behind it
            let v0 = v_l + b.rng.range(1.0, 3.0);
            set_ego_v0(&mut b, v0);
        }
        Family::FollowSlower => {
            let v_l = v - b.rng.range(3.0, 6.0);
            let gap = b.rng.range(25.0, 40.0);
            let kind = if b.rng.chance(0.3) {
                Kind::Truck
            } else {
                Kind::Car
            };
            vehicle_ahead(&mut b, kind, &ego_path, s_ego, gap, v_l, v_l);
        }
        Family::StopAndGo => {
            let gap = 3.0 + 1.4 * v + b.rng.range(2.0, 6.0);
            let lead = vehicle_ahead(&mut b, Kind::Car, &ego_path, s_ego, gap, v, v);
            // the ego would drive faster than the queue (IDM settles behind a leader only
            // below its desired speed)
            let v0 = v + b.rng.range(2.0, 4.0);
            set_ego_v0(&mut b, v0);
            let sg = StopGo {
                brake: b.rng.range(0.3, 0.8),
                decel: b.rng.range(3.5, 4.5),
                hold: b.rng.range(3.5, 4.5),
                stopped_at: None,
                released: false,
            };
            if let Motion::Lane(m) = &mut b.agents[lead].motion {
                m.stop_go = Some(sg);
            }
        }
        Family::LaneChange => {
            let gap = b.rng.range(55.0, 75.0);
            // start the change early enough to pass without braking hard: the lateral
            // move takes about 3 s
            if let Motion::Lane(m) = &mut b.agents[0].motion {
                m.pass_gap = (4.0 * v + 5.0).max(30.0);
            }
            let kind = if b.rng.chance(0.4) {
                Kind::Truck
            } else {
                Kind::Car
            };
            let blocker = vehicle_ahead(&mut b, kind, &ego_path, s_ego, gap, 0.0, 0.0);
            if let Motion::Lane(m) = &mut b.agents[blocker].motion {
                let db = b.rng.range(-0.3, 0.3);
                m.d = db;
                m.d_target = db;
            }
            ego_lanes = vec![0.0, LANE_WIDTH];
            // the next lane is free near the ego; far ahead, traffic at about its speed
            let left = fwd[0].clone();
            if b.rng.chance(0.5) {
                let s_far = s_ego + b.rng.range(110.0, 150.0);
                b.vehicle(&left, s_far, v);
            }
        }
        _ => {
            // NaiveCollision
            let variant = b.rng.index(3);
            let kind = if b.rng.chance(0.3) {
                Kind::Truck
            } else {
                Kind::Car
            };
            if variant == 1 {
                // a slow vehicle: closing in faster than 3 s allow
                let v_s = b.rng.range(1.5, 4.0);
                let gap = (v - v_s) * b.rng.range(1.6, 2.5);
                vehicle_ahead(&mut b, kind, &ego_path, s_ego, gap, v_s, v_s);
            } else {
                // a stopped vehicle 2..2.7 s ahead: brake (one lane, or the next lane
                // taken) or go round it (variant 2, the next lane free)
                let gap = v * b.rng.range(2.0, 2.7);
                let blocker = vehicle_ahead(&mut b, kind, &ego_path, s_ego, gap, 0.0, 0.0);
                if let Motion::Lane(m) = &mut b.agents[blocker].motion {
                    let db = b.rng.range(-0.3, 0.3);
                    m.d = db;
                    m.d_target = db;
                }
                if variant == 2 && n_fwd == 2 {
                    ego_lanes = vec![0.0, LANE_WIDTH];
                }
            }
        }
    }
    for l in &back {
        if b.rng.chance(0.6) {
            let v_b = b.rng.range(8.0, 13.0);
            b.stream(l, 0.0, reach + 60.0, v_b, |_| false);
        }
    }
    b.finish(family, ego_lanes)
}

fn intersection(mut b: Builder<'_>, v_ego: f64, duration: f64) -> Scene {
    let half = 2.0 * LANE_WIDTH + SHOULDER;
    let arm_len = 140.0;
    b.map.drivable.push(Area::Rect(OBox {
        pose: Pose2 {
            p: v2(0.0, 0.0),
            yaw: 0.0,
        },
        length: 2.0 * half,
        width: 2.0 * half,
    }));
    // per arm (angle of the arm seen from the centre): outbound lanes and inbound lanes
    let mut outbound = Vec::new();
    let mut inbound = Vec::new();
    let mut crossings = Vec::new();
    for k in 0..4 {
        let phi = k as f64 * FRAC_PI_2;
        let u = V2::unit(phi);
        let reference = Polyline::line(u * half, u * (half + arm_len), 2.0);
        let (fwd, back) = b.map.add_road(&reference, 2, 2);
        let cw = b.crosswalk(&reference, 3.0, half, half);
        crossings.push(cw);
        outbound.push(fwd);
        inbound.push(back);
    }
    // route from arm `from` lane `li` to arm `to` lane `lo`
    let route = |from: usize, li: usize, to: usize, lo: usize| -> Polyline {
        let a: &Polyline = &inbound[from][li];
        let c: &Polyline = &outbound[to][lo];
        let p0 = *a.pts.last().unwrap_or(&V2::default());
        let p3 = c.pts[0];
        let (_, y0) = a.at(a.length());
        let (_, y3) = c.at(0.0);
        let k = (p3 - p0).norm() * 0.45;
        let mid = bezier(p0, p0 + V2::unit(y0) * k, p3 - V2::unit(y3) * k, p3, 24);
        a.join(&mid).join(c)
    };
    // ego comes in from the south arm (index 3)
    let turn = b.rng.index(3);
    let (to, li, lo) = match turn {
        0 => (2, 0, 0), // left: to the west arm, inner lanes
        1 => (0, 1, 1), // right: to the east arm, outer lanes
        _ => (1, b.rng.index(2), 0),
    };
    let ego_path = route(3, li, to, lo);
    let entry = inbound[3][li].length();
    let t_reach = b.rng.range(2.0, 4.5);
    let v = v_ego.min(11.0);
    b.ego(&ego_path, (entry - v * t_reach).max(5.0), v);
    // oncoming from the north (arm 1): straight or turning left across the ego
    let on_turn = b.rng.index(3);
    let on_path = match on_turn {
        0 => route(1, 0, 0, 0), // their left turn goes east, across the ego's path
        1 => route(1, 1, 2, 1), // right turn to the west
        _ => route(1, 1, 3, 1),
    };
    let v_on = b.rng.range(7.0, 11.0);
    let on_entry = inbound[1][if on_turn == 0 { 0 } else { 1 }].length();
    let t_on = b.rng.range(1.0, 6.0);
    b.vehicle(&on_path, (on_entry - v_on * t_on).max(2.0), v_on);
    // crossing traffic from the east and the west, going straight
    for (arm, out) in [(0usize, 2usize), (2, 0)] {
        if b.rng.chance(0.7) {
            let lane = b.rng.index(2);
            let p = route(arm, lane, out, lane);
            let v_c = b.rng.range(7.0, 12.0);
            let t_c = b.rng.range(0.5, 8.0);
            let e = inbound[arm][lane].length();
            b.vehicle(&p, (e - v_c * t_c).max(2.0), v_c);
        }
    }
    // a leader ahead of the ego on the same route, sometimes
    if b.rng.chance(0.4) {
        let s = (entry - v * t_reach).max(5.0) + b.rng.range(20.0, 30.0);
        b.vehicle(&ego_path, s, v);
    }
    // parked and queued traffic leaving on the outbound lanes further away
    let outs = outbound[to][lo].clone();
    b.stream(&outs, 30.0, arm_len, 9.0, |_| false);
    // pedestrians on the crosswalk the ego turns across (exit arm), and on others
    let t_ex = t_reach + 2.5;
    for _ in 0..1 + b.rng.index(3) {
        let (p, q) = crossings[to];
        let (from, dst) = if b.rng.chance(0.5) { (p, q) } else { (q, p) };
        let start = (t_ex - b.rng.range(0.0, 5.0)).max(0.0);
        let sp = b.rng.range(1.0, 1.6);
        b.walker(from, dst, sp, start);
    }
    let arm = b.rng.index(4);
    let (p, q) = crossings[arm];
    let st = b.rng.range(0.0, duration * 0.5);
    let sp = b.rng.range(1.0, 1.5);
    b.walker(p, q, sp, st);
    b.finish(Family::Intersection, vec![0.0])
}
