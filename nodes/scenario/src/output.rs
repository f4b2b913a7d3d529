//! What perception, localisation and ground truth publish for one keyframe, as ROS messages.

use agent_driver_interfaces::agent_driver_msgs::msg::{
    BevMap, MapLayer, MissionGoal, OccupancyForecast, SceneFrame,
};
use agent_driver_interfaces::autoware_perception_msgs::msg::{
    DetectedObject, DetectedObjectKinematics, DetectedObjects, ObjectClassification,
    PredictedObject, PredictedObjectKinematics, PredictedObjects, PredictedPath, Shape,
};
use agent_driver_interfaces::builtin_interfaces::msg::{Duration, Time};
use agent_driver_interfaces::geometry_msgs::msg::{
    Accel, AccelWithCovariance, AccelWithCovarianceStamped, Point, Pose, PoseStamped,
    PoseWithCovariance, Quaternion, Twist, TwistWithCovariance, Vector3,
};
use agent_driver_interfaces::nav_msgs::msg::{MapMetaData, OccupancyGrid, Odometry, Path};
use agent_driver_interfaces::std_msgs::msg::Header;
use agent_driver_interfaces::unique_identifier_msgs::msg::UUID;
use serde::Serialize;

use crate::geom::{v2, wrap, OBox, Pose2, V2};
use crate::map::{bev_layers, Grid, GridSpec, LAYER_NAMES};
use crate::rng::Rng;
use crate::scenes::Scene;
use crate::sim::{Kind, Motion, Snap, DT};

/// Simulation steps per keyframe (0.5 s).
pub const STEPS_PER_KEYFRAME: usize = 5;
/// Ground-truth horizon: 6 steps of 0.5 s.
pub const GT_STEPS: usize = 6;

/// The noise model of the simulated perception.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseModel {
    /// position noise sigma (m) at 0 m; grows by half of it every 25 m
    pub pos_sigma: f64,
    /// relative size noise sigma
    pub size_sigma: f64,
    /// yaw noise sigma (rad)
    pub yaw_sigma: f64,
    /// speed noise sigma (m/s)
    pub vel_sigma: f64,
    /// probability that a real object is missed (higher far away)
    pub miss_rate: f64,
    /// mean number of false positives per keyframe
    pub false_positives: f64,
    /// number of predicted modes per object (1..=3)
    pub modes: usize,
}

/// One detection (true or false) in base_link.
#[derive(Debug, Clone)]
struct Det {
    kind: Kind,
    pose: Pose2,
    length: f64,
    width: f64,
    height: f64,
    v: f64,
    existence: f64,
    agent: Option<usize>,
    uuid: [u8; 16],
    sigma: f64,
}

/// Truth about one object at a keyframe, for the manifest.
#[derive(Debug, Clone, Serialize)]
pub struct ObjectTruth {
    /// agent id within the scene
    pub id: u32,
    /// class name
    pub class: &'static str,
    /// base_link x, y (m), yaw (rad)
    pub pose: [f64; 3],
    /// length, width, height
    pub size: [f64; 3],
    /// speed along the heading (m/s)
    pub speed: f64,
    /// whether it appears in the detections
    pub detected: bool,
    /// position noise sigma used for it (m)
    pub sigma: f64,
}

/// Truth about one keyframe, for the manifest.
#[derive(Debug, Clone, Serialize)]
pub struct FrameTruth {
    /// scene token
    pub scene_token: String,
    /// family name
    pub family: &'static str,
    /// index within the scene
    pub frame_index: u32,
    /// keyframe stamp (ns)
    pub stamp_ns: u64,
    /// ego x, y, yaw in map and speed
    pub ego: [f64; 4],
    /// mission command (0 forward, 1 left, 2 right)
    pub command: u8,
    /// ground-truth future in base_link, 6 x (x, y)
    pub gt_future: Vec<[f64; 2]>,
    /// true objects inside the grid
    pub objects: Vec<ObjectTruth>,
    /// detections published (true and false)
    pub n_detected: usize,
    /// false positives among them
    pub n_false_positive: usize,
}

/// The messages the generator writes for one keyframe, in the bag contract's order (what
/// the graph assembles into a planner `sync::Keyframe`, plus the ground truth).
#[derive(Debug, Clone)]
pub struct KeyframeMessages {
    /// /localization/kinematic_state
    pub odom: Odometry,
    /// /localization/acceleration
    pub accel: AccelWithCovarianceStamped,
    /// /planning/mission_goal
    pub goal: MissionGoal,
    /// /perception/object_recognition/detection/objects
    pub detections: DetectedObjects,
    /// /perception/object_recognition/objects
    pub predictions: PredictedObjects,
    /// /perception/occupancy/forecast
    pub forecast: OccupancyForecast,
    /// /perception/map/bev
    pub bev: BevMap,
    /// /ground_truth/ego_future
    pub gt_future: Path,
    /// /ground_truth/occupancy/vehicles
    pub gt_vehicles: OccupancyForecast,
    /// /ground_truth/occupancy/pedestrians
    pub gt_pedestrians: OccupancyForecast,
    /// /agent_driver/scene
    pub scene: SceneFrame,
    /// manifest entry
    pub truth: FrameTruth,
}

/// Stamp of `ns` nanoseconds.
pub fn time(ns: u64) -> Time {
    Time {
        sec: (ns / 1_000_000_000) as i32,
        nanosec: (ns % 1_000_000_000) as u32,
    }
}

fn header(ns: u64, frame: &str) -> Header {
    Header {
        stamp: time(ns),
        frame_id: frame.to_string(),
    }
}

fn quat(yaw: f64) -> Quaternion {
    let (s, c) = (yaw / 2.0).sin_cos();
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: s,
        w: c,
    }
}

fn pose_msg(p: V2, yaw: f64) -> Pose {
    Pose {
        position: Point {
            x: p.x,
            y: p.y,
            z: 0.0,
        },
        orientation: quat(yaw),
    }
}

fn diag6(v: [f64; 6]) -> [f64; 36] {
    let mut c = [0.0; 36];
    for (i, x) in v.iter().enumerate() {
        c[i * 7] = *x;
    }
    c
}

/// A grid as a `nav_msgs/OccupancyGrid` in base_link.
pub fn grid_msg(g: &Grid, ns: u64) -> OccupancyGrid {
    let s = g.spec;
    OccupancyGrid {
        header: header(ns, "base_link"),
        info: MapMetaData {
            map_load_time: time(ns),
            resolution: s.resolution as f32,
            width: s.width as u32,
            height: s.height as u32,
            origin: pose_msg(v2(s.origin_x, s.origin_y), 0.0),
        },
        data: g.data.clone(),
    }
}

fn local(ego: &Pose2, p: &Pose2) -> Pose2 {
    Pose2 {
        p: ego.to_local(p.p),
        yaw: wrap(p.yaw - ego.yaw),
    }
}

/// Everything a keyframe needs to build its messages.
pub struct KeyframeInput<'a> {
    /// the scene (map, agents with their motion models at the end of the run)
    pub scene: &'a Scene,
    /// states of every agent at every step
    pub states: &'a [Vec<Snap>],
    /// keyframe index within the scene
    pub k: usize,
    /// keyframe stamp (ns)
    pub stamp: u64,
    /// scene token
    pub scene_token: &'a str,
    /// perception noise
    pub noise: NoiseModel,
    /// random stream of this keyframe
    pub rng: Rng,
}

/// Builds the messages of one keyframe.
pub fn keyframe(input: KeyframeInput<'_>) -> KeyframeMessages {
    let KeyframeInput {
        scene,
        states,
        k,
        stamp,
        scene_token,
        noise,
        mut rng,
    } = input;
    let spec = GridSpec::default();
    let i = k * STEPS_PER_KEYFRAME;
    let ego_snap = states[i][0];
    let ego = ego_snap.pose;
    let agents = &scene.world.agents;

    // localisation
    let yaw_rate = {
        let a = states[i.saturating_sub(1)][0].pose.yaw;
        let b = states[(i + 1).min(states.len() - 1)][0].pose.yaw;
        let steps = ((i + 1).min(states.len() - 1) - i.saturating_sub(1)) as f64;
        wrap(b - a) / (steps * DT)
    };
    let odom = Odometry {
        header: header(stamp, "map"),
        child_frame_id: "base_link".into(),
        pose: PoseWithCovariance {
            pose: pose_msg(ego.p, ego.yaw),
            covariance: diag6([0.01, 0.01, 0.01, 1e-4, 1e-4, 1e-3]),
        },
        twist: TwistWithCovariance {
            twist: Twist {
                linear: Vector3 {
                    x: ego_snap.v,
                    y: 0.0,
                    z: 0.0,
                },
                angular: Vector3 {
                    x: 0.0,
                    y: 0.0,
                    z: yaw_rate,
                },
            },
            covariance: diag6([0.01, 0.01, 0.01, 1e-4, 1e-4, 1e-3]),
        },
    };
    let accel = AccelWithCovarianceStamped {
        header: header(stamp, "base_link"),
        accel: AccelWithCovariance {
            accel: Accel {
                linear: Vector3 {
                    x: ego_snap.a,
                    y: ego_snap.v * yaw_rate,
                    z: 0.0,
                },
                angular: Vector3::default(),
            },
            covariance: diag6([0.04, 0.04, 0.04, 1e-3, 1e-3, 1e-3]),
        },
    };

    // ground-truth future
    let mut gt_future = Path {
        header: header(stamp, "base_link"),
        poses: Vec::new(),
    };
    let mut gt_pts = Vec::new();
    for j in 1..=GT_STEPS {
        let p = local(&ego, &states[i + j * STEPS_PER_KEYFRAME][0].pose);
        gt_pts.push([p.p.x, p.p.y]);
        gt_future.poses.push(PoseStamped {
            header: header(stamp + j as u64 * 500_000_000, "base_link"),
            pose: pose_msg(p.p, p.yaw),
        });
    }
    let end_y = gt_pts[GT_STEPS - 1][1];
    let command = if end_y >= 2.0 {
        MissionGoal::LEFT
    } else if end_y <= -2.0 {
        MissionGoal::RIGHT
    } else {
        MissionGoal::FORWARD
    };
    let goal = MissionGoal {
        header: header(stamp, "base_link"),
        command,
    };

    // ground-truth occupancy
    let mut veh_frames = Vec::new();
    let mut ped_frames = Vec::new();
    for j in 1..=GT_STEPS {
        let snaps = &states[i + j * STEPS_PER_KEYFRAME];
        let mut gv = Grid::new(spec);
        let mut gp = Grid::new(spec);
        for (n, a) in agents.iter().enumerate().skip(1) {
            let b = a.obox(local(&ego, &snaps[n].pose));
            if a.kind.is_vehicle() {
                gv.paint_box(&b, 100);
            } else {
                gp.paint_box(&b, 100);
            }
        }
        veh_frames.push(grid_msg(&gv, stamp));
        ped_frames.push(grid_msg(&gp, stamp));
    }
    let gt_times: Vec<f32> = (1..=GT_STEPS).map(|j| j as f32 * 0.5).collect();
    let gt_vehicles = OccupancyForecast {
        header: header(stamp, "base_link"),
        frame_times: gt_times.clone(),
        frames: veh_frames,
    };
    let gt_pedestrians = OccupancyForecast {
        header: header(stamp, "base_link"),
        frame_times: gt_times,
        frames: ped_frames,
    };

    // perception: detections
    let ext = 49.5;
    let mut dets = Vec::new();
    let mut objects = Vec::new();
    for (n, a) in agents.iter().enumerate().skip(1) {
        let snap = states[i][n];
        let lp = local(&ego, &snap.pose);
        if lp.p.x.abs() > ext || lp.p.y.abs() > ext {
            continue;
        }
        let dist = lp.p.norm();
        let sigma = noise.pos_sigma * (1.0 + dist / 50.0);
        let p_miss = noise.miss_rate
            * (1.0 + dist / 40.0)
            * if a.kind == Kind::Pedestrian { 1.5 } else { 1.0 };
        let detected = !rng.chance(p_miss);
        objects.push(ObjectTruth {
            id: a.id,
            class: a.kind.name(),
            pose: [lp.p.x, lp.p.y, lp.yaw],
            size: [a.length, a.width, a.height],
            speed: snap.v,
            detected,
            sigma,
        });
        if !detected {
            continue;
        }
        let f = |r: &mut Rng| (1.0 + noise.size_sigma * r.normal()).clamp(0.7, 1.3);
        let pose = Pose2 {
            p: lp.p + v2(rng.normal(), rng.normal()) * sigma,
            yaw: wrap(lp.yaw + noise.yaw_sigma * rng.normal()),
        };
        let mut uuid = [0u8; 16];
        uuid[..4].copy_from_slice(&a.id.to_le_bytes());
        uuid[4..12].copy_from_slice(&scene_token.as_bytes()[..8]);
        dets.push(Det {
            kind: a.kind,
            pose,
            length: a.length * f(&mut rng),
            width: a.width * f(&mut rng),
            height: a.height * f(&mut rng),
            v: (snap.v + noise.vel_sigma * rng.normal()).max(0.0),
            existence: rng.range(0.55, 0.99),
            agent: Some(n),
            uuid,
            sigma,
        });
    }
    let n_fp = rng.poisson(noise.false_positives);
    for q in 0..n_fp {
        let kind = if rng.chance(0.5) {
            Kind::Car
        } else {
            Kind::Pedestrian
        };
        let (l, w, h) = if kind == Kind::Car {
            (4.5, 1.9, 1.5)
        } else {
            (0.6, 0.6, 1.7)
        };
        let mut uuid = [0xFFu8; 16];
        uuid[..8].copy_from_slice(&(rng.next_u64()).to_le_bytes());
        uuid[8] = q as u8;
        dets.push(Det {
            kind,
            pose: Pose2 {
                p: v2(rng.range(-40.0, 40.0), rng.range(-40.0, 40.0)),
                yaw: rng.range(-3.1, 3.1),
            },
            length: l,
            width: w,
            height: h,
            v: 0.0,
            existence: rng.range(0.3, 0.5),
            agent: None,
            uuid,
            sigma: noise.pos_sigma,
        });
    }

    let class = |kind: Kind, r: &mut Rng| {
        let p = r.range(0.6, 0.98) as f32;
        vec![ObjectClassification {
            label: kind.label(),
            probability: p,
        }]
    };
    let shape = |d: &Det| Shape {
        r#type: Shape::BOUNDING_BOX,
        footprint: Default::default(),
        dimensions: Vector3 {
            x: d.length,
            y: d.width,
            z: d.height,
        },
    };
    let cov = |s: f64| diag6([s * s, s * s, 0.04, 0.01, 0.01, 0.01]);
    let detections = DetectedObjects {
        header: header(stamp, "base_link"),
        objects: dets
            .iter()
            .map(|d| DetectedObject {
                existence_probability: d.existence as f32,
                classification: class(d.kind, &mut rng),
                kinematics: DetectedObjectKinematics {
                    pose_with_covariance: PoseWithCovariance {
                        pose: pose_msg(d.pose.p, d.pose.yaw),
                        covariance: cov(d.sigma),
                    },
                    has_position_covariance: true,
                    orientation_availability: DetectedObjectKinematics::AVAILABLE,
                    twist_with_covariance: TwistWithCovariance {
                        twist: Twist {
                            linear: Vector3 {
                                x: d.v,
                                y: 0.0,
                                z: 0.0,
                            },
                            angular: Vector3::default(),
                        },
                        covariance: diag6([0.09, 0.09, 0.01, 0.01, 0.01, 0.01]),
                    },
                    has_twist: true,
                    has_twist_covariance: true,
                },
                shape: shape(d),
            })
            .collect(),
    };

    // perception: a noisy multi-modal predictor (it does not know the scripted events)
    let mut pred_objs = Vec::new();
    let mut forecast_grids: Vec<Grid> = (0..5).map(|_| Grid::new(spec)).collect();
    for d in &dets {
        let modes = predict_modes(d, scene, &ego, states, i, noise.modes, &mut rng);
        let cur = OBox {
            pose: d.pose,
            length: d.length,
            width: d.width,
        };
        forecast_grids[0].paint_box(&cur, (d.existence * 100.0).round() as i8);
        let mut paths = Vec::new();
        for (conf, pts) in &modes {
            for (f, grid) in forecast_grids.iter_mut().enumerate().skip(1) {
                let (p, yaw) = pts[f];
                let grow = 0.3 * f as f64;
                let b = OBox {
                    pose: Pose2 { p, yaw },
                    length: d.length + grow,
                    width: d.width + grow,
                };
                let val = ((d.existence * conf * 20.0).round() * 5.0).clamp(5.0, 100.0) as i8;
                grid.paint_box(&b, val);
            }
            paths.push(PredictedPath {
                path: pts.iter().map(|(p, yaw)| pose_msg(*p, *yaw)).collect(),
                time_step: Duration {
                    sec: 0,
                    nanosec: 500_000_000,
                },
                confidence: *conf as f32,
            });
        }
        pred_objs.push(PredictedObject {
            object_id: UUID { uuid: d.uuid },
            existence_probability: d.existence as f32,
            classification: class(d.kind, &mut rng),
            kinematics: PredictedObjectKinematics {
                initial_pose_with_covariance: PoseWithCovariance {
                    pose: pose_msg(d.pose.p, d.pose.yaw),
                    covariance: cov(d.sigma),
                },
                initial_twist_with_covariance: TwistWithCovariance {
                    twist: Twist {
                        linear: Vector3 {
                            x: d.v,
                            y: 0.0,
                            z: 0.0,
                        },
                        angular: Vector3::default(),
                    },
                    covariance: diag6([0.09, 0.09, 0.01, 0.01, 0.01, 0.01]),
                },
                initial_acceleration_with_covariance: Default::default(),
                predicted_paths: paths,
            },
            shape: shape(d),
        });
    }
    let predictions = PredictedObjects {
        header: header(stamp, "base_link"),
        objects: pred_objs,
    };
    let forecast = OccupancyForecast {
        header: header(stamp, "base_link"),
        frame_times: vec![0.0, 0.5, 1.0, 1.5, 2.0],
        frames: forecast_grids.iter().map(|g| grid_msg(g, stamp)).collect(),
    };

    let layers = bev_layers(&scene.map, &ego, spec);
    let bev = BevMap {
        header: header(stamp, "base_link"),
        layers: layers
            .iter()
            .zip(LAYER_NAMES)
            .map(|(g, name)| MapLayer {
                name: name.into(),
                grid: grid_msg(g, stamp),
            })
            .collect(),
    };

    let frame_token = format!("{scene_token}_{k:03}");
    let scene_msg = SceneFrame {
        header: header(stamp, "base_link"),
        scene_token: scene_token.into(),
        frame_token,
        frame_index: k as u32,
    };
    let truth = FrameTruth {
        scene_token: scene_token.into(),
        family: scene.family.name(),
        frame_index: k as u32,
        stamp_ns: stamp,
        ego: [ego.p.x, ego.p.y, ego.yaw, ego_snap.v],
        command,
        gt_future: gt_pts,
        objects,
        n_detected: dets.len(),
        n_false_positive: n_fp,
    };
    KeyframeMessages {
        odom,
        accel,
        goal,
        detections,
        predictions,
        forecast,
        bev,
        gt_future,
        gt_vehicles,
        gt_pedestrians,
        scene: scene_msg,
        truth,
    }
}

/// Up to three predicted modes (confidence, 13 poses at 0, 0.5 ... 6 s) for a detection.
fn predict_modes(
    d: &Det,
    scene: &Scene,
    ego: &Pose2,
    states: &[Vec<Snap>],
    i: usize,
    n_modes: usize,
    rng: &mut Rng,
) -> Vec<(f64, Vec<(V2, f64)>)> {
    let steps = 12;
    let mut out: Vec<(f64, Vec<(V2, f64)>)> = Vec::new();
    let speed = (d.v * (1.0 + 0.15 * rng.normal())).max(0.0);
    let straight = |v: f64, dyaw: f64, decel: f64| -> Vec<(V2, f64)> {
        let yaw = d.pose.yaw + dyaw;
        (0..=steps)
            .map(|k| {
                let t = k as f64 * 0.5;
                let t_stop = if decel > 0.0 { (v / decel).min(t) } else { t };
                let dist = v * t_stop - 0.5 * decel * t_stop * t_stop;
                (d.pose.p + V2::unit(yaw) * dist, yaw)
            })
            .collect()
    };
    let mut base = vec![
        0.6 + 0.1 * rng.normal(),
        0.3 + 0.05 * rng.normal(),
        0.1 + 0.03 * rng.normal(),
    ];
    match d.agent.map(|n| &scene.world.agents[n].motion) {
        Some(Motion::Lane(m)) if d.v > 0.3 => {
            // along the lane the object is on, at a noisy constant speed; its current
            // position in the path is where the detection error puts it
            let n = d.agent.unwrap_or(0);
            let truth = states[i][n].pose;
            let (s_now, d_now) = m.path.project(truth.p);
            let err = d.pose.p - ego.to_local(truth.p);
            let lane: Vec<(V2, f64)> = (0..=steps)
                .map(|k| {
                    let p = m.path.pose_at(s_now + speed * k as f64 * 0.5, d_now);
                    (ego.to_local(p.p) + err, wrap(p.yaw - ego.yaw))
                })
                .collect();
            out.push((0.0, lane));
            out.push((0.0, straight(speed, 0.0, 0.0)));
            out.push((0.0, straight(speed, 0.0, 3.0)));
        }
        _ if d.kind == Kind::Pedestrian && d.v > 0.2 => {
            out.push((0.0, straight(speed, 0.1 * rng.normal(), 0.0)));
            out.push((0.0, straight(speed, 0.0, 2.0)));
            out.push((
                0.0,
                straight(speed, if rng.chance(0.5) { 0.6 } else { -0.6 }, 0.0),
            ));
        }
        _ => {
            out.push((0.0, straight(0.0, 0.0, 0.0)));
            base = vec![1.0, 0.0, 0.0];
        }
    }
    let n = n_modes.clamp(1, 3).min(out.len());
    out.truncate(n);
    let base: Vec<f64> = base.iter().take(n).map(|c| c.max(0.02)).collect();
    let sum: f64 = base.iter().sum();
    for (m, c) in out.iter_mut().zip(base) {
        m.0 = ((c / sum) * 1000.0).round() / 1000.0;
    }
    // most likely mode first, as predictors publish them
    out.sort_by(|a, b| b.0.total_cmp(&a.0));
    out
}
