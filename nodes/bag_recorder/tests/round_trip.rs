//! Record -> play -> record: a bag written with `BagWriter` (several types, big
//! OccupancyForecast grids, latched and best-effort topics) is played by the real
//! `bag_player` binary and recorded by the real `bag_recorder` binary; every payload must
//! come back byte for byte, in order, with the recorded QoS kinds. A second test SIGKILLs
//! the recorder after the playback and reads the unfinished bag.
//!
//! Starts DDS participants, so ignored by a plain `cargo test`; run inside a private
//! network namespace:
//! `../shared/tools/netns-run cargo test -p agent_driver_bag_player -p agent_driver_bag_recorder -- --ignored`
//! (both packages, so both binaries are built).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{ExitStatus, Stdio};
use std::time::Duration;

use agent_driver_bag::{
    BagReader, BagWriter, DamageKind, Durability, Qos, Reliability, WriterOptions,
};
use agent_driver_interfaces::agent_driver_msgs::msg::{MissionGoal, OccupancyForecast, SceneFrame};
use agent_driver_interfaces::autoware_perception_msgs::msg::DetectedObjects;
use agent_driver_interfaces::builtin_interfaces::msg::Time;
use agent_driver_interfaces::nav_msgs::msg::{OccupancyGrid, Odometry};
use agent_driver_interfaces::sample::Sample;
use agent_driver_interfaces::std_msgs::msg::{Header, String as StringMsg};
use tokio::io::{AsyncBufReadExt, AsyncRead, BufReader};
use tokio::process::{Child, Command};
use tokio::sync::mpsc;

const FRAMES: u64 = 6;
const T0: u64 = 1_700_000_000_000_000_000;

fn player_exe() -> PathBuf {
    let p = Path::new(env!("CARGO_BIN_EXE_bag_recorder")).with_file_name("bag_player");
    assert!(
        p.is_file(),
        "{} is missing: build it with `cargo build -p agent_driver_bag_player` (or test both packages)",
        p.display()
    );
    p
}

fn stamp(ns: u64) -> Time {
    Time {
        sec: (ns / 1_000_000_000) as i32,
        nanosec: (ns % 1_000_000_000) as u32,
    }
}

fn forecast(k: u64, t: u64) -> OccupancyForecast {
    let header = Header {
        stamp: stamp(t),
        frame_id: "base_link".into(),
    };
    let frames = (0..5)
        .map(|f| {
            let mut g = OccupancyGrid {
                header: header.clone(),
                ..OccupancyGrid::default()
            };
            g.info.width = 200;
            g.info.height = 200;
            g.info.resolution = 0.5;
            g.info.origin.position.x = -50.0;
            g.info.origin.position.y = -50.0;
            g.info.origin.orientation.w = 1.0;
            g.data = (0..40_000u64)
                .map(|i| match (i * 7 + k * 13 + f * 3) % 11 {
                    0 => -1,
                    v => (v * 9) as i8,
                })
                .collect();
            g
        })
        .collect();
    OccupancyForecast {
        header,
        frame_times: vec![0.0, 0.5, 1.0, 1.5, 2.0],
        frames,
    }
}

/// Writes the source bag; returns topic -> payloads in order.
fn write_source(dir: &Path) -> BTreeMap<String, Vec<Vec<u8>>> {
    let mut w = BagWriter::create(dir, WriterOptions::default()).unwrap();
    let odom = w
        .add_typed_topic::<Odometry>("/localization/kinematic_state", &[Qos::reliable(10)])
        .unwrap();
    let goal = w
        .add_typed_topic::<MissionGoal>("/planning/mission_goal", &[Qos::transient_local(1)])
        .unwrap();
    let det = w
        .add_typed_topic::<DetectedObjects>(
            "/perception/object_recognition/detection/objects",
            &[Qos::reliable(10)],
        )
        .unwrap();
    let occ = w
        .add_typed_topic::<OccupancyForecast>(
            "/perception/occupancy/forecast",
            &[Qos::reliable(10)],
        )
        .unwrap();
    let note = w
        .add_typed_topic::<StringMsg>("/test/note", &[Qos::best_effort(50)])
        .unwrap();
    let scene = w
        .add_typed_topic::<SceneFrame>("/agent_driver/scene", &[Qos::reliable(10)])
        .unwrap();
    for k in 0..FRAMES {
        let t = T0 + k * 500_000_000;
        let mut o = Odometry::sample(k as u32);
        o.header.stamp = stamp(t);
        w.write_message(odom, t, t, &o).unwrap();
        if k == 0 {
            w.write_message(goal, t, t, &MissionGoal::sample(1))
                .unwrap();
        }
        w.write_message(det, t, t, &DetectedObjects::sample(k as u32 + 2))
            .unwrap();
        w.write_message(occ, t, t, &forecast(k, t)).unwrap();
        w.write_message(
            note,
            t,
            t,
            &StringMsg {
                data: format!("note {k} ünïcode"),
            },
        )
        .unwrap();
        let s = SceneFrame {
            header: Header {
                stamp: stamp(t),
                frame_id: "map".into(),
            },
            scene_token: "scene-a".into(),
            frame_token: format!("f{k}"),
            frame_index: k as u32,
        };
        w.write_message(scene, t, t, &s).unwrap();
    }
    w.finish().unwrap();
    by_topic(&BagReader::open_strict(dir).unwrap())
}

fn by_topic(r: &BagReader) -> BTreeMap<String, Vec<Vec<u8>>> {
    let mut out: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
    for m in r.messages() {
        out.entry(m.topic.to_string())
            .or_default()
            .push(m.data.clone());
    }
    out
}

fn dds_env(cmd: &mut Command, domain: u16) {
    cmd.env("ROS_DOMAIN_ID", domain.to_string())
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .kill_on_drop(true);
}

/// Forwards a child's output lines (tagged) to a channel, and echoes them for failures.
fn lines(
    tag: &'static str,
    out: impl AsyncRead + Unpin + Send + 'static,
    tx: mpsc::UnboundedSender<String>,
) {
    tokio::spawn(async move {
        let mut l = BufReader::new(out).lines();
        while let Ok(Some(line)) = l.next_line().await {
            eprintln!("[{tag}] {line}");
            let _ = tx.send(line);
        }
    });
}

fn spawn(
    tag: &'static str,
    exe: &Path,
    args: &[String],
    domain: u16,
) -> (Child, mpsc::UnboundedReceiver<String>) {
    let mut cmd = Command::new(exe);
    cmd.args(args);
    dds_env(&mut cmd, domain);
    let mut child = cmd
        .spawn()
        .unwrap_or_else(|e| panic!("{} starts: {e}", exe.display()));
    let (tx, rx) = mpsc::unbounded_channel();
    lines(tag, child.stdout.take().unwrap(), tx.clone());
    lines(tag, child.stderr.take().unwrap(), tx);
    (child, rx)
}

async fn wait_line(rx: &mut mpsc::UnboundedReceiver<String>, needle: &str, secs: u64) -> String {
    let found = tokio::time::timeout(Duration::from_secs(secs), async {
        while let Some(l) = rx.recv().await {
            if l.contains(needle) {
                return Some(l);
            }
        }
        None
    })
    .await;
    match found {
        Ok(Some(l)) => l,
        _ => panic!("no line containing {needle:?} within {secs} s"),
    }
}

async fn exit(child: &mut Child, secs: u64) -> ExitStatus {
    tokio::time::timeout(Duration::from_secs(secs), child.wait())
        .await
        .expect("process exits in time")
        .unwrap()
}

fn topics_arg(src: &BTreeMap<String, Vec<Vec<u8>>>) -> String {
    src.keys().cloned().collect::<Vec<_>>().join(",")
}

#[tokio::test]
#[ignore = "starts DDS participants; run inside netns-run"]
async fn record_play_record_preserves_every_byte() {
    let dir = tempfile::tempdir().unwrap();
    let src_dir = dir.path().join("source");
    let src = write_source(&src_dir);
    let total: usize = src.values().map(Vec::len).sum();
    assert!(src["/perception/occupancy/forecast"][0].len() > 200_000);
    let out = dir.path().join("recorded");
    let domain = 71;

    let (mut rec, mut rec_out) = spawn(
        "recorder",
        Path::new(env!("CARGO_BIN_EXE_bag_recorder")),
        &[
            "-o".into(),
            out.display().to_string(),
            "--topics".into(),
            topics_arg(&src),
            "--stop-after-messages".into(),
            total.to_string(),
        ],
        domain,
    );
    wait_line(&mut rec_out, "recording to", 30).await;
    let (mut player, mut play_out) = spawn(
        "player",
        &player_exe(),
        &[
            src_dir.display().to_string(),
            "--rate".into(),
            "4".into(),
            "--wait-for-subscribers".into(),
            "30".into(),
        ],
        domain,
    );
    let ready = wait_line(&mut play_out, "bag_player: ", 40).await;
    assert!(
        ready.contains("subscribers ready"),
        "player did not see the recorder: {ready}"
    );
    let summary = wait_line(&mut play_out, "bag_player summary", 60).await;
    assert!(
        summary.contains(&format!("keyframes={FRAMES} ")),
        "{summary}"
    );
    assert!(summary.contains(&format!("messages={total} ")), "{summary}");
    assert!(summary.contains("publish_errors=0"), "{summary}");
    assert!(exit(&mut player, 30).await.success());
    let done = wait_line(&mut rec_out, "bag_recorder: finished", 30).await;
    assert!(done.contains(&format!("{total} messages")), "{done}");
    assert!(exit(&mut rec, 30).await.success());

    let got = BagReader::open_strict(&out).unwrap();
    let got_map = by_topic(&got);
    assert_eq!(
        got_map.keys().collect::<Vec<_>>(),
        src.keys().collect::<Vec<_>>()
    );
    for (topic, payloads) in &src {
        let back = &got_map[topic];
        assert_eq!(back.len(), payloads.len(), "{topic}: message count");
        for (i, (a, b)) in payloads.iter().zip(back).enumerate() {
            assert!(
                a == b,
                "{topic} message {i}: {} bytes sent, {} recorded, differ",
                a.len(),
                b.len()
            );
        }
    }
    // The recorder saw the offers the player made from the source bag's QoS.
    let goal = got.topic("/planning/mission_goal").unwrap();
    assert_eq!(goal.offered_qos[0].durability, Durability::TransientLocal);
    assert_eq!(goal.type_name, "agent_driver_msgs/msg/MissionGoal");
    let note = got.topic("/test/note").unwrap();
    assert_eq!(note.offered_qos[0].reliability, Reliability::BestEffort);
    let odom = got.topic("/localization/kinematic_state").unwrap();
    assert_eq!(odom.offered_qos[0].reliability, Reliability::Reliable);
    assert_eq!(odom.offered_qos[0].durability, Durability::Volatile);
    // Log time = receive time, which is now-ish, not the source's 2023 stamps.
    assert!(got.start_time().unwrap() > T0 + 3_600 * 1_000_000_000);
    assert_eq!(
        got.topic("/perception/occupancy/forecast")
            .unwrap()
            .definition,
        agent_driver_interfaces::definition_of("agent_driver_msgs/msg/OccupancyForecast").unwrap()
    );
}

#[tokio::test]
#[ignore = "starts DDS participants; run inside netns-run"]
async fn recorder_killed_with_sigkill_leaves_a_readable_bag() {
    let dir = tempfile::tempdir().unwrap();
    let src_dir = dir.path().join("source");
    let src = write_source(&src_dir);
    let total: usize = src.values().map(Vec::len).sum();
    let out = dir.path().join("killed");
    let domain = 72;
    let (mut rec, mut rec_out) = spawn(
        "recorder",
        Path::new(env!("CARGO_BIN_EXE_bag_recorder")),
        &[
            "-o".into(),
            out.display().to_string(),
            "--all".into(),
            "--flush-interval".into(),
            "0.1".into(),
        ],
        domain,
    );
    wait_line(&mut rec_out, "recording to", 30).await;
    let (mut player, mut play_out) = spawn(
        "player",
        &player_exe(),
        &[
            src_dir.display().to_string(),
            "--rate".into(),
            "4".into(),
            "--wait-for-subscribers".into(),
            "30".into(),
        ],
        domain,
    );
    let summary = wait_line(&mut play_out, "bag_player summary", 90).await;
    assert!(summary.contains(&format!("messages={total} ")), "{summary}");
    assert!(exit(&mut player, 30).await.success());
    // The player waited for acknowledgements, so everything has arrived; let one more
    // flush interval pass, then kill without any chance to finish the bag.
    tokio::time::sleep(Duration::from_millis(600)).await;
    rec.start_kill().unwrap();
    let status = exit(&mut rec, 10).await;
    assert!(!status.success());
    assert!(
        !out.join("metadata.yaml").exists(),
        "a killed recorder wrote no metadata.yaml"
    );

    let got = BagReader::open(&out).unwrap();
    assert!(!got.damage().is_empty());
    assert!(
        got.damage()
            .iter()
            .all(|d| d.kind == DamageKind::MissingFooter),
        "only the missing summary: {:?}",
        got.damage()
    );
    let got_map = by_topic(&got);
    for (topic, payloads) in &src {
        assert_eq!(
            got_map.get(topic),
            Some(payloads),
            "{topic} survived the kill intact"
        );
    }
    // --all also recorded the player's /clock, a type we know.
    assert!(got.topic("/clock").is_some());
}
