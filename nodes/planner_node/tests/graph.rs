//! The planner in the real graph: tool_server, memory_service, the four adapters and the
//! planner as processes, keyframes from the sample bag published on the raw input
//! topics. One PlanResult and one ReasoningTrace per keyframe, tool steps answered by the
//! tool server; then the tool server is killed and the next frame's plan says that the
//! in-process tool library answered instead.
//!
//! Starts DDS participants, so it is ignored by a plain `cargo test`; run it inside a
//! private network namespace, after building the binaries:
//! `../shared/tools/netns-run cargo test -p agent_driver_planner --test graph -- --ignored`

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

use agent_driver_bag::BagReader;
use agent_driver_interfaces::agent_driver_msgs::msg::{
    BevMap, MissionGoal, OccupancyForecast, PlanResult, ReasoningTrace, SceneFrame,
};
use agent_driver_interfaces::autoware_perception_msgs::msg::{DetectedObjects, PredictedObjects};
use agent_driver_interfaces::autoware_planning_msgs::msg::Trajectory;
use agent_driver_interfaces::geometry_msgs::msg::AccelWithCovarianceStamped;
use agent_driver_interfaces::nav_msgs::msg::Odometry;
use agent_driver_interfaces::RosMessage;
use agent_driver_runtime::{qos, RosArgs, RosEnv, RosNode, RosPublisher, RosSubscription};
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::{Child, Command};

const DOMAIN: u16 = 61;

fn env() -> RosEnv {
    RosEnv::from_lookup(|k| match k {
        "ROS_DOMAIN_ID" => Some(DOMAIN.to_string()),
        "ROS_AUTOMATIC_DISCOVERY_RANGE" => Some("LOCALHOST".into()),
        _ => None,
    })
    .unwrap()
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The directory the other packages' binaries were built into (beside this test's deps/).
fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent().unwrap().parent().unwrap().to_path_buf()
}

/// Starts a node binary and waits until its log says `ready_marker` (if given).
async fn start(exe: &Path, args: &[String], ready_marker: Option<&str>) -> Child {
    assert!(
        exe.is_file(),
        "{} is missing: build the workspace's binaries first",
        exe.display()
    );
    let mut child = Command::new(exe)
        .args(args)
        .env("ROS_DOMAIN_ID", DOMAIN.to_string())
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .unwrap_or_else(|e| panic!("{} starts: {e}", exe.display()));
    let stdout = BufReader::new(child.stdout.take().unwrap()).lines();
    let stderr = BufReader::new(child.stderr.take().unwrap()).lines();
    let marker = ready_marker.unwrap_or_default().to_string();
    let (tx, rx) = tokio::sync::oneshot::channel();
    // keep draining both pipes so the child never blocks on a full pipe
    let name = exe.file_name().unwrap().to_string_lossy().to_string();
    tokio::spawn(async move {
        let mut tx = Some(tx);
        let (mut out, mut err) = (stdout, stderr);
        loop {
            let line = tokio::select! {
                l = out.next_line() => l,
                l = err.next_line() => l,
            };
            match line {
                Ok(Some(l)) => {
                    if std::env::var_os("PLANNER_TEST_LOGS").is_some() {
                        eprintln!("[{name}] {l}");
                    }
                    if l.contains(&marker) {
                        if let Some(tx) = tx.take() {
                            let _ = tx.send(());
                        }
                    }
                }
                _ => break,
            }
        }
    });
    if let Some(m) = ready_marker {
        let ready = tokio::time::timeout(Duration::from_secs(30), rx).await;
        assert!(
            matches!(ready, Ok(Ok(()))),
            "{} did not log '{m}'",
            exe.display()
        );
    }
    child
}

/// The raw input messages of one keyframe of the bag.
#[derive(Default, Clone)]
struct RawFrame {
    stamp_ns: i64,
    odometry: Option<Odometry>,
    accel: Option<AccelWithCovarianceStamped>,
    goal: Option<MissionGoal>,
    detections: Option<DetectedObjects>,
    predictions: Option<PredictedObjects>,
    occupancy: Option<OccupancyForecast>,
    map: Option<BevMap>,
    scene: Option<SceneFrame>,
}

fn raw_frames(n: usize) -> Vec<RawFrame> {
    let reader = BagReader::open(repo().join("bags/val")).unwrap();
    let mut by_time: BTreeMap<u64, RawFrame> = BTreeMap::new();
    for m in reader.messages() {
        let f = by_time.entry(m.log_time).or_default();
        f.stamp_ns = m.log_time as i64;
        match &*m.topic {
            "/localization/kinematic_state" => f.odometry = m.decode().ok(),
            "/localization/acceleration" => f.accel = m.decode().ok(),
            "/planning/mission_goal" => f.goal = m.decode().ok(),
            "/perception/object_recognition/detection/objects" => f.detections = m.decode().ok(),
            "/perception/object_recognition/objects" => f.predictions = m.decode().ok(),
            "/perception/occupancy/forecast" => f.occupancy = m.decode().ok(),
            "/perception/map/bev" => f.map = m.decode().ok(),
            "/agent_driver/scene" => f.scene = m.decode().ok(),
            _ => {}
        }
    }
    by_time.into_values().take(n).collect()
}

struct Inputs {
    odometry: RosPublisher<Odometry>,
    accel: RosPublisher<AccelWithCovarianceStamped>,
    goal: RosPublisher<MissionGoal>,
    detections: RosPublisher<DetectedObjects>,
    predictions: RosPublisher<PredictedObjects>,
    occupancy: RosPublisher<OccupancyForecast>,
    map: RosPublisher<BevMap>,
    scene: RosPublisher<SceneFrame>,
}

impl Inputs {
    fn new(node: &RosNode) -> Inputs {
        Inputs {
            odometry: node
                .publisher("/localization/kinematic_state", qos::default())
                .unwrap(),
            accel: node
                .publisher("/localization/acceleration", qos::default())
                .unwrap(),
            goal: node
                .publisher("/planning/mission_goal", qos::default())
                .unwrap(),
            detections: node
                .publisher(
                    "/perception/object_recognition/detection/objects",
                    qos::default(),
                )
                .unwrap(),
            predictions: node
                .publisher("/perception/object_recognition/objects", qos::default())
                .unwrap(),
            occupancy: node
                .publisher("/perception/occupancy/forecast", qos::default())
                .unwrap(),
            map: node
                .publisher("/perception/map/bev", qos::default())
                .unwrap(),
            scene: node
                .publisher("/agent_driver/scene", qos::default())
                .unwrap(),
        }
    }

    async fn wait_for_graph(&self) {
        let t = Duration::from_secs(30);
        // odometry: the planner and the detection adapter
        assert!(self.odometry.wait_for_subscribers(2, t).await);
        assert!(self.goal.wait_for_subscribers(1, t).await);
        assert!(self.detections.wait_for_subscribers(1, t).await);
        assert!(self.predictions.wait_for_subscribers(1, t).await);
        assert!(self.occupancy.wait_for_subscribers(1, t).await);
        assert!(self.map.wait_for_subscribers(1, t).await);
    }

    async fn publish(&self, f: &RawFrame) {
        async fn one<T: RosMessage>(p: &RosPublisher<T>, m: &Option<T>) {
            if let Some(m) = m {
                p.publish(m.clone()).await.unwrap();
            }
        }
        one(&self.odometry, &f.odometry).await;
        one(&self.accel, &f.accel).await;
        one(&self.goal, &f.goal).await;
        one(&self.detections, &f.detections).await;
        one(&self.predictions, &f.predictions).await;
        one(&self.occupancy, &f.occupancy).await;
        one(&self.map, &f.map).await;
        one(&self.scene, &f.scene).await;
    }
}

fn ns(t: &agent_driver_interfaces::builtin_interfaces::msg::Time) -> i64 {
    i64::from(t.sec) * 1_000_000_000 + i64::from(t.nanosec)
}

/// The plan and the trace of keyframe `stamp_ns`, within `timeout`.
async fn outputs(
    plans: &RosSubscription<PlanResult>,
    traces: &RosSubscription<ReasoningTrace>,
    stamp_ns: i64,
    timeout: Duration,
) -> (PlanResult, ReasoningTrace) {
    let plan = tokio::time::timeout(timeout, plans.recv())
        .await
        .map(|(p, _)| p)
        .unwrap_or_else(|_| panic!("no PlanResult for {stamp_ns}"));
    // plans come in keyframe order, one each: the next one must be this keyframe's
    assert_eq!(
        ns(&plan.header.stamp),
        stamp_ns,
        "plan for another keyframe"
    );
    let trace = tokio::time::timeout(timeout, async {
        loop {
            let (t, _) = traces.recv().await;
            if ns(&t.header.stamp) == stamp_ns {
                return t;
            }
        }
    })
    .await
    .unwrap_or_else(|_| panic!("no ReasoningTrace for {stamp_ns}"));
    (plan, trace)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "starts DDS: run under netns-run with --ignored"]
async fn one_plan_and_trace_per_keyframe_and_a_dead_tool_server_is_named() {
    let frames = raw_frames(3);
    assert_eq!(frames.len(), 3);
    let dir = tempfile::tempdir().unwrap();
    let bin = bin_dir();
    let ros = |extra: &[&str]| -> Vec<String> {
        let mut v = vec!["--ros-args".to_string()];
        for e in extra {
            v.push("-p".into());
            v.push((*e).to_string());
        }
        v
    };
    let mut tool_server = start(
        &bin.join("tool_server"),
        &ros(&[]),
        Some("tool_server ready"),
    )
    .await;
    let _memory = start(
        &bin.join("memory_service"),
        &ros(&[
            &format!("store_path:={}", dir.path().join("m.sqlite").display()),
            "create_if_missing:=true",
            &format!(
                "commonsense.dir:={}",
                repo().join("params/commonsense").display()
            ),
        ]),
        Some("memory_service ready"),
    )
    .await;
    let mut adapters = Vec::new();
    for a in [
        "detection_adapter",
        "prediction_adapter",
        "occupancy_adapter",
        "map_adapter",
    ] {
        adapters.push(start(&bin.join(a), &ros(&[]), None).await);
    }
    let _planner = start(
        Path::new(env!("CARGO_BIN_EXE_planner")),
        &ros(&[
            "services.call_timeout_ms:=3000",
            "services.memory_timeout_ms:=3000",
        ]),
        Some("planner ready"),
    )
    .await;

    let node = RosNode::builder("planner_graph_test")
        .args(RosArgs::parse(["planner_graph_test"]).unwrap().0)
        .env(env())
        .handle_signals(false)
        .build()
        .unwrap();
    let plans = node
        .subscription::<PlanResult>("/agent_driver/plan", qos::default())
        .unwrap();
    let traces = node
        .subscription::<ReasoningTrace>("/agent_driver/trace", qos::default())
        .unwrap();
    let trajectories = node
        .subscription::<Trajectory>("/planning/trajectory", qos::default())
        .unwrap();
    let inputs = Inputs::new(&node);
    inputs.wait_for_graph().await;
    assert!(plans.wait_for_publisher(Duration::from_secs(30)).await);
    assert!(traces.wait_for_publisher(Duration::from_secs(30)).await);
    // let the planner's service clients discover the servers
    tokio::time::sleep(Duration::from_secs(2)).await;

    for f in &frames[..2] {
        inputs.publish(f).await;
        let (plan, trace) = outputs(&plans, &traces, f.stamp_ns, Duration::from_secs(20)).await;
        assert_eq!(plan.waypoints.len(), 6);
        assert_eq!(plan.text_frame_waypoints.len(), 6);
        assert!(
            ["embedded", "reflected"].contains(&plan.source.as_str()),
            "source {}",
            plan.source
        );
        assert!(!plan.reason.contains("tools:"), "reason: {}", plan.reason);
        assert!(!plan.reason.contains("memory:"), "reason: {}", plan.reason);
        assert!(!plan.driving_plan.is_empty());
        assert!(plan.latencies.iter().any(|l| l.stage == "tools"));
        let tool_steps: Vec<_> = trace.steps.iter().filter(|s| s.stage == "tools").collect();
        assert!(
            tool_steps
                .iter()
                .any(|s| s.tool_name == "get_object_detections_in_range" && s.ok),
            "tool steps: {tool_steps:?}"
        );
        assert!(trace.steps.iter().any(|s| s.stage == "memory" && s.ok));
        assert!(trace.steps.iter().any(|s| s.stage == "motion_plan"));
        assert_eq!(trace.reasoner, "embedded");
    }

    // kill the tool server: the next frame's tools are answered in-process, and said so
    tool_server.kill().await.unwrap();
    let f = &frames[2];
    inputs.publish(f).await;
    let (plan, trace) = outputs(&plans, &traces, f.stamp_ns, Duration::from_secs(30)).await;
    assert!(
        plan.reason.contains("tools: /agent_driver/call_tool")
            && plan.reason.contains("used in-process tool library"),
        "reason: {}",
        plan.reason
    );
    assert!(trace
        .steps
        .iter()
        .any(|s| s.stage == "tools" && s.tool_name == "get_object_detections_in_range" && s.ok));
    assert_eq!(plan.waypoints.len(), 6);

    // exactly one plan and one trajectory per keyframe
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(plans.try_recv().is_none(), "a second plan was published");
    let mut n = 0;
    while let Some((t, _)) = trajectories.try_recv() {
        assert_eq!(t.points.len(), 7);
        n += 1;
    }
    assert_eq!(n, 3, "trajectories published");
    drop(adapters);
}
