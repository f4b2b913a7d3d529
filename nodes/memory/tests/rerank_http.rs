//! Stage two through the real LLM client over HTTP on 127.0.0.1, against the scripted
//! OpenAI-compatible server (test fixture): the pick is used when valid, and every kind
//! of failure falls back to the stage-one best and says so.

use std::time::Duration;

use agent_driver_interfaces::agent_driver_msgs::srv::QueryMemoryRequest;
use agent_driver_llm::{LlmClient, LlmConfig, ServerFlavor};
use agent_driver_memory::rerank::RERANK_MARKER;
use agent_driver_memory::*;
use agent_driver_scripted_llm::{Match, Reply, ReplyBody, Rule, Script, ScriptedServer};

fn client(base_url: String) -> LlmClient {
    LlmClient::new(LlmConfig {
        base_url,
        model: "scripted".into(),
        flavor: ServerFlavor::Openai,
        request_timeout_s: 0.5,
        deadline_s: 2.0,
        max_retries: 0,
        ..LlmConfig::default()
    })
    .unwrap()
}

fn record(ego0: f64, text: &str) -> ExperienceRecord {
    let mut ego = vec![0.0; 9];
    ego[0] = ego0;
    ExperienceRecord {
        key: ExperienceKey {
            ego,
            goal: vec![0.0, 0.0, 1.0],
            history: vec![0.0; 10],
        },
        description: text.into(),
        driving_plan: format!("PLAN {text}"),
        trajectory: (1..=6)
            .map(|i| Waypoint {
                x: ego0,
                y: i as f64,
                z: 0.0,
            })
            .collect(),
        source_bag: "train.mcap".into(),
        source_stamp_ns: 42,
    }
}

/// A memory of three experiences at ego[0] = 0, 1, 2 (stage-one order for a query at 0)
/// and one far away, answering through `llm`.
fn memory(dir: &std::path::Path, llm: Option<LlmClient>) -> Memory {
    std::fs::write(
        dir.join("rules.yaml"),
        "sets:\n  default:\n    title: Traffic rules\n    rules: [Keep a safe gap.]\n",
    )
    .unwrap();
    let store = ExperienceStore::open(
        &dir.join("m.sqlite"),
        OpenOptions {
            create_if_missing: true,
            ..OpenOptions::default()
        },
    )
    .unwrap();
    store
        .insert_many(&[
            record(0.0, "nearest"),
            record(1.0, "second"),
            record(2.0, "third"),
            record(50.0, "far"),
        ])
        .unwrap();
    let cfg = MemoryConfig {
        rerank_deadline: Duration::from_secs(2),
        ..MemoryConfig::default()
    };
    let reranker = llm.map(|c| Box::new(c) as Box<dyn Reranker>);
    Memory::new(Commonsense::load_dir(dir).unwrap(), store, reranker, cfg).unwrap()
}

fn query() -> QueryMemoryRequest {
    QueryMemoryRequest {
        context: "Ego at 0 m/s, a car 12 m ahead.".into(),
        ego_state: vec![0.0; 9],
        mission_goal: vec![0.0, 0.0, 1.0],
        history: vec![0.0; 10],
        top_k: 3,
        rerank: true,
        ..QueryMemoryRequest::default()
    }
}

async fn run_with(
    reply: Reply,
) -> (
    agent_driver_interfaces::agent_driver_msgs::srv::QueryMemoryResponse,
    ScriptedServer,
) {
    let server = ScriptedServer::start(Script::new(vec![
        Rule::new("rerank", reply).when(Match::marker(RERANK_MARKER))
    ]))
    .await
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mem = memory(dir.path(), Some(client(server.base_url())));
    let resp = mem.query(&query()).await;
    (resp, server)
}

fn descriptions(
    resp: &agent_driver_interfaces::agent_driver_msgs::srv::QueryMemoryResponse,
) -> Vec<String> {
    resp.candidates
        .iter()
        .map(|c| c.description.clone())
        .collect()
}

#[tokio::test]
async fn the_llm_can_pick_the_last_candidate() {
    let (resp, server) = run_with(Reply::text("3")).await;
    assert!(resp.ok, "{}", resp.error);
    assert_eq!(resp.path, PATH_RERANK);
    assert_eq!(resp.error, "");
    assert!(resp.has_experience);
    assert_eq!(resp.chosen.description, "third");
    assert_eq!(resp.chosen.driving_plan, "PLAN third");
    assert_eq!(resp.chosen.trajectory.len(), 6);
    assert_eq!(resp.chosen.trajectory[5].y, 6.0);
    assert_eq!(resp.chosen.trajectory[0].x, 2.0);
    // ego diff 2 -> distance 4
    assert!((resp.chosen.score - (-4.0f64).exp()).abs() < 1e-12);
    assert_eq!(descriptions(&resp), ["nearest", "second", "third"]);
    assert_eq!(
        resp.commonsense,
        "*****Traffic rules:*****\n- Keep a safe gap.\n"
    );
    // The LLM was shown the current scenario and all three candidates, numbered 1..3.
    let reqs = server.requests();
    assert_eq!(reqs.len(), 1);
    let user = reqs[0].last_user().unwrap();
    assert!(user.contains("Ego at 0 m/s, a car 12 m ahead."), "{user}");
    for (i, d) in ["nearest", "second", "third"].iter().enumerate() {
        assert!(
            user.contains(&format!("Past driving experience {}", i + 1)),
            "{user}"
        );
        assert!(user.contains(d), "{user}");
    }
    server.shutdown().await;
}

#[tokio::test]
async fn the_middle_pick_is_used() {
    let (resp, server) = run_with(Reply::text("Past driving experience 2")).await;
    assert_eq!(resp.path, PATH_RERANK);
    assert_eq!(resp.chosen.description, "second");
    server.shutdown().await;
}

#[tokio::test]
async fn out_of_range_answer_falls_back_to_stage_one_best() {
    let (resp, server) = run_with(Reply::text("4")).await;
    assert!(resp.ok);
    assert_eq!(resp.path, PATH_FALLBACK);
    assert_eq!(resp.chosen.description, "nearest");
    assert!(
        resp.error.contains("answer 4 is out of range 1..=3"),
        "{}",
        resp.error
    );
    assert_eq!(descriptions(&resp), ["nearest", "second", "third"]);
    server.shutdown().await;
}

#[tokio::test]
async fn wordy_answer_without_a_number_falls_back() {
    let (resp, server) = run_with(Reply::text("The second one, clearly.")).await;
    assert_eq!(resp.path, PATH_FALLBACK);
    assert_eq!(resp.chosen.description, "nearest");
    assert!(resp.error.contains("no candidate number"), "{}", resp.error);
    server.shutdown().await;
}

#[tokio::test]
async fn garbage_body_falls_back() {
    let (resp, server) = run_with(Reply::body(ReplyBody::Garbage { text: None })).await;
    assert!(resp.ok);
    assert_eq!(resp.path, PATH_FALLBACK);
    assert_eq!(resp.chosen.description, "nearest");
    assert!(
        resp.error.starts_with("LLM re-ranking failed (protocol)"),
        "{}",
        resp.error
    );
    server.shutdown().await;
}

#[tokio::test]
async fn slow_llm_times_out_and_falls_back() {
    let (resp, server) = run_with(Reply::text("2").after(Duration::from_secs(3))).await;
    assert!(resp.ok);
    assert_eq!(resp.path, PATH_FALLBACK);
    assert_eq!(resp.chosen.description, "nearest");
    assert!(
        resp.error.contains("(timeout)") || resp.error.contains("(deadline_exceeded)"),
        "{}",
        resp.error
    );
    server.shutdown().await;
}

#[tokio::test]
async fn unreachable_llm_falls_back() {
    // A port that was free a moment ago: nothing listens there.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let dir = tempfile::tempdir().unwrap();
    let mem = memory(
        dir.path(),
        Some(client(format!("http://127.0.0.1:{port}/v1"))),
    );
    let resp = mem.query(&query()).await;
    assert!(resp.ok);
    assert_eq!(resp.path, PATH_FALLBACK);
    assert_eq!(resp.chosen.description, "nearest");
    assert!(resp.error.contains("(connect)"), "{}", resp.error);
}

#[tokio::test]
async fn no_rerank_asked_means_stage_one_and_no_request() {
    let server = ScriptedServer::start(Script::new(vec![Rule::new("any", Reply::text("3"))]))
        .await
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mem = memory(dir.path(), Some(client(server.base_url())));
    let mut q = query();
    q.rerank = false;
    let resp = mem.query(&q).await;
    assert_eq!(resp.path, PATH_STAGE_ONE);
    assert_eq!(resp.chosen.description, "nearest");
    assert!(server.requests().is_empty());
    // K = 1: nothing to choose between, so no LLM call either.
    q.rerank = true;
    q.top_k = 1;
    let resp = mem.query(&q).await;
    assert_eq!(resp.path, PATH_STAGE_ONE);
    assert!(server.requests().is_empty());
    server.shutdown().await;
}

#[tokio::test]
async fn rerank_without_a_client_says_it_is_disabled() {
    let dir = tempfile::tempdir().unwrap();
    let mem = memory(dir.path(), None);
    let resp = mem.query(&query()).await;
    assert_eq!(resp.path, PATH_FALLBACK);
    assert!(resp.error.contains("rerank.enabled"), "{}", resp.error);
    assert_eq!(resp.chosen.description, "nearest");
}

#[tokio::test]
async fn bad_queries_fail_with_a_reason() {
    let dir = tempfile::tempdir().unwrap();
    let mem = memory(dir.path(), None);
    let mut q = query();
    q.history.truncate(4);
    let resp = mem.query(&q).await;
    assert!(!resp.ok);
    assert_eq!(
        resp.error,
        "invalid query: history has 4 values, expected 10"
    );
    let mut q = query();
    q.commonsense_sets = vec!["snow".into()];
    let resp = mem.query(&q).await;
    assert!(!resp.ok);
    assert!(
        resp.error.starts_with("unknown commonsense set `snow`"),
        "{}",
        resp.error
    );
    let mut q = query();
    q.top_k = 1000;
    assert!(mem.query(&q).await.error.contains("search.max_top_k"));
}

#[tokio::test]
async fn added_experience_is_returned_by_the_next_query() {
    use agent_driver_interfaces::agent_driver_msgs::srv::AddExperienceRequest;
    use agent_driver_interfaces::builtin_interfaces::msg::Time;
    use agent_driver_interfaces::geometry_msgs::msg::Point;
    let dir = tempfile::tempdir().unwrap();
    let mem = memory(dir.path(), None);
    let mut ego = vec![0.0; 9];
    ego[3] = 0.25;
    let add = AddExperienceRequest {
        ego_state: ego.clone(),
        mission_goal: vec![0.0, 0.0, 1.0],
        history: vec![0.0; 10],
        description: "added online".into(),
        driving_plan: "STOP".into(),
        trajectory: (0..6)
            .map(|i| Point {
                x: 0.0,
                y: i as f64 * 0.1,
                z: 0.0,
            })
            .collect(),
        source_bag: "live".into(),
        source_stamp: Time {
            sec: 12,
            nanosec: 5,
        },
        request_token: "live:12.000000005".into(),
    };
    let resp = mem.add(&add);
    assert!(resp.ok, "{}", resp.error);
    assert_eq!(resp.id, 5);
    // The same request again (a re-delivery or a retry): the original reply, no record.
    assert_eq!(mem.add(&add), resp);
    assert_eq!(mem.store().len(), 5);
    // The token with other contents: refused, naming the stored record.
    let mut reused = add.clone();
    reused.driving_plan = "MOVE FORWARD".into();
    let r = mem.add(&reused);
    assert!(!r.ok);
    assert!(
        r.error
            .contains("request_token `live:12.000000005` is already stored as experience id 5"),
        "{}",
        r.error
    );
    let mut q = query();
    q.ego_state = ego;
    q.rerank = false;
    let out = mem.query(&q).await;
    assert_eq!(out.chosen.id, 5);
    assert_eq!(out.chosen.description, "added online");
    assert_eq!(out.chosen.score, 1.0);
    assert_eq!(
        out.chosen.source_stamp,
        Time {
            sec: 12,
            nanosec: 5
        }
    );
    // A bad record is refused with the reason, and nothing is stored.
    let mut bad = add.clone();
    bad.trajectory.truncate(2);
    let r = mem.add(&bad);
    assert!(!r.ok);
    assert_eq!(
        r.error,
        "invalid experience record: trajectory has 2 values, expected 6"
    );
    assert_eq!(mem.store().len(), 5);
}
