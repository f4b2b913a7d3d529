//! Agents and the simulation loop: IDM lane following, scripted events (hard braking,
//! cut-ins), walking pedestrians, and the expert ego (yields, changes lane around blockages).

use crate::geom::{wrap, OBox, Polyline, Pose2, V2};

/// Simulation step (s); keyframes are every fifth step.
pub const DT: f64 = 0.1;

/// Object classes the generator places.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// passenger car
    Car,
    /// truck
    Truck,
    /// bus
    Bus,
    /// cyclist on a bicycle
    Cyclist,
    /// pedestrian
    Pedestrian,
}

impl Kind {
    /// Autoware `ObjectClassification` label.
    pub fn label(self) -> u8 {
        match self {
            Kind::Car => 1,
            Kind::Truck => 2,
            Kind::Bus => 3,
            Kind::Cyclist => 6,
            Kind::Pedestrian => 7,
        }
    }
    /// Counted as a vehicle in the ground-truth occupancy.
    pub fn is_vehicle(self) -> bool {
        self != Kind::Pedestrian
    }
    /// Short name (the reference's class strings).
    pub fn name(self) -> &'static str {
        match self {
            Kind::Car => "car",
            Kind::Truck => "truck",
            Kind::Bus => "bus",
            Kind::Cyclist => "bicycle",
            Kind::Pedestrian => "pedestrian",
        }
    }
}

/// Lane following along a path with a lateral offset.
#[derive(Debug, Clone)]
pub struct LaneMotion {
    /// the path followed (map frame)
    pub path: Polyline,
    /// arc length along the path
    pub s: f64,
    /// speed (m/s)
    pub v: f64,
    /// lateral offset from the path (left positive)
    pub d: f64,
    /// where the offset is heading
    pub d_target: f64,
    /// lateral speed (m/s)
    pub vlat: f64,
    /// desired speed
    pub v0: f64,
    /// IDM maximum acceleration
    pub a_max: f64,
    /// IDM comfortable deceleration
    pub b: f64,
    /// IDM time headway
    pub headway: f64,
    /// IDM standstill gap
    pub s0: f64,
    /// hard braking from this time on: (time, deceleration)
    pub brake_at: Option<(f64, f64)>,
    /// lateral manoeuvre (cut-in, lane change) at a time: (time, new offset)
    pub change_at: Option<(f64, f64)>,
    /// never moves (parked or broken down)
    pub parked: bool,
    /// brake to a stop, stand, then drive off again (stop-and-go traffic)
    pub stop_go: Option<StopGo>,
    /// the ego starts going round a standing vehicle when its gap gets below this (m)
    pub pass_gap: f64,
}

/// A scripted stop-and-go event: from `brake` on the agent brakes at `decel` until it
/// stands, stands for `hold` seconds, then drives off under IDM again.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopGo {
    /// time the braking starts (s)
    pub brake: f64,
    /// deceleration while braking (m/s^2, positive)
    pub decel: f64,
    /// how long it stands before driving off (s)
    pub hold: f64,
    /// when it came to a stand (set by the simulation)
    pub stopped_at: Option<f64>,
    /// whether it has driven off (set by the simulation)
    pub released: bool,
}

/// Walking along a straight line from a start time on.
#[derive(Debug, Clone)]
pub struct WalkMotion {
    /// start point
    pub from: V2,
    /// end point (the walker stops there)
    pub to: V2,
    /// walking speed
    pub speed: f64,
    /// time the walk starts
    pub start: f64,
}

impl WalkMotion {
    /// Position and whether it is moving at time `t`.
    pub fn at(&self, t: f64) -> (V2, bool) {
        let len = (self.to - self.from).norm();
        let dist = ((t - self.start) * self.speed).clamp(0.0, len);
        let moving = t >= self.start && dist < len;
        (
            self.from + (self.to - self.from) * (dist / len.max(1e-9)),
            moving,
        )
    }
    fn heading(&self) -> f64 {
        let d = self.to - self.from;
        d.y.atan2(d.x)
    }
}

/// How an agent moves.
#[derive(Debug, Clone)]
pub enum Motion {
    /// vehicles (and the ego)
    Lane(LaneMotion),
    /// pedestrians
    Walk(WalkMotion),
}

/// One simulated road user.
#[derive(Debug, Clone)]
pub struct Agent {
    /// stable id within the scene (0 = ego)
    pub id: u32,
    /// class
    pub kind: Kind,
    /// box length (m)
    pub length: f64,
    /// box width (m)
    pub width: f64,
    /// box height (m)
    pub height: f64,
    /// motion model
    pub motion: Motion,
}

/// The state of one agent at one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snap {
    /// pose (map)
    pub pose: Pose2,
    /// speed along the heading
    pub v: f64,
    /// longitudinal acceleration
    pub a: f64,
}

impl Agent {
    /// Current pose at time `t`.
    pub fn pose(&self, t: f64) -> Pose2 {
        match &self.motion {
            Motion::Lane(m) => lane_pose(m),
            Motion::Walk(w) => Pose2 {
                p: w.at(t).0,
                yaw: w.heading(),
            },
        }
    }
    /// Current speed along the heading at time `t`.
    pub fn speed(&self, t: f64) -> f64 {
        match &self.motion {
            Motion::Lane(m) => m.v,
            Motion::Walk(w) => {
                if w.at(t).1 {
                    w.speed
                } else {
                    0.0
                }
            }
        }
    }
    /// The true box at a pose.
    pub fn obox(&self, pose: Pose2) -> OBox {
        OBox {
            pose,
            length: self.length,
            width: self.width,
        }
    }
    /// Where the agent will be `tau` seconds after `t`, as its intent says (pedestrians:
    /// their walk; vehicles: current speed along their path, lateral manoeuvre included).
    fn intent(&self, t: f64, tau: f64) -> (V2, V2) {
        match &self.motion {
            Motion::Walk(w) => {
                let (p, moving) = w.at(t + tau);
                let vel = if moving {
                    V2::unit(w.heading()) * w.speed
                } else {
                    V2::default()
                };
                (p, vel)
            }
            Motion::Lane(m) => {
                let target = match m.change_at {
                    Some((tc, dn)) if tc <= t + tau => dn,
                    _ => m.d_target,
                };
                let dd = (target - m.d).clamp(-tau, tau);
                let pose = m.path.pose_at(m.s + m.v * tau, m.d + dd);
                (pose.p, V2::unit(pose.yaw) * m.v)
            }
        }
    }
}

fn lane_pose(m: &LaneMotion) -> Pose2 {
    let mut pose = m.path.pose_at(m.s, m.d);
    pose.yaw = wrap(pose.yaw + m.vlat.atan2(m.v.max(0.5)));
    pose
}

/// IDM acceleration towards a leader at `gap` with speed `vl` (None: free road).
fn idm(m: &LaneMotion, v0: f64, leader: Option<(f64, f64)>) -> f64 {
    let v = m.v;
    let mut a = m.a_max * (1.0 - (v / v0.max(0.1)).powi(4));
    if let Some((gap, vl)) = leader {
        let dv = v - vl;
        let s_star = m.s0 + (v * m.headway + v * dv / (2.0 * (m.a_max * m.b).sqrt())).max(0.0);
        a = m.a_max * (1.0 - (v / v0.max(0.1)).powi(4) - (s_star / gap.max(0.1)).powi(2));
    }
    a.clamp(-9.0, m.a_max)
}

/// Desired speed limited by the path's curvature over the next few seconds (lateral
/// acceleration at most 2.5 m/s^2).
fn curve_speed(path: &Polyline, s: f64, v: f64, v0: f64) -> f64 {
    let mut lim = v0;
    let horizon = (v * 3.0).max(10.0);
    let mut k = 0.0;
    while k < horizon {
        let (_, y0) = path.at(s + k);
        let (_, y1) = path.at(s + k + 2.0);
        let kappa = wrap(y1 - y0).abs() / 2.0;
        if kappa > 1e-4 {
            // braking margin: the limit ahead is reachable with 2 m/s^2
            let vmax = (2.5 / kappa).sqrt();
            lim = lim.min((vmax * vmax + 2.0 * 2.0 * k).sqrt());
        }
        k += 2.0;
    }
    lim
}

/// A scene's agents (index 0 is the ego) and the ego's alternative lane offsets.
#[derive(Debug, Clone)]
pub struct World {
    /// all agents; agents[0] is the ego
    pub agents: Vec<Agent>,
    /// lateral offsets (relative to the ego path) of lanes the ego may change into
    pub ego_lanes: Vec<f64>,
    /// simulated time
    pub t: f64,
}

struct Other {
    pose: Pose2,
    v: f64,
    length: f64,
    width: f64,
    walker: bool,
}

impl World {
    /// The current state of every agent.
    pub fn snapshot(&self, accel: &[f64]) -> Vec<Snap> {
        self.agents
            .iter()
            .enumerate()
            .map(|(i, a)| Snap {
                pose: a.pose(self.t),
                v: a.speed(self.t),
                a: accel.get(i).copied().unwrap_or(0.0),
            })
            .collect()
    }

    /// Runs `steps` steps and returns the state of every agent at every step (the first
    /// entry is the initial state).
    pub fn run(&mut self, steps: usize) -> Vec<Vec<Snap>> {
        let mut out = Vec::with_capacity(steps + 1);
        let mut accel = vec![0.0; self.agents.len()];
        out.push(self.snapshot(&accel));
        for _ in 0..steps {
            accel = self.step();
            out.push(self.snapshot(&accel));
        }
        out
    }

    /// One step of DT; returns each agent's acceleration.
    fn step(&mut self) -> Vec<f64> {
        let t = self.t;
        let others: Vec<Other> = self
            .agents
            .iter()
            .map(|a| Other {
                pose: a.pose(t),
                v: a.speed(t),
                length: a.length,
                width: a.width,
                walker: matches!(a.motion, Motion::Walk(_)),
            })
            .collect();
        let n = self.agents.len();
        let mut accel = vec![0.0; n];
        let mut new_targets: Vec<Option<f64>> = vec![None; n];
        for i in 0..n {
            let Motion::Lane(m) = &self.agents[i].motion else {
                continue;
            };
            if m.parked {
                continue;
            }
            let me = &self.agents[i];
            let is_ego = i == 0;
            let (hl, hw) = (me.length / 2.0, me.width / 2.0);
            let margin = if is_ego { 0.6 } else { 0.4 };
            let target = match m.change_at {
                Some((tc, dn)) if tc <= t => dn,
                _ => m.d_target,
            };
            let lat_lo = m.d.min(target) - hw - margin;
            let lat_hi = m.d.max(target) + hw + margin;
            let v0 = curve_speed(&m.path, m.s, m.v, m.v0);
            let mut a = idm(m, v0, None);
            let mut blocker: Option<(f64, usize)> = None;
            for (j, o) in others.iter().enumerate() {
                if j == i {
                    continue;
                }
                let agent = &self.agents[j];
                let here = others[i].pose.p;
                let mut consider = |q: V2, vel: V2, yaw: f64, tau: f64| -> Option<f64> {
                    if (q - here).norm() > 95.0 {
                        return None;
                    }
                    let (so, lo) = m.path.project_within(q, m.s - 15.0, m.s + 110.0);
                    let (_, pyaw) = m.path.at(so);
                    let dy = yaw - pyaw;
                    let (c, s) = (dy.cos().abs(), dy.sin().abs());
                    let hwo = 0.5 * (o.width * c + o.length * s);
                    let hlo = 0.5 * (o.length * c + o.width * s);
                    if lo + hwo < lat_lo || lo - hwo > lat_hi {
                        return None;
                    }
                    let gap = so - hlo - m.s - hl;
                    if so <= m.s || gap > 80.0 || gap < -hl - hlo {
                        return None;
                    }
                    if tau > 0.0 && gap > m.v * tau + 12.0 {
                        return None;
                    }
                    let vl = vel.dot(V2::unit(pyaw));
                    let g = gap.max(0.05);
                    a = a.min(idm(m, v0, Some((g, vl.max(0.0)))));
                    Some(g)
                };
                // where the other is now
                if let Some(g) = consider(o.pose.p, V2::unit(o.pose.yaw) * o.v, o.pose.yaw, 0.0) {
                    if o.v < 0.5 && !o.walker && blocker.is_none_or(|(bg, _)| g < bg) {
                        blocker = Some((g, j));
                    }
                }
                // where it intends to go (the ego sees every intent, others only walkers')
                if is_ego || o.walker {
                    let mut tau = 0.5;
                    while tau <= 4.0 + 1e-9 {
                        let (q, vel) = agent.intent(t, tau);
                        let yaw = if vel.norm() > 0.1 {
                            vel.y.atan2(vel.x)
                        } else {
                            o.pose.yaw
                        };
                        consider(q, vel, yaw, tau);
                        tau += 0.5;
                    }
                }
            }
            // the expert ego goes around a standing vehicle when a neighbouring lane is free
            if is_ego && (m.d - m.d_target).abs() < 0.1 {
                if let Some((gap, j)) = blocker {
                    if gap < m.pass_gap {
                        new_targets[0] = self.free_lane(&others, j, m);
                    }
                }
            }
            if let Some((tb, decel)) = m.brake_at {
                if t >= tb {
                    a = a.min(-decel);
                }
            }
            if let Some(sg) = m.stop_go {
                if t >= sg.brake && !sg.released {
                    a = a.min(-sg.decel);
                }
            }
            accel[i] = a;
        }
        for i in 0..n {
            if let Motion::Lane(m) = &mut self.agents[i].motion {
                if m.parked {
                    continue;
                }
                if let Some(dn) = new_targets[i] {
                    m.d_target = dn;
                }
                if let Some((tc, dn)) = m.change_at {
                    if t >= tc {
                        m.d_target = dn;
                        m.change_at = None;
                    }
                }
                let v_new = (m.v + accel[i] * DT).max(0.0);
                if v_new == 0.0 && m.v > 0.0 {
                    accel[i] = -m.v / DT;
                }
                if let Some(sg) = &mut m.stop_go {
                    if t >= sg.brake && !sg.released {
                        match sg.stopped_at {
                            None if v_new == 0.0 => sg.stopped_at = Some(t + DT),
                            Some(ts) if t + DT >= ts + sg.hold => sg.released = true,
                            _ => {}
                        }
                    }
                }
                m.s += 0.5 * (m.v + v_new) * DT;
                m.v = v_new;
                // lateral: steer towards the target offset, rate-limited, never faster
                // than the car moves forward
                let vmax = (0.35 * m.v).min(1.3);
                let want = (0.9 * (m.d_target - m.d)).clamp(-vmax, vmax);
                m.vlat += (want - m.vlat).clamp(-2.0 * DT, 2.0 * DT);
                m.vlat = m.vlat.clamp(-vmax, vmax);
                m.d += m.vlat * DT;
            }
        }
        self.t += DT;
        accel
    }

    /// An alternative lane offset for the ego that is clear of vehicles near it and clear
    /// of the blocker `j`.
    fn free_lane(&self, others: &[Other], j: usize, m: &LaneMotion) -> Option<f64> {
        let ego_hw = self.agents[0].width / 2.0;
        'lanes: for &d_alt in &self.ego_lanes {
            if (d_alt - m.d).abs() < 0.5 {
                continue;
            }
            for (k, o) in others.iter().enumerate().skip(1) {
                if (o.pose.p - others[0].pose.p).norm() > 80.0 {
                    continue;
                }
                let (so, lo) = m.path.project_within(o.pose.p, m.s - 90.0, m.s + 90.0);
                let hwo = o.width / 2.0;
                if k == j {
                    if (lo - d_alt).abs() < hwo + ego_hw + 0.7 {
                        continue 'lanes;
                    }
                    continue;
                }
                if o.walker {
                    continue;
                }
                let near = so > m.s - 35.0 && so < m.s + 55.0;
                if near && (lo - d_alt).abs() < 2.6 {
                    continue 'lanes;
                }
            }
            return Some(d_alt);
        }
        None
    }
}

/// Whether the ego box overlaps any other agent's true box at any step; returns the first
/// (step, agent id) that does.
pub fn first_ego_collision(world: &World, states: &[Vec<Snap>]) -> Option<(usize, u32)> {
    let ego = &world.agents[0];
    for (k, snaps) in states.iter().enumerate() {
        let eb = ego.obox(snaps[0].pose);
        for (j, a) in world.agents.iter().enumerate().skip(1) {
            if eb.overlaps(&a.obox(snaps[j].pose)) {
                return Some((k, a.id));
            }
        }
    }
    None
}
