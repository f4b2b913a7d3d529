//! The real `bag_player` binary against a peer node in this test process: lockstep with
//! a planner stand-in that answers each keyframe late, lockstep with one that never
//! answers, `/clock`, and damaged bags (truncated, corrupted, not a bag at all).
//!
//! Starts DDS participants, so ignored by a plain `cargo test`; run inside a private
//! network namespace:
//! `../shared/tools/netns-run cargo test -p agent_driver_bag_player --test dds -- --ignored`

use std::path::Path;
use std::process::{ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use agent_driver_bag::{BagReader, BagWriter, Qos, WriterOptions};
use agent_driver_interfaces::agent_driver_msgs::msg::{PlanResult, SceneFrame};
use agent_driver_interfaces::builtin_interfaces::msg::Time;
use agent_driver_interfaces::nav_msgs::msg::Odometry;
use agent_driver_interfaces::rosgraph_msgs::msg::Clock;
use agent_driver_interfaces::std_msgs::msg::Header;
use agent_driver_runtime::{qos, RosArgs, RosEnv, RosNode};
use tokio::io::{AsyncBufReadExt, AsyncRead, BufReader};
use tokio::process::{Child, Command};
use tokio::sync::mpsc;

const T0: u64 = 1_000_000_000_000;
const ODOM: &str = "/localization/kinematic_state";
const SCENE: &str = "/agent_driver/scene";

fn stamp(ns: u64) -> Time {
    Time {
        sec: (ns / 1_000_000_000) as i32,
        nanosec: (ns % 1_000_000_000) as u32,
    }
}

/// `frames` keyframes 0.5 s apart with odometry + scene, and one extra keyframe with a
/// scene only (published without waiting).
fn write_bag(dir: &Path, frames: u64, chunk_size: u64) {
    let opts = WriterOptions {
        chunk_size,
        ..WriterOptions::default()
    };
    let mut w = BagWriter::create(dir, opts).unwrap();
    let odom = w
        .add_typed_topic::<Odometry>(ODOM, &[Qos::reliable(10)])
        .unwrap();
    let scene = w
        .add_typed_topic::<SceneFrame>(SCENE, &[Qos::reliable(10)])
        .unwrap();
    for k in 0..=frames {
        let t = T0 + k * 500_000_000;
        let header = Header {
            stamp: stamp(t),
            frame_id: "map".into(),
        };
        if k < frames {
            let o = Odometry {
                header: header.clone(),
                child_frame_id: "base_link".into(),
                ..Odometry::default()
            };
            w.write_message(odom, t, t, &o).unwrap();
        }
        let s = SceneFrame {
            header,
            scene_token: "s".into(),
            frame_token: format!("f{k}"),
            frame_index: k as u32,
        };
        w.write_message(scene, t, t, &s).unwrap();
    }
    w.finish().unwrap();
}

fn env_for(domain: u16) -> RosEnv {
    RosEnv::from_lookup(|k| match k {
        "ROS_DOMAIN_ID" => Some(domain.to_string()),
        "ROS_AUTOMATIC_DISCOVERY_RANGE" => Some("LOCALHOST".into()),
        _ => None,
    })
    .unwrap()
}

struct Player {
    child: Child,
    out: mpsc::UnboundedReceiver<String>,
    log: Arc<Mutex<Vec<String>>>,
}

fn forward(
    out: impl AsyncRead + Unpin + Send + 'static,
    tx: mpsc::UnboundedSender<String>,
    log: Arc<Mutex<Vec<String>>>,
) {
    tokio::spawn(async move {
        let mut l = BufReader::new(out).lines();
        while let Ok(Some(line)) = l.next_line().await {
            eprintln!("[player] {line}");
            log.lock().unwrap().push(line.clone());
            let _ = tx.send(line);
        }
    });
}

fn start_player(args: &[&str], domain: u16) -> Player {
    let mut child = Command::new(env!("CARGO_BIN_EXE_bag_player"))
        .args(args)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .expect("bag_player starts");
    let (tx, out) = mpsc::unbounded_channel();
    let log = Arc::new(Mutex::new(Vec::new()));
    forward(child.stdout.take().unwrap(), tx.clone(), log.clone());
    forward(child.stderr.take().unwrap(), tx, log.clone());
    Player { child, out, log }
}

impl Player {
    async fn finish(mut self, secs: u64) -> (ExitStatus, String) {
        let status = tokio::time::timeout(Duration::from_secs(secs), self.child.wait())
            .await
            .expect("bag_player exits in time")
            .unwrap();
        // Let the forwarders drain.
        tokio::time::sleep(Duration::from_millis(200)).await;
        while self.out.try_recv().is_ok() {}
        let text = self.log.lock().unwrap().join("\n");
        (status, text)
    }
}

fn field(summary: &str, key: &str) -> u64 {
    let line = summary
        .lines()
        .find(|l| l.starts_with("bag_player summary"))
        .unwrap_or_else(|| panic!("no summary line in:\n{summary}"));
    line.split_whitespace()
        .find_map(|w| w.strip_prefix(&format!("{key}=")))
        .unwrap_or_else(|| panic!("no {key} in {line}"))
        .parse()
        .unwrap()
}

/// The planner stand-in: receives odometry and /clock; answers each odometry with a
/// PlanResult of the same stamp after `delay` (never, if `None`).
struct Peer {
    odom_at: Arc<Mutex<Vec<(Time, Instant)>>>,
    plan_sent_at: Arc<Mutex<Vec<(Time, Instant)>>>,
    clocks: Arc<Mutex<Vec<Time>>>,
    scenes: Arc<Mutex<Vec<u32>>>,
    _node: RosNode,
}

async fn start_peer(domain: u16, delay: Option<Duration>) -> Peer {
    let (args, _) = RosArgs::parse(["peer"]).unwrap();
    let node = RosNode::builder("planner_stand_in")
        .args(args)
        .env(env_for(domain))
        .handle_signals(false)
        .build()
        .unwrap();
    let odom = node
        .subscription::<Odometry>(ODOM, qos::frame_data(100))
        .unwrap();
    let scene = node
        .subscription::<SceneFrame>(SCENE, qos::frame_data(100))
        .unwrap();
    let clock = node
        .subscription::<Clock>("/clock", qos::default())
        .unwrap();
    let plans = node
        .publisher::<PlanResult>("/agent_driver/plan", qos::frame_data(100))
        .unwrap();
    let peer = Peer {
        odom_at: Arc::default(),
        plan_sent_at: Arc::default(),
        clocks: Arc::default(),
        scenes: Arc::default(),
        _node: node,
    };
    let (odom_at, sent) = (peer.odom_at.clone(), peer.plan_sent_at.clone());
    tokio::spawn(async move {
        loop {
            let (o, _) = odom.recv().await;
            odom_at
                .lock()
                .unwrap()
                .push((o.header.stamp.clone(), Instant::now()));
            if let Some(d) = delay {
                tokio::time::sleep(d).await;
                let plan = PlanResult {
                    header: o.header.clone(),
                    driving_plan: "move_forward with a constant speed".into(),
                    ..PlanResult::default()
                };
                sent.lock()
                    .unwrap()
                    .push((o.header.stamp.clone(), Instant::now()));
                plans.publish(plan).await.unwrap();
            }
        }
    });
    let clocks = peer.clocks.clone();
    tokio::spawn(async move {
        loop {
            let (c, _) = clock.recv().await;
            clocks.lock().unwrap().push(c.clock);
        }
    });
    let scenes = peer.scenes.clone();
    tokio::spawn(async move {
        loop {
            let (s, _) = scene.recv().await;
            scenes.lock().unwrap().push(s.frame_index);
        }
    });
    peer
}

#[tokio::test]
#[ignore = "starts DDS participants; run inside netns-run"]
async fn lockstep_waits_for_each_late_plan() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("b");
    let frames = 5;
    write_bag(&bag, frames, 512 * 1024);
    let domain = 73;
    let peer = start_peer(domain, Some(Duration::from_millis(400))).await;
    let player = start_player(
        &[
            bag.to_str().unwrap(),
            "--lockstep",
            "--lockstep-timeout",
            "20",
            "--wait-for-subscribers",
            "30",
        ],
        domain,
    );
    let (status, out) = player.finish(120).await;
    assert!(status.success(), "{out}");
    assert_eq!(field(&out, "keyframes"), frames + 1);
    assert_eq!(field(&out, "lockstep_waits"), frames);
    assert_eq!(field(&out, "lockstep_matched"), frames);
    assert_eq!(field(&out, "lockstep_timeouts"), 0);
    tokio::time::sleep(Duration::from_millis(300)).await;

    let odom = peer.odom_at.lock().unwrap().clone();
    let sent = peer.plan_sent_at.lock().unwrap().clone();
    let want: Vec<Time> = (0..frames).map(|k| stamp(T0 + k * 500_000_000)).collect();
    assert_eq!(
        odom.iter().map(|(t, _)| t.clone()).collect::<Vec<_>>(),
        want
    );
    // Lockstep: keyframe k+1 only came after the plan for keyframe k was sent.
    for k in 1..frames as usize {
        assert!(
            odom[k].1 >= sent[k - 1].1,
            "keyframe {k} published before plan {}",
            k - 1
        );
    }
    assert_eq!(
        *peer.scenes.lock().unwrap(),
        (0..=frames as u32).collect::<Vec<_>>()
    );
    // /clock carried every keyframe's bag time.
    let clocks = peer.clocks.lock().unwrap().clone();
    for k in 0..=frames {
        assert!(
            clocks.contains(&stamp(T0 + k * 500_000_000)),
            "clock for keyframe {k} in {clocks:?}"
        );
    }
}

#[tokio::test]
#[ignore = "starts DDS participants; run inside netns-run"]
async fn lockstep_without_answers_times_out_and_still_publishes_everything() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("b");
    let frames = 4;
    write_bag(&bag, frames, 512 * 1024);
    let domain = 74;
    let peer = start_peer(domain, None).await;
    let player = start_player(
        &[
            bag.to_str().unwrap(),
            "--lockstep",
            "--lockstep-timeout",
            "0.3",
            "--wait-for-subscribers",
            "30",
            "--wait-for",
            &format!("{ODOM},{SCENE}"),
        ],
        domain,
    );
    let (status, out) = player.finish(120).await;
    assert!(status.success(), "{out}");
    assert_eq!(field(&out, "keyframes"), frames + 1);
    assert_eq!(field(&out, "lockstep_waits"), frames);
    assert_eq!(field(&out, "lockstep_matched"), 0);
    assert_eq!(field(&out, "lockstep_timeouts"), frames);
    assert_eq!(
        out.matches("lockstep timeout for stamp").count() as u64,
        frames
    );
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(peer.odom_at.lock().unwrap().len() as u64, frames);
    assert_eq!(
        *peer.scenes.lock().unwrap(),
        (0..=frames as u32).collect::<Vec<_>>()
    );
}

#[tokio::test]
#[ignore = "starts DDS participants; run inside netns-run"]
async fn damaged_bags_play_what_is_readable_and_exit_nonzero() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("b");
    // Small chunks: one per message or so, so damage leaves some chunks intact.
    write_bag(&bag, 12, 200);
    let mcap = bag.join("b_0.mcap");
    let bytes = std::fs::read(&mcap).unwrap();
    let domain = 75;

    // Truncated in the middle, without metadata.yaml (a crashed recorder).
    // The schemas and the summary take much of a small file, so look for a cut that
    // keeps some messages and loses others.
    let cut_at = (1..20)
        .map(|i| bytes.len() * i / 20)
        .find(|&at| {
            let n = BagReader::from_mcap_bytes("x", &bytes[..at])
                .unwrap()
                .message_count();
            (5..20).contains(&n)
        })
        .expect("a cut in the message section");
    let cut = dir.path().join("cut");
    std::fs::create_dir(&cut).unwrap();
    std::fs::write(cut.join("cut_0.mcap"), &bytes[..cut_at]).unwrap();
    let readable = BagReader::open(&cut).unwrap();
    let n = readable.message_count() as u64;
    let offset = readable.damage()[0].offset;
    let (status, out) = start_player(
        &[
            cut.to_str().unwrap(),
            "--rate",
            "50",
            "--wait-for-subscribers",
            "0",
            "--settle",
            "0",
        ],
        domain,
    )
    .finish(60)
    .await;
    assert_eq!(status.code(), Some(2), "{out}");
    assert_eq!(field(&out, "messages"), n);
    assert!(
        out.contains(&format!("at byte {offset}")),
        "byte offset reported:\n{out}"
    );
    assert!(out.contains("truncated"), "{out}");
    assert!(!out.contains("panicked"), "{out}");

    // One corrupted byte inside a chunk in the middle: that chunk is skipped, the rest plays.
    let bad = dir.path().join("bad");
    std::fs::create_dir(&bad).unwrap();
    let corrupted = |at: usize| {
        let mut c = bytes.clone();
        c[at] ^= 0x5a;
        c
    };
    let at = (cut_at / 2..cut_at)
        .find(|&at| {
            let r = BagReader::from_mcap_bytes("x", &corrupted(at)).unwrap();
            (10..24).contains(&r.message_count())
        })
        .expect("a byte whose corruption costs a chunk");
    let corrupt = corrupted(at);
    std::fs::write(bad.join("bad_0.mcap"), &corrupt).unwrap();
    let readable = BagReader::open(&bad).unwrap();
    assert!(!readable.damage().is_empty());
    let n = readable.message_count() as u64;
    let (status, out) = start_player(
        &[
            bad.to_str().unwrap(),
            "--rate",
            "50",
            "--wait-for-subscribers",
            "0",
            "--settle",
            "0",
        ],
        domain,
    )
    .finish(60)
    .await;
    assert_eq!(status.code(), Some(2), "{out}");
    assert_eq!(field(&out, "messages"), n);
    assert!(
        out.contains("damaged bag:") && out.contains("at byte"),
        "{out}"
    );

    // Not a bag at all: a clear error, status 1, no panic.
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"this is not an mcap file at all").unwrap();
    let (status, out) = start_player(
        &[junk.to_str().unwrap(), "--wait-for-subscribers", "0"],
        domain,
    )
    .finish(60)
    .await;
    assert_eq!(status.code(), Some(1), "{out}");
    assert!(
        out.contains("bag_player: error:") && out.contains("bad magic"),
        "{out}"
    );
    let (status, out) = start_player(&[dir.path().join("missing").to_str().unwrap()], domain)
        .finish(60)
        .await;
    assert_eq!(status.code(), Some(1), "{out}");
    assert!(out.contains("no such bag"), "{out}");
}

#[tokio::test]
#[ignore = "starts DDS participants; run inside netns-run"]
async fn ros_args_remap_params_and_loops() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("b");
    write_bag(&bag, 4, 512 * 1024);
    let domain = 76;
    let (args, _) = RosArgs::parse(["peer"]).unwrap();
    let node = RosNode::builder("remap_peer")
        .args(args)
        .env(env_for(domain))
        .handle_signals(false)
        .build()
        .unwrap();
    let scenes = node
        .subscription::<SceneFrame>("/remapped/scene", qos::frame_data(100))
        .unwrap();
    let got = Arc::new(Mutex::new(Vec::new()));
    let sink = got.clone();
    tokio::spawn(async move {
        loop {
            let (s, _) = scenes.recv().await;
            sink.lock().unwrap().push(s.frame_index);
        }
    });
    // The remap moves the scene topic; start_offset (a parameter) skips the first two
    // keyframes (1.0 s); --loops 2 plays the rest twice; the odometry topic is filtered out.
    let player = start_player(
        &[
            bag.to_str().unwrap(),
            "--rate",
            "10",
            "--loops",
            "2",
            "--exclude",
            ODOM,
            "--wait-for-subscribers",
            "30",
            "--ros-args",
            "-r",
            "/agent_driver/scene:=/remapped/scene",
            "-p",
            "start_offset:=1.0",
        ],
        domain,
    );
    let (status, out) = player.finish(120).await;
    assert!(status.success(), "{out}");
    assert_eq!(field(&out, "loops"), 2);
    assert_eq!(field(&out, "messages"), 6);
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(*got.lock().unwrap(), [2, 3, 4, 2, 3, 4]);
}
