//! `run()` end to end on small bags written with `BagWriter` as docs/bags.md lays them out:
//! a scenario bag (two scenes) and a plan bag with one keyframe left out.

use std::path::Path;

use agent_driver_bag::{BagWriter, Qos, WriterOptions};
use agent_driver_eval::{run, EvalArgs, FrameStatus, RunKind};
use agent_driver_interfaces::agent_driver_msgs::msg::{
    BevMap, MapLayer, OccupancyForecast, PlanResult, SceneFrame,
};
use agent_driver_interfaces::autoware_perception_msgs::msg::{DetectedObject, DetectedObjects};
use agent_driver_interfaces::builtin_interfaces::msg::Time;
use agent_driver_interfaces::geometry_msgs::msg::{Point, PoseStamped};
use agent_driver_interfaces::nav_msgs::msg::{
    MapMetaData, OccupancyGrid, Odometry, Path as PathMsg,
};
use agent_driver_interfaces::std_msgs::msg::Header;

const T0: i64 = 1_700_000_000_000_000_000;
const HALF: i64 = 500_000_000;

fn header(t: i64, frame: &str) -> Header {
    Header {
        stamp: Time {
            sec: (t / 1_000_000_000) as i32,
            nanosec: (t % 1_000_000_000) as u32,
        },
        frame_id: frame.into(),
    }
}

fn grid(t: i64, occupied: &[(f64, f64)]) -> OccupancyGrid {
    let mut g = OccupancyGrid {
        header: header(t, "base_link"),
        info: MapMetaData {
            resolution: 0.5,
            width: 200,
            height: 200,
            ..Default::default()
        },
        data: vec![0; 200 * 200],
    };
    g.info.origin.position.x = -50.0;
    g.info.origin.position.y = -50.0;
    g.info.origin.orientation.w = 1.0;
    for &(x, y) in occupied {
        let col = ((x + 50.0) / 0.5).floor() as usize;
        let row = ((y + 50.0) / 0.5).floor() as usize;
        g.data[row * 200 + col] = 100;
    }
    g
}

fn forecast(t: i64, per_step: &[Vec<(f64, f64)>]) -> OccupancyForecast {
    OccupancyForecast {
        header: header(t, "base_link"),
        frame_times: (1..=6).map(|k| k as f32 * 0.5).collect(),
        frames: per_step.iter().map(|o| grid(t, o)).collect(),
    }
}

fn points(w: &[[f64; 2]]) -> Vec<Point> {
    w.iter()
        .map(|p| Point {
            x: p[0],
            y: p[1],
            z: 0.0,
        })
        .collect()
}

/// Scene A: 3 keyframes at 10 m/s straight; scene B: 2 keyframes at 4 m/s, 10 s later.
/// GT future = constant velocity, except scene B's second keyframe, whose GT brakes to
/// half the distance. A vehicle sits under scene A frame 0's plan at 1.0 s (3 m left).
fn write_scenario(dir: &Path) -> Vec<(i64, f64)> {
    let mut bag = BagWriter::create(dir, WriterOptions::default()).unwrap();
    let q = [Qos::reliable(10)];
    let odom = bag
        .add_typed_topic::<Odometry>("/localization/kinematic_state", &q)
        .unwrap();
    let det = bag
        .add_typed_topic::<DetectedObjects>("/perception/object_recognition/detection/objects", &q)
        .unwrap();
    let bev = bag
        .add_typed_topic::<BevMap>("/perception/map/bev", &q)
        .unwrap();
    let fut = bag
        .add_typed_topic::<PathMsg>("/ground_truth/ego_future", &q)
        .unwrap();
    let veh = bag
        .add_typed_topic::<OccupancyForecast>("/ground_truth/occupancy/vehicles", &q)
        .unwrap();
    let ped = bag
        .add_typed_topic::<OccupancyForecast>("/ground_truth/occupancy/pedestrians", &q)
        .unwrap();
    let scene = bag
        .add_typed_topic::<SceneFrame>("/agent_driver/scene", &q)
        .unwrap();
    let mut keyframes = Vec::new();
    let plan_scenes = [("scene-a", 0i64, 10.0, 3usize), ("scene-b", 20, 4.0, 2)];
    for (token, start, v, n) in plan_scenes {
        for i in 0..n {
            let t = T0 + (start + i as i64) * HALF;
            keyframes.push((t, v));
            let lt = t as u64;
            let mut o = Odometry {
                header: header(t, "map"),
                child_frame_id: "base_link".into(),
                ..Default::default()
            };
            o.pose.pose.position.x = v * 0.5 * i as f64;
            o.pose.pose.orientation.w = 1.0;
            o.twist.twist.linear.x = v;
            bag.write_message(odom, lt, lt, &o).unwrap();
            let mut d = DetectedObject::default();
            d.kinematics.pose_with_covariance.pose.position.x = 12.0;
            d.kinematics.pose_with_covariance.pose.orientation.w = 1.0;
            d.shape.dimensions.x = 4.5;
            d.shape.dimensions.y = 1.9;
            bag.write_message(
                det,
                lt,
                lt,
                &DetectedObjects {
                    header: header(t, "base_link"),
                    objects: vec![d],
                },
            )
            .unwrap();
            let road: Vec<(f64, f64)> = (0..80).map(|k| (-10.0 + k as f64 * 0.5, 0.0)).collect();
            bag.write_message(
                bev,
                lt,
                lt,
                &BevMap {
                    header: header(t, "base_link"),
                    layers: vec![MapLayer {
                        name: "drivable".into(),
                        grid: grid(t, &road),
                    }],
                },
            )
            .unwrap();
            let brake = token == "scene-b" && i == 1;
            let future: Vec<[f64; 2]> = (1..=6)
                .map(|k| [v * 0.5 * k as f64 * if brake { 0.5 } else { 1.0 }, 0.0])
                .collect();
            let path = PathMsg {
                header: header(t, "base_link"),
                poses: future
                    .iter()
                    .enumerate()
                    .map(|(k, p)| {
                        let mut ps = PoseStamped {
                            header: header(t + (k as i64 + 1) * HALF, "base_link"),
                            ..Default::default()
                        };
                        ps.pose.position.x = p[0];
                        ps.pose.position.y = p[1];
                        ps.pose.orientation.w = 1.0;
                        ps
                    })
                    .collect(),
            };
            bag.write_message(fut, lt, lt, &path).unwrap();
            let mut vehicles = vec![vec![]; 6];
            if token == "scene-a" && i == 0 {
                vehicles[1].push((10.25, 3.25));
            }
            bag.write_message(veh, lt, lt, &forecast(t, &vehicles))
                .unwrap();
            bag.write_message(ped, lt, lt, &forecast(t, &vec![vec![]; 6]))
                .unwrap();
            bag.write_message(
                scene,
                lt,
                lt,
                &SceneFrame {
                    header: header(t, "base_link"),
                    scene_token: token.into(),
                    frame_token: format!("{token}-{i}"),
                    frame_index: i as u32,
                },
            )
            .unwrap();
        }
    }
    bag.finish().unwrap();
    keyframes
}

/// Plans: 3 m left of constant velocity (before reflection: straight), for all keyframes
/// but the last.
fn write_plans(dir: &Path, keyframes: &[(i64, f64)]) {
    let mut bag = BagWriter::create(dir, WriterOptions::default()).unwrap();
    let topic = bag
        .add_typed_topic::<PlanResult>("/agent_driver/plan", &[Qos::reliable(10)])
        .unwrap();
    for &(t, v) in &keyframes[..keyframes.len() - 1] {
        let straight: Vec<[f64; 2]> = (1..=6).map(|k| [v * 0.5 * k as f64, 0.0]).collect();
        let left: Vec<[f64; 2]> = straight.iter().map(|p| [p[0], 3.0]).collect();
        let msg = PlanResult {
            header: header(t, "base_link"),
            waypoints: points(&left),
            waypoints_before_reflection: points(&straight),
            source: "reflected".into(),
            ..Default::default()
        };
        bag.write_message(topic, t as u64, t as u64, &msg).unwrap();
    }
    bag.finish().unwrap();
}

fn args(scenario: &Path, plans: Vec<String>) -> EvalArgs {
    EvalArgs {
        scenario: scenario.to_path_buf(),
        plans,
        plan_topic: "/agent_driver/plan".into(),
        baselines: true,
        allow_missing: false,
        json: None,
        plot: None,
    }
}

#[test]
fn scores_a_plan_bag_and_the_baselines() {
    let tmp = tempfile::tempdir().unwrap();
    let scenario = tmp.path().join("scenario");
    let plans = tmp.path().join("plans");
    let keyframes = write_scenario(&scenario);
    write_plans(&plans, &keyframes);

    // one keyframe has no plan: an error by default
    let err = run(&args(&scenario, vec![format!("agent={}", plans.display())])).unwrap_err();
    assert!(
        format!("{err:#}").contains("1 of 5 keyframes have no usable plan"),
        "{err:#}"
    );

    let mut a = args(&scenario, vec![format!("agent={}", plans.display())]);
    a.allow_missing = true;
    a.json = Some(tmp.path().join("report.json"));
    a.plot = Some(tmp.path().join("plots"));
    let report = run(&a).unwrap();
    assert_eq!(report.frames, 5);
    let names: Vec<_> = report.runs.iter().map(|r| r.run.name.as_str()).collect();
    assert_eq!(names, ["agent", "constant_velocity", "ego_only", "expert"]);
    let agent = &report.runs[0];
    assert_eq!(agent.run.kind, RunKind::Planner);
    assert_eq!(agent.metrics.missing, 1);
    assert_eq!(agent.run.frames[4].status, FrameStatus::Missing);
    assert_eq!(agent.run.frames[0].source, "reflected");
    // scenes and indices come from SceneFrame
    let ids: Vec<_> = agent
        .run
        .frames
        .iter()
        .map(|f| (f.scene_token.as_str(), f.frame_index))
        .collect();
    assert_eq!(
        ids,
        [
            ("scene-a", 0),
            ("scene-a", 1),
            ("scene-a", 2),
            ("scene-b", 0),
            ("scene-b", 1)
        ]
    );

    // agent L2: frames 0-3 are 3 m off at every step; frame 4 is the CV fallback against
    // a braking GT: GT 1, 2, .. 6 m, CV 2, 4, .. 12 -> 1, 2, .. 6.
    // per-step mean = (4 * 3 + k) / 5 -> UniAD steps 1,3,5: 2.8, 3.2, 3.6
    let u = &agent.metrics.uniad;
    for (g, w) in u.l2[..3].iter().zip([2.8, 3.2, 3.6]) {
        assert!((g - w).abs() < 1e-12, "{:?}", u.l2);
    }
    // the vehicle at (10.25, 3.25), 1.0 s, scene A frame 0: 1 of 5 frames at step 1
    assert_eq!(u.collisions_per_step, [0, 1, 0, 0, 0, 0]);
    assert!((u.collision_percent[0] - 20.0).abs() < 1e-12);

    // the expert is 0 / 0; constant velocity differs from GT only at the braking frame
    let expert = &report.runs[3].metrics;
    assert_eq!(expert.stp3.l2, [0.0; 4]);
    assert_eq!(expert.uniad.collision_percent, [0.0; 4]);
    let cv = &report.runs[1].metrics.uniad;
    assert!((cv.l2[2] - 6.0 / 5.0).abs() < 1e-12, "{:?}", cv.l2);
    // ego-only sees a flat speed history, so it equals constant velocity here
    let ego = &report.runs[2].metrics.uniad.l2;
    assert!(
        ego.iter().zip(cv.l2).all(|(a, b)| (a - b).abs() < 1e-9),
        "{ego:?}"
    );

    // JSON: per-frame values, parsed back
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("report.json")).unwrap())
            .unwrap();
    assert_eq!(json["frames"], 5);
    assert_eq!(json["runs"][0]["name"], "agent");
    assert_eq!(json["runs"][0]["frames"][4]["status"], "missing");
    assert_eq!(json["runs"][0]["frames"][0]["uniad"]["plan"][1], true);
    assert_eq!(
        json["runs"][0]["metrics"]["uniad"]["collisions_per_step"][1],
        1
    );

    // plots: one PNG per scene for the planner run
    for scene in ["scene-a", "scene-b"] {
        let png =
            std::fs::read(tmp.path().join("plots/agent").join(format!("{scene}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        assert!(png.len() > 1000);
    }
}

#[test]
fn bad_input_gives_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let scenario = tmp.path().join("scenario");
    let keyframes = write_scenario(&scenario);
    // no plans and no baselines
    let mut a = args(&scenario, vec![]);
    a.baselines = false;
    assert!(format!("{:#}", run(&a).unwrap_err()).contains("nothing to score"));
    // a plan bag without the plan topic: the scenario bag itself
    let a = args(&scenario, vec![scenario.display().to_string()]);
    assert!(format!("{:#}", run(&a).unwrap_err()).contains("no topic /agent_driver/plan"));
    // a scenario bag without ground truth: the plan bag
    let plans = tmp.path().join("plans");
    write_plans(&plans, &keyframes);
    let a = args(&plans, vec![]);
    assert!(format!("{:#}", run(&a).unwrap_err()).contains("no topic /ground_truth/ego_future"));
    // not a bag at all
    let a = args(&tmp.path().join("nothing"), vec![]);
    assert!(run(&a).is_err());
}

/// `PlanResult` as it was before the safety cascade's fields: the same fields up to
/// `invalid_outputs`, nothing after (CDR is positional, so this is the old wire form).
#[derive(serde::Serialize)]
struct PlanResultBeforeSafetyFields {
    header: Header,
    waypoints: Vec<Point>,
    text_frame_waypoints: Vec<Point>,
    waypoints_before_reflection: Vec<Point>,
    driving_plan: String,
    source: String,
    reason: String,
    collision_before_reflection: bool,
    collision_after_reflection: bool,
    latencies: Vec<(String, f64)>,
    llm_calls: u32,
    prompt_tokens: u32,
    completion_tokens: u32,
    invalid_outputs: u32,
}

/// The plans of [`write_plans`], in the message version before the safety fields, with
/// that version's schema text in the bag.
fn write_old_plans(dir: &Path, keyframes: &[(i64, f64)]) {
    let type_name = <PlanResult as agent_driver_interfaces::RosMessage>::TYPE_NAME;
    let definition = <PlanResult as agent_driver_interfaces::RosMessage>::DEFINITION;
    // the schema without the appended fields and constants
    let (own, deps) = definition.split_once("\n===").expect("dependency blocks");
    let old_own: String = own
        .lines()
        .filter(|l| !l.contains("safety") && !l.contains("CANDIDATE_") && !l.contains("SAFETY_"))
        .map(|l| format!("{l}\n"))
        .collect();
    assert!(!old_own.contains("safety_candidate") && old_own.contains("invalid_outputs"));
    let old_definition = format!("{old_own}==={deps}");
    let mut bag = BagWriter::create(dir, WriterOptions::default()).unwrap();
    let topic = bag
        .add_topic(
            "/agent_driver/plan",
            type_name,
            &old_definition,
            &[Qos::reliable(10)],
        )
        .unwrap();
    for &(t, v) in &keyframes[..keyframes.len() - 1] {
        let straight: Vec<[f64; 2]> = (1..=6).map(|k| [v * 0.5 * k as f64, 0.0]).collect();
        let left: Vec<[f64; 2]> = straight.iter().map(|p| [p[0], 3.0]).collect();
        let msg = PlanResultBeforeSafetyFields {
            header: header(t, "base_link"),
            waypoints: points(&left),
            text_frame_waypoints: Vec::new(),
            waypoints_before_reflection: points(&straight),
            driving_plan: String::new(),
            source: "reflected".into(),
            reason: String::new(),
            collision_before_reflection: true,
            collision_after_reflection: false,
            latencies: vec![("reflection".into(), 0.001)],
            llm_calls: 0,
            prompt_tokens: 0,
            completion_tokens: 0,
            invalid_outputs: 0,
        };
        let cdr = agent_driver_interfaces::to_cdr(&msg).unwrap();
        // the current type cannot read it: it is the old version
        assert!(agent_driver_interfaces::from_cdr::<PlanResult>(&cdr).is_err());
        bag.write(topic, t as u64, t as u64, &cdr).unwrap();
    }
    bag.finish().unwrap();
}

#[test]
fn plan_bags_from_before_the_safety_fields_score_as_before() {
    let tmp = tempfile::tempdir().unwrap();
    let scenario = tmp.path().join("scenario");
    let keyframes = write_scenario(&scenario);
    let (old, new) = (tmp.path().join("old"), tmp.path().join("new"));
    write_old_plans(&old, &keyframes);
    write_plans(&new, &keyframes);
    let mut a = args(
        &scenario,
        vec![
            format!("old={}", old.display()),
            format!("new={}", new.display()),
        ],
    );
    a.allow_missing = true;
    a.baselines = false;
    let report = run(&a).unwrap();
    let (o, n) = (&report.runs[0], &report.runs[1]);
    assert_eq!((o.run.name.as_str(), n.run.name.as_str()), ("old", "new"));
    assert_eq!(o.metrics.missing, 1);
    assert_eq!(o.metrics.stp3.l2, n.metrics.stp3.l2);
    assert_eq!(
        o.metrics.uniad.collisions_per_step,
        n.metrics.uniad.collisions_per_step
    );
    assert_eq!(o.run.frames[0].source, "reflected");
}
