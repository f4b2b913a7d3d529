//! Durability of `AddExperience`: the service is SIGKILLed in the middle of a stream of
//! inserts, restarted, and every acknowledged record must be there — in the file and in
//! the answers of the restarted service. And exactly once: 4 clients with 4 calls in
//! flight each stream tokened inserts through 5 SIGKILLs and restarts, retrying what was
//! not answered with the same token; every experience ends up stored once, under the
//! id every one of its acknowledgements named (docs/memory.md, "Exactly once").
//!
//! Starts DDS participants, so it is ignored by a plain `cargo test`; run it inside a
//! private network namespace:
//! `../shared/tools/netns-run cargo test -p agent_driver_memory_service --test durability -- --ignored`

use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

use agent_driver_interfaces::agent_driver_msgs::srv::{
    AddExperience, AddExperienceRequest, QueryMemory, QueryMemoryRequest,
};
use agent_driver_interfaces::builtin_interfaces::msg::Time;
use agent_driver_interfaces::geometry_msgs::msg::Point;
use agent_driver_memory::{ExperienceKey, ExperienceStore, OpenOptions, SearchConfig};
use agent_driver_runtime::{RosArgs, RosEnv, RosNode};
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::{Child, Command};

const DOMAIN: u16 = 57;
const KILL_AFTER_ACKS: usize = 25;

fn env() -> RosEnv {
    env_on(DOMAIN)
}

/// The test's ROS environment on `domain` (each test that starts the service has its own,
/// as the tests of this file run at once).
fn env_on(domain: u16) -> RosEnv {
    RosEnv::from_lookup(|k| match k {
        "ROS_DOMAIN_ID" => Some(domain.to_string()),
        "ROS_AUTOMATIC_DISCOVERY_RANGE" => Some("LOCALHOST".into()),
        _ => None,
    })
    .unwrap()
}

fn commonsense_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../params/commonsense")
}

/// Starts the service binary and waits for its readiness line.
async fn start_service(store: &Path) -> Child {
    start_service_logging(store, Stdio::inherit(), DOMAIN).await
}

/// [`start_service`] on `domain` with the service's stderr (its log) sent to `stderr`.
async fn start_service_logging(store: &Path, stderr: Stdio, domain: u16) -> Child {
    let mut child = Command::new(env!("CARGO_BIN_EXE_memory_service"))
        .args([
            "--ros-args".to_string(),
            "-p".into(),
            format!("store_path:={}", store.display()),
            "-p".into(),
            "create_if_missing:=true".into(),
            "-p".into(),
            format!("commonsense.dir:={}", commonsense_dir().display()),
        ])
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .stdout(Stdio::piped())
        .stderr(stderr)
        .kill_on_drop(true)
        .spawn()
        .expect("memory_service starts");
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let ready = tokio::time::timeout(Duration::from_secs(30), async {
        while let Ok(Some(line)) = lines.next_line().await {
            if line.contains("memory_service ready") {
                return true;
            }
        }
        false
    })
    .await;
    assert_eq!(ready, Ok(true), "memory_service did not become ready");
    child
}

fn key(i: usize) -> ExperienceKey {
    let mut ego = vec![0.0; 9];
    ego[0] = i as f64;
    ExperienceKey {
        ego,
        goal: vec![0.0, 0.0, 1.0],
        history: vec![0.0; 10],
    }
}

fn add_request(i: usize) -> AddExperienceRequest {
    let k = key(i);
    AddExperienceRequest {
        ego_state: k.ego,
        mission_goal: k.goal,
        history: k.history,
        description: format!("experience {i}"),
        driving_plan: "MOVE FORWARD".into(),
        trajectory: (1..=6)
            .map(|t| Point {
                x: 0.0,
                y: t as f64,
                z: 0.0,
            })
            .collect(),
        source_bag: "durability".into(),
        source_stamp: Time {
            sec: i as i32,
            nanosec: 0,
        },
        request_token: String::new(),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "starts DDS: run under netns-run with --ignored"]
async fn acknowledged_experiences_survive_sigkill() {
    let dir = tempfile::tempdir().unwrap();
    let store_path = dir.path().join("experience.sqlite");
    let mut service = start_service(&store_path).await;

    let node = RosNode::builder("durability_client")
        .args(RosArgs::parse(["durability"]).unwrap().0)
        .env(env())
        .handle_signals(false)
        .build()
        .unwrap();
    let add = node
        .service_client::<AddExperience>("/agent_driver/memory/add_experience")
        .unwrap();
    add.wait_for_service(Duration::from_secs(20)).await.unwrap();

    // Stream inserts; after KILL_AFTER_ACKS acknowledgements a SIGKILL is sent while the
    // stream goes on, so it lands between or during requests.
    let mut acked: Vec<(u64, usize)> = Vec::new();
    let mut kill_sent = false;
    let mut killer = None;
    for i in 0..10_000 {
        match add.call(add_request(i), Duration::from_secs(2)).await {
            Ok(resp) => {
                assert!(resp.ok, "insert {i} refused: {}", resp.error);
                acked.push((resp.id, i));
            }
            Err(_) if kill_sent => break,
            Err(e) => panic!("insert {i} failed before the kill: {e}"),
        }
        if acked.len() == KILL_AFTER_ACKS && !kill_sent {
            let pid = service.id().unwrap() as i32;
            kill_sent = true;
            killer = Some(tokio::spawn(async move {
                tokio::time::sleep(Duration::from_millis(15)).await;
                // kill(1), so the Child handle stays here to be waited on.
                std::process::Command::new("kill")
                    .args(["-KILL", &pid.to_string()])
                    .status()
                    .unwrap();
            }));
        }
    }
    killer.unwrap().await.unwrap();
    let status = service.wait().await.unwrap();
    assert_eq!(status.signal(), Some(9), "the service died of SIGKILL");
    assert!(acked.len() >= KILL_AFTER_ACKS, "acked {}", acked.len());
    eprintln!("{} inserts acknowledged before the kill", acked.len());

    // Every acknowledged record is in the file, under the id it was acknowledged with.
    {
        let store = ExperienceStore::open(&store_path, OpenOptions::default()).unwrap();
        assert!(
            store.len() >= acked.len() && store.len() <= acked.len() + 1,
            "{} stored, {} acked (at most one unacknowledged insert may have committed)",
            store.len(),
            acked.len()
        );
        for &(id, i) in &acked {
            let hit = &store.search(&key(i), 1, &SearchConfig::default()).unwrap()[0];
            assert_eq!(hit.hit.id as u64, id);
            assert_eq!(hit.hit.distance, 0.0);
            assert_eq!(hit.payload.description, format!("experience {i}"));
        }
    }

    // The restarted service loads them and answers with them.
    let mut service = start_service(&store_path).await;
    let query = node
        .service_client::<QueryMemory>("/agent_driver/memory/query")
        .unwrap();
    query
        .wait_for_service(Duration::from_secs(20))
        .await
        .unwrap();
    for &(id, i) in [acked[0], acked[acked.len() / 2], *acked.last().unwrap()].iter() {
        let k = key(i);
        let resp = query
            .call(
                QueryMemoryRequest {
                    ego_state: k.ego,
                    mission_goal: k.goal,
                    history: k.history,
                    top_k: 1,
                    ..QueryMemoryRequest::default()
                },
                Duration::from_secs(5),
            )
            .await
            .unwrap();
        assert!(resp.ok, "{}", resp.error);
        assert_eq!(resp.path, "stage_one");
        assert_eq!(resp.chosen.id, id);
        assert_eq!(resp.chosen.description, format!("experience {i}"));
        assert_eq!(resp.chosen.score, 1.0);
        assert!(resp.commonsense.contains("Traffic rules"));
    }
    // An insert to the restarted service is visible to the very next query.
    let resp = add
        .call(add_request(100_000), Duration::from_secs(5))
        .await
        .unwrap();
    assert!(resp.ok, "{}", resp.error);
    let k = key(100_000);
    let out = query
        .call(
            QueryMemoryRequest {
                ego_state: k.ego,
                mission_goal: k.goal,
                history: k.history,
                top_k: 1,
                ..QueryMemoryRequest::default()
            },
            Duration::from_secs(5),
        )
        .await
        .unwrap();
    assert_eq!(out.chosen.id, resp.id);
    service.start_kill().unwrap();
    let _ = service.wait().await;
}

/// Runs the service with extra `-p` arguments and returns (exit code, stderr).
async fn run_to_failure(params: &[String]) -> (Option<i32>, String) {
    let mut args = vec!["--ros-args".to_string()];
    for p in params {
        args.push("-p".into());
        args.push(p.clone());
    }
    let out = tokio::time::timeout(
        Duration::from_secs(30),
        Command::new(env!("CARGO_BIN_EXE_memory_service"))
            .args(args)
            .env("ROS_DOMAIN_ID", (DOMAIN + 1).to_string())
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            .kill_on_drop(true)
            .output(),
    )
    .await
    .expect("memory_service exits on bad configuration")
    .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[tokio::test]
#[ignore = "starts DDS: run under netns-run with --ignored"]
async fn bad_store_or_rules_stop_start_up_with_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let cs = format!("commonsense.dir:={}", commonsense_dir().display());

    let missing = dir.path().join("missing.sqlite");
    let (code, err) =
        run_to_failure(&[format!("store_path:={}", missing.display()), cs.clone()]).await;
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("missing.sqlite does not exist"), "{err}");
    assert!(!missing.exists());

    let corrupt = dir.path().join("corrupt.sqlite");
    std::fs::write(
        &corrupt,
        b"this is not a database at all, just text ".repeat(200),
    )
    .unwrap();
    let (code, err) =
        run_to_failure(&[format!("store_path:={}", corrupt.display()), cs.clone()]).await;
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("corrupt.sqlite is corrupt"), "{err}");

    let rules = dir.path().join("rules");
    std::fs::create_dir(&rules).unwrap();
    std::fs::write(
        rules.join("broken.yaml"),
        "sets:\n  default:\n    title: T\n    rules:\n      - fine\n      - ''\n",
    )
    .unwrap();
    let (code, err) = run_to_failure(&[
        format!("store_path:={}", dir.path().join("new.sqlite").display()),
        "create_if_missing:=true".into(),
        format!("commonsense.dir:={}", rules.display()),
    ])
    .await;
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("broken.yaml (line 6)"), "{err}");

    let (code, err) = run_to_failure(&[
        format!("store_path:={}", dir.path().join("new2.sqlite").display()),
        "create_if_missing:=true".into(),
        cs,
        "commonsense.sets:=[default, snow]".into(),
    ])
    .await;
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("unknown commonsense set `snow`"), "{err}");
}

/// Clients, lanes (calls in flight) per client, experiences per client.
const CLIENTS: usize = 4;
const LANES: usize = 4;
const PER_CLIENT: usize = 80;
/// SIGKILLs, each after this many more acknowledgements.
const KILLS: usize = 5;
const ACKS_PER_KILL: usize = 40;
/// Domain of the streaming test (DOMAIN + 1 is the start-up failure test's).
const STREAM_DOMAIN: u16 = DOMAIN + 2;

/// What the clients saw, shared by their lanes.
#[derive(Default)]
struct Streams {
    /// Experiences not sent yet or to be sent again, per client (index into its tokens).
    todo: Vec<std::collections::VecDeque<usize>>,
    /// Acknowledged token -> every id it was acknowledged with.
    acked: std::collections::BTreeMap<String, Vec<u64>>,
    /// Token -> how many times a client sent it.
    sends: std::collections::BTreeMap<String, usize>,
    /// Acknowledgements so far (repeats included).
    acks: usize,
}

fn stream_request(client: usize, k: usize) -> (String, AddExperienceRequest) {
    let token = format!("durability:c{client}:k{k}");
    let i = client * 10_000 + k;
    let mut req = add_request(i);
    req.description = token.clone();
    req.request_token = token.clone();
    (token, req)
}

/// One lane: sends its client's next experience, waits for the answer, and puts the
/// experience back to be sent again (same token) when no answer came.
async fn lane(
    client: usize,
    add: std::sync::Arc<agent_driver_runtime::RosServiceClient<AddExperience>>,
    streams: std::sync::Arc<std::sync::Mutex<Streams>>,
) {
    loop {
        let Some(k) = streams.lock().unwrap().todo[client].pop_front() else {
            return;
        };
        let (token, req) = stream_request(client, k);
        *streams
            .lock()
            .unwrap()
            .sends
            .entry(token.clone())
            .or_default() += 1;
        match add.call(req, Duration::from_secs(3)).await {
            Ok(resp) => {
                assert!(resp.ok, "insert {token} refused: {}", resp.error);
                let mut s = streams.lock().unwrap();
                s.acked.entry(token).or_default().push(resp.id);
                s.acks += 1;
            }
            // Killed (or restarting) service: an application retry, with the same token.
            Err(_) => streams.lock().unwrap().todo[client].push_back(k),
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
#[ignore = "starts DDS: run under netns-run with --ignored"]
async fn concurrent_streams_through_repeated_sigkill_store_each_request_once() {
    let dir = tempfile::tempdir().unwrap();
    let store_path = dir.path().join("experience.sqlite");
    // DURABILITY_LOG=/some/prefix keeps each service generation's log as prefix.<n>.
    let log_path = std::env::var("DURABILITY_LOG").ok();
    let log = |gen: usize| match &log_path {
        Some(p) => Stdio::from(std::fs::File::create(format!("{p}.{gen}")).unwrap()),
        None => Stdio::null(),
    };
    let mut service = start_service_logging(&store_path, log(0), STREAM_DOMAIN).await;
    let streams = std::sync::Arc::new(std::sync::Mutex::new(Streams {
        todo: (0..CLIENTS).map(|_| (0..PER_CLIENT).collect()).collect(),
        ..Streams::default()
    }));
    let mut nodes = Vec::new();
    let mut adds = Vec::new();
    for c in 0..CLIENTS {
        let node = RosNode::builder(&format!("durability_stream_{c}"))
            .args(RosArgs::parse(["durability"]).unwrap().0)
            .env(env_on(STREAM_DOMAIN))
            .handle_signals(false)
            .build()
            .unwrap();
        for _ in 0..LANES {
            let add = std::sync::Arc::new(
                node.service_client::<AddExperience>("/agent_driver/memory/add_experience")
                    .unwrap(),
            );
            add.wait_for_service(Duration::from_secs(20)).await.unwrap();
            adds.push((c, add));
        }
        nodes.push(node);
    }
    // All lanes start together, so each kill lands with 16 calls in flight.
    let lanes: Vec<_> = adds
        .into_iter()
        .map(|(c, add)| tokio::spawn(lane(c, add, streams.clone())))
        .collect();
    for kill in 1..=KILLS {
        let target = streams.lock().unwrap().acks + ACKS_PER_KILL;
        loop {
            let (acks, left) = {
                let s = streams.lock().unwrap();
                (s.acks, s.todo.iter().map(|t| t.len()).sum::<usize>())
            };
            if acks >= target {
                break;
            }
            assert!(
                left > 0,
                "the streams ran out before kill {kill} (raise PER_CLIENT)"
            );
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        // Vary where in the stream the kill lands.
        tokio::time::sleep(Duration::from_millis(7 * kill as u64)).await;
        service.start_kill().unwrap();
        let status = service.wait().await.unwrap();
        assert_eq!(status.signal(), Some(9), "the service died of SIGKILL");
        service = start_service_logging(&store_path, log(kill), STREAM_DOMAIN).await;
    }
    for l in lanes {
        tokio::time::timeout(Duration::from_secs(120), l)
            .await
            .expect("the streams finish")
            .unwrap();
    }
    service.start_kill().unwrap();
    let _ = service.wait().await;

    let s = streams.lock().unwrap();
    let store = ExperienceStore::open(&store_path, OpenOptions::default()).unwrap();
    let mut rows: std::collections::BTreeMap<String, Vec<i64>> = Default::default();
    for c in 0..CLIENTS {
        for k in 0..PER_CLIENT {
            let (token, _) = stream_request(c, k);
            let key = key(c * 10_000 + k);
            let hits = store.search(&key, 8, &SearchConfig::default()).unwrap();
            for h in hits.iter().filter(|h| h.hit.distance == 0.0) {
                assert_eq!(h.payload.description, token);
                rows.entry(token.clone()).or_default().push(h.hit.id);
            }
        }
    }
    let mut duplicated = Vec::new();
    let mut lost = Vec::new();
    for (token, ids) in &s.acked {
        match rows.get(token) {
            None => lost.push(token.clone()),
            Some(r) if r.len() > 1 => duplicated.push(format!(
                "{token}: stored as {r:?}, acknowledged as {ids:?}, sent {} times",
                s.sends[token]
            )),
            Some(r) => assert!(
                ids.iter().all(|&id| id == r[0] as u64),
                "{token}: stored as {r:?} but acknowledged as {ids:?}"
            ),
        }
    }
    eprintln!(
        "{} tokens acknowledged ({} acks), {} sends, {} records, {} duplicated, {} lost",
        s.acked.len(),
        s.acks,
        s.sends.values().sum::<usize>(),
        store.len(),
        duplicated.len(),
        lost.len()
    );
    for d in &duplicated {
        eprintln!("DUP {d}");
    }
    assert_eq!(
        s.acked.len(),
        CLIENTS * PER_CLIENT,
        "every experience was acknowledged"
    );
    assert!(lost.is_empty(), "lost: {lost:?}");
    assert!(duplicated.is_empty(), "duplicated: {duplicated:#?}");
    drop(nodes);
}
