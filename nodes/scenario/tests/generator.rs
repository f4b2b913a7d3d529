//! Generator invariants, checked on what the bags actually hold (decoded with the bag
//! reader), plus the byte-identity of the committed sample bags with a fresh regeneration.

use std::path::{Path as FsPath, PathBuf};

use agent_driver_bag::BagReader;
use agent_driver_interfaces::agent_driver_msgs::msg::{
    BevMap, MissionGoal, OccupancyForecast, SceneFrame,
};
use agent_driver_interfaces::nav_msgs::msg::{OccupancyGrid, Odometry, Path};
use agent_driver_scenario::{generate, GenerateArgs};
use clap::Parser;

fn repo() -> PathBuf {
    FsPath::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// One keyframe as read back from a bag.
struct Frame {
    stamp: u64,
    topics: Vec<String>,
    odom: Odometry,
    goal: MissionGoal,
    future: Path,
    gt_veh: OccupancyForecast,
    gt_ped: OccupancyForecast,
    bev: BevMap,
    scene: SceneFrame,
}

fn load(bag: &FsPath) -> Vec<Frame> {
    let reader = BagReader::open_strict(bag).expect("bag opens without damage");
    let mut frames: Vec<Frame> = Vec::new();
    let mut cur: Option<(u64, Vec<String>, Vec<agent_driver_bag::BagMessage>)> = None;
    let flush = |c: (u64, Vec<String>, Vec<agent_driver_bag::BagMessage>),
                 frames: &mut Vec<Frame>| {
        let (stamp, topics, msgs) = c;
        let get = |t: &str| {
            msgs.iter()
                .find(|m| &*m.topic == t)
                .unwrap_or_else(|| panic!("{t} missing at {stamp}"))
        };
        frames.push(Frame {
            stamp,
            topics,
            odom: get("/localization/kinematic_state").decode().unwrap(),
            goal: get("/planning/mission_goal").decode().unwrap(),
            future: get("/ground_truth/ego_future").decode().unwrap(),
            gt_veh: get("/ground_truth/occupancy/vehicles").decode().unwrap(),
            gt_ped: get("/ground_truth/occupancy/pedestrians").decode().unwrap(),
            bev: get("/perception/map/bev").decode().unwrap(),
            scene: get("/agent_driver/scene").decode().unwrap(),
        });
    };
    for m in reader.messages() {
        match &mut cur {
            Some((t, topics, msgs)) if *t == m.log_time => {
                topics.push(m.topic.to_string());
                msgs.push(m.clone());
            }
            _ => {
                if let Some(c) = cur.take() {
                    flush(c, &mut frames);
                }
                cur = Some((m.log_time, vec![m.topic.to_string()], vec![m.clone()]));
            }
        }
    }
    if let Some(c) = cur.take() {
        flush(c, &mut frames);
    }
    frames
}

fn yaw_of(q: &agent_driver_interfaces::geometry_msgs::msg::Quaternion) -> f64 {
    2.0 * q.z.atan2(q.w)
}

/// Cells of `g` whose centre satisfies `inside`, and whether any of them is occupied.
fn any_occupied(g: &OccupancyGrid, inside: impl Fn(f64, f64) -> bool) -> bool {
    let info = &g.info;
    let res = f64::from(info.resolution);
    let (ox, oy) = (info.origin.position.x, info.origin.position.y);
    (0..info.height as usize).any(|r| {
        (0..info.width as usize).any(|c| {
            let x = ox + (c as f64 + 0.5) * res;
            let y = oy + (r as f64 + 0.5) * res;
            inside(x, y) && g.data[r * info.width as usize + c] > 0
        })
    })
}

/// The evaluation's ego box: 4.084 x 1.85, axis-aligned, shifted 0.5 m forward.
fn eval_box(px: f64, py: f64) -> impl Fn(f64, f64) -> bool {
    move |x, y| (x - px - 0.5).abs() <= 4.084 / 2.0 && (y - py).abs() <= 1.85 / 2.0
}

/// bags/val, decoded once for all tests of this file.
fn val() -> &'static [Frame] {
    static VAL: std::sync::OnceLock<Vec<Frame>> = std::sync::OnceLock::new();
    VAL.get_or_init(|| load(&repo().join("bags/val")))
}

/// bags/val_extra (the families added for issue #16), decoded once.
fn val_extra() -> &'static [Frame] {
    static VAL: std::sync::OnceLock<Vec<Frame>> = std::sync::OnceLock::new();
    VAL.get_or_init(|| load(&repo().join("bags/val_extra")))
}

/// The validation bags the contract tests run on.
fn val_bags() -> [(&'static str, &'static [Frame]); 2] {
    [("val", val()), ("val_extra", val_extra())]
}

#[test]
fn keyframes_follow_the_contract_order_and_stamps() {
    for (name, frames) in val_bags() {
        eprintln!("{name}: {} keyframes", frames.len());
        contract_order_and_stamps(frames);
    }
}

fn contract_order_and_stamps(frames: &[Frame]) {
    assert!(frames.len() >= 100, "only {} keyframes", frames.len());
    let order = [
        "/localization/kinematic_state",
        "/localization/acceleration",
        "/planning/mission_goal",
        "/perception/object_recognition/detection/objects",
        "/perception/object_recognition/objects",
        "/perception/occupancy/forecast",
        "/perception/map/bev",
        "/ground_truth/ego_future",
        "/ground_truth/occupancy/vehicles",
        "/ground_truth/occupancy/pedestrians",
        "/agent_driver/scene",
    ];
    for (i, f) in frames.iter().enumerate() {
        assert_eq!(f.topics, order, "keyframe {i}");
        let s = &f.odom.header.stamp;
        assert_eq!(s.sec as u64 * 1_000_000_000 + u64::from(s.nanosec), f.stamp);
        assert_eq!(f.scene.header.stamp, f.odom.header.stamp);
        assert_eq!(f.gt_veh.frames.len(), 6);
        assert_eq!(f.gt_veh.frame_times, vec![0.5, 1.0, 1.5, 2.0, 2.5, 3.0]);
        if i > 0 {
            let prev = &frames[i - 1];
            if prev.scene.scene_token == f.scene.scene_token {
                assert_eq!(f.stamp - prev.stamp, 500_000_000);
                assert_eq!(f.scene.frame_index, prev.scene.frame_index + 1);
            } else {
                assert!(f.stamp - prev.stamp >= 5_000_000_000, "scene gap at {i}");
                assert_eq!(f.scene.frame_index, 0);
            }
        }
    }
}

#[test]
fn expert_never_collides_and_stays_on_the_drivable_area() {
    for (name, frames) in val_bags() {
        eprintln!("{name}: {} keyframes", frames.len());
        expert_clear_and_on_road(frames);
    }
}

fn expert_clear_and_on_road(frames: &[Frame]) {
    for (i, f) in frames.iter().enumerate() {
        for (j, p) in f.future.poses.iter().enumerate() {
            let (px, py) = (p.pose.position.x, p.pose.position.y);
            let yaw = yaw_of(&p.pose.orientation);
            // the true ego box at that pose (rotated, not shifted)
            let inside = move |x: f64, y: f64| {
                let (dx, dy) = (x - px, y - py);
                let lx = dx * yaw.cos() + dy * yaw.sin();
                let ly = -dx * yaw.sin() + dy * yaw.cos();
                lx.abs() <= 4.084 / 2.0 && ly.abs() <= 1.85 / 2.0
            };
            assert!(
                !any_occupied(&f.gt_veh.frames[j], inside),
                "keyframe {i} step {j}: ego box on a vehicle"
            );
            assert!(
                !any_occupied(&f.gt_ped.frames[j], inside),
                "keyframe {i} step {j}: ego box on a pedestrian"
            );
        }
        // now: every cell under the ego box is drivable
        let drivable = f
            .bev
            .layers
            .iter()
            .find(|l| l.name == "drivable")
            .expect("drivable layer");
        let g = &drivable.grid;
        let res = f64::from(g.info.resolution);
        for r in 0..g.info.height as usize {
            for c in 0..g.info.width as usize {
                let x = g.info.origin.position.x + (c as f64 + 0.5) * res;
                let y = g.info.origin.position.y + (r as f64 + 0.5) * res;
                if x.abs() <= 2.0 && y.abs() <= 0.9 {
                    assert_eq!(
                        g.data[r * g.info.width as usize + c],
                        100,
                        "keyframe {i}: ego off the road at ({x}, {y})"
                    );
                }
            }
        }
    }
}

#[test]
fn ground_truth_future_matches_later_odometry_and_mission_goal() {
    for (name, frames) in val_bags() {
        let (checked, turns) = future_and_goal(frames);
        eprintln!("{name}: {checked} poses compared, {turns} LEFT/RIGHT goals");
        assert!(checked > 500, "{name}: only {checked} poses compared");
        if name == "val" {
            assert!(turns >= 10, "only {turns} LEFT/RIGHT goals");
        } else {
            // the lane changes and swerves give LEFT goals
            assert!(turns >= 1, "{name}: no LEFT/RIGHT goal");
        }
    }
}

/// Checks the ground-truth future against later odometry and the mission-goal rule;
/// returns the poses compared and the keyframes with a LEFT/RIGHT goal.
fn future_and_goal(frames: &[Frame]) -> (usize, usize) {
    let mut checked = 0;
    for (i, f) in frames.iter().enumerate() {
        let o = &f.odom.pose.pose;
        let yaw0 = yaw_of(&o.orientation);
        for j in 1..=6 {
            let Some(later) = frames.get(i + j) else {
                break;
            };
            if later.scene.scene_token != f.scene.scene_token {
                break;
            }
            let p = &later.odom.pose.pose;
            let (dx, dy) = (p.position.x - o.position.x, p.position.y - o.position.y);
            let lx = dx * yaw0.cos() + dy * yaw0.sin();
            let ly = -dx * yaw0.sin() + dy * yaw0.cos();
            let g = &f.future.poses[j - 1];
            assert!(
                (g.pose.position.x - lx).abs() < 1e-6 && (g.pose.position.y - ly).abs() < 1e-6,
                "keyframe {i} step {j}"
            );
            let dyaw = yaw_of(&p.orientation) - yaw0;
            let gyaw = yaw_of(&g.pose.orientation);
            assert!((dyaw - gyaw).sin().abs() < 1e-6);
            assert_eq!(g.header.stamp, later.odom.header.stamp);
            checked += 1;
        }
        let end_y = f.future.poses[5].pose.position.y;
        let want = if end_y >= 2.0 {
            MissionGoal::LEFT
        } else if end_y <= -2.0 {
            MissionGoal::RIGHT
        } else {
            MissionGoal::FORWARD
        };
        assert_eq!(f.goal.command, want, "keyframe {i}");
    }
    let turns = frames
        .iter()
        .filter(|f| f.goal.command != MissionGoal::FORWARD)
        .count();
    (checked, turns)
}

#[test]
fn a_constant_velocity_plan_collides_in_a_noticeable_share_of_frames() {
    let frames = val();
    let mut cv = 0;
    let mut gt = 0;
    for f in frames {
        let v = f.odom.twist.twist.linear.x;
        let hit = |px: f64, py: f64, j: usize| {
            any_occupied(&f.gt_veh.frames[j], eval_box(px, py))
                || any_occupied(&f.gt_ped.frames[j], eval_box(px, py))
        };
        if (0..6).any(|j| hit(v * 0.5 * (j + 1) as f64, 0.0, j)) {
            cv += 1;
        }
        if (0..6).any(|j| {
            hit(
                f.future.poses[j].pose.position.x,
                f.future.poses[j].pose.position.y,
                j,
            )
        }) {
            gt += 1;
        }
    }
    let n = frames.len() as f64;
    eprintln!("constant velocity collides in {cv}/{n} keyframes, the expert's box (eval convention) in {gt}");
    assert!(
        cv as f64 / n >= 0.10,
        "constant velocity collides in only {cv} of {n} keyframes"
    );
    assert!(
        (gt as f64) < 0.3 * cv as f64,
        "the expert collides too often in the eval convention: {gt}"
    );
}

#[derive(Parser)]
struct Cmd {
    #[command(flatten)]
    args: GenerateArgs,
}

/// The `agent_driver generate` commands that bags/README.md gives, as parsed arguments.
fn readme_commands() -> Vec<GenerateArgs> {
    let text = std::fs::read_to_string(repo().join("bags/README.md")).expect("bags/README.md");
    text.lines()
        .filter_map(|l| l.trim().strip_prefix("agent_driver generate "))
        .map(|rest| {
            let words = std::iter::once("generate").chain(rest.split_whitespace());
            Cmd::try_parse_from(words)
                .expect("README command parses")
                .args
        })
        .collect()
}

#[test]
fn committed_bags_regenerate_byte_for_byte() {
    let cmds = readme_commands();
    assert!(
        cmds.len() >= 4,
        "bags/README.md should give the val, train, val_extra and train_extra commands"
    );
    let tmp = tempfile::tempdir().unwrap();
    for (n, mut args) in cmds.into_iter().enumerate() {
        let committed_bag = repo().join(&args.out);
        let committed_manifest = args.manifest.as_ref().map(|m| repo().join(m));
        let name = args.out.file_name().unwrap().to_owned();
        args.out = tmp.path().join(format!("{n}")).join(&name);
        std::fs::create_dir_all(args.out.parent().unwrap()).unwrap();
        args.manifest = committed_manifest
            .as_ref()
            .map(|_| tmp.path().join(format!("{n}.json")));
        generate(&args).expect("generation succeeds");
        let mut files: Vec<_> = std::fs::read_dir(&committed_bag)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        files.sort();
        let mut fresh: Vec<_> = std::fs::read_dir(&args.out)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        fresh.sort();
        assert_eq!(files, fresh, "files of {}", committed_bag.display());
        for f in files {
            let a = std::fs::read(committed_bag.join(&f)).unwrap();
            let b = std::fs::read(args.out.join(&f)).unwrap();
            assert!(
                a == b,
                "{} differs from a fresh regeneration",
                committed_bag.join(&f).display()
            );
        }
        if let (Some(c), Some(m)) = (committed_manifest, &args.manifest) {
            assert!(
                std::fs::read(&c).unwrap() == std::fs::read(m).unwrap(),
                "{} differs",
                c.display()
            );
        }
    }
}

#[test]
fn every_family_is_in_val_and_train() {
    use agent_driver_scenario::scenes::{CLASSIC_FAMILIES, EXTRA_FAMILIES};
    for (name, families) in [
        ("val", &CLASSIC_FAMILIES[..]),
        ("train", &CLASSIC_FAMILIES[..]),
        ("val_extra", &EXTRA_FAMILIES[..]),
        ("train_extra", &EXTRA_FAMILIES[..]),
    ] {
        let text =
            std::fs::read_to_string(repo().join(format!("bags/{name}.manifest.json"))).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        let fams: std::collections::BTreeSet<&str> = v["frames"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| f["family"].as_str().unwrap())
            .collect();
        let want: std::collections::BTreeSet<&str> = families.iter().map(|f| f.name()).collect();
        assert_eq!(fams, want, "families of {name}");
    }
}

#[test]
fn bad_arguments_are_errors_not_panics() {
    let tmp = tempfile::tempdir().unwrap();
    let base = Cmd::try_parse_from([
        "g",
        "--out",
        tmp.path().join("x").to_str().unwrap(),
        "--scenes",
        "1",
        "--frames",
        "2",
    ])
    .unwrap()
    .args;
    for mutate in [
        |a: &mut GenerateArgs| a.mix = "warp_drive=1".into(),
        |a: &mut GenerateArgs| a.scenes = 0,
        |a: &mut GenerateArgs| a.modes = 7,
        |a: &mut GenerateArgs| a.miss_rate = 2.0,
        |a: &mut GenerateArgs| a.pos_noise = f64::NAN,
    ] {
        let mut a = base.clone();
        mutate(&mut a);
        assert!(generate(&a).is_err());
    }
    // an existing non-empty output directory is refused
    std::fs::write(tmp.path().join("file"), b"x").unwrap();
    let mut a = base.clone();
    a.out = tmp.path().to_path_buf();
    assert!(generate(&a).is_err());
}

/// The added families as the committed `bags/val_extra` holds them, in the evaluation's
/// convention: on free road the ego's speed never changes within a scene; in
/// naive_collision the constant-velocity plan from the first keyframe runs into a
/// ground-truth vehicle cell while the expert's future does not.
#[test]
fn val_extra_free_road_keeps_speed_and_the_naive_plan_collides() {
    let frames = val_extra();
    let text = std::fs::read_to_string(repo().join("bags/val_extra.manifest.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let family: std::collections::BTreeMap<u64, String> = v["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            (
                f["stamp_ns"].as_u64().unwrap(),
                f["family"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    let (mut free, mut naive) = (0, 0);
    for (i, f) in frames.iter().enumerate() {
        let fam = family[&f.stamp].as_str();
        let speed = f.odom.twist.twist.linear.x;
        if fam == "free_road" && f.scene.frame_index > 0 {
            let prev = frames[i - 1].odom.twist.twist.linear.x;
            assert!((speed - prev).abs() < 0.05, "free road: {prev} -> {speed}");
            free += 1;
        }
        if fam == "naive_collision" && f.scene.frame_index == 0 {
            let cv = (0..6).any(|j| {
                any_occupied(
                    &f.gt_veh.frames[j],
                    eval_box(speed * 0.5 * (j + 1) as f64, 0.0),
                )
            });
            assert!(
                cv,
                "the constant-velocity plan misses the obstacle at {}",
                f.stamp
            );
            let gt = (0..6).any(|j| {
                let p = &f.future.poses[j].pose.position;
                any_occupied(&f.gt_veh.frames[j], eval_box(p.x, p.y))
            });
            assert!(!gt, "the expert hits a vehicle at {}", f.stamp);
            naive += 1;
        }
    }
    assert!(
        free >= 40 && naive >= 2,
        "{free} free-road keyframes, {naive} naive scenes"
    );
}
