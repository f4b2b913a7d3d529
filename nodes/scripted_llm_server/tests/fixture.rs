//! The fixture itself: rule matching, reply sequences, recording, and the binary with a
//! YAML script (the way Python and end-to-end tests use it).

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use agent_driver_scripted_llm::{Script, ScriptedServer};
use serde_json::{json, Value};

const SCRIPT: &str = r#"
models: [tiny]
owned_by: vllm
rules:
  - name: tools
    when: { marker: "[stage:tool_use]", tools_include: [get_objects] }
    replies:
      - kind: tool_calls
        calls: [{ id: call_a, name: get_objects, arguments: { radius: 20 } }]
  - name: plan
    when: { last_user_regex: "^Plan\\b" }
    max_hits: 2
    replies:
      - { kind: http, status: 429, retry_after: "0" }
      - { kind: text, content: "[(0,1),(0,2),(0,3),(0,4),(0,5),(0,6)]", delay_ms: 10 }
default: { kind: text, content: "fallback", omit_usage: true }
"#;

fn chat(system: &str, user: &str, tools: &[&str]) -> Value {
    let tools: Vec<Value> = tools
        .iter()
        .map(|n| json!({"type": "function", "function": {"name": n, "parameters": {}}}))
        .collect();
    json!({"model": "tiny", "messages": [{"role": "system", "content": system},
                                         {"role": "user", "content": user}],
           "tools": tools})
}

async fn post(http: &reqwest::Client, base: &str, body: &Value) -> (u16, Value) {
    let r = http
        .post(format!("{base}/chat/completions"))
        .json(body)
        .send()
        .await
        .unwrap();
    let status = r.status().as_u16();
    (status, r.json().await.unwrap_or(Value::Null))
}

async fn exercise(base: &str) -> Value {
    let http = reqwest::Client::builder().no_proxy().build().unwrap();
    let (s, v) = post(
        &http,
        base,
        &chat("[stage:tool_use] x", "go", &["get_objects", "other"]),
    )
    .await;
    assert_eq!(s, 200);
    let call = &v["choices"][0]["message"]["tool_calls"][0];
    assert_eq!(call["id"], "call_a");
    assert_eq!(call["function"]["arguments"], "{\"radius\":20}");
    assert!(v["usage"]["prompt_tokens"].as_u64().unwrap() > 0);

    // Same marker without the tool offered: falls through to the plan rule / default.
    let (s, v) = post(&http, base, &chat("[stage:tool_use] x", "Plan now", &[])).await;
    assert_eq!(s, 429);
    assert!(v["error"]["message"].is_string());
    let (s, v) = post(&http, base, &chat("sys", "Plan again", &[])).await;
    assert_eq!(s, 200);
    assert_eq!(
        v["choices"][0]["message"]["content"],
        "[(0,1),(0,2),(0,3),(0,4),(0,5),(0,6)]"
    );
    // max_hits: 2 reached, so the default answers now.
    let (_, v) = post(&http, base, &chat("sys", "Plan more", &[])).await;
    assert_eq!(v["choices"][0]["message"]["content"], "fallback");
    assert!(v.get("usage").is_none());

    let models: Value = http
        .get(format!("{base}/models"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(
        models["data"][0],
        json!({"id": "tiny", "object": "model", "created": 0, "owned_by": "vllm"})
    );

    let root = base.trim_end_matches("/v1");
    let rec: Value = http
        .get(format!("{root}/_fixture/requests"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let rules: Vec<&str> = rec["requests"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["rule"].as_str().unwrap())
        .collect();
    assert_eq!(rules, ["tools", "plan", "plan", "default"]);
    rec
}

#[tokio::test]
async fn library_server_follows_the_script_and_records() {
    let server = ScriptedServer::start(Script::from_yaml_str(SCRIPT).unwrap())
        .await
        .unwrap();
    exercise(&server.base_url()).await;
    let reqs = server.requests();
    assert_eq!(reqs[1].last_user(), Some("Plan now"));
    assert_eq!(server.hits("plan"), 2);
    assert!(reqs[3].received_ms >= reqs[0].received_ms);
    assert_eq!(
        reqs[0].headers.get("content-type").map(String::as_str),
        Some("application/json")
    );
}

#[tokio::test]
async fn bad_scripts_and_addresses_are_rejected() {
    let bad_regex =
        "rules: [{ when: { last_user_regex: \"(\" }, replies: [{kind: malformed_json}] }]";
    let e = ScriptedServer::start(Script::from_yaml_str(bad_regex).unwrap())
        .await
        .err()
        .unwrap();
    assert!(e.to_string().contains("rule 0"), "{e}");
    assert!(Script::from_yaml_str("rules: [{ replies: [{kind: nope}] }]").is_err());
    assert!(Script::from_yaml_str("rulez: []").is_err());
    let addr = "192.0.2.1:0".parse().unwrap();
    assert!(ScriptedServer::start_on(Script::default(), addr)
        .await
        .is_err());
}

#[tokio::test]
async fn binary_serves_a_yaml_script() {
    let path = std::env::temp_dir().join(format!("scripted-llm-{}.yaml", std::process::id()));
    std::fs::write(&path, SCRIPT).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_scripted_llm_server"))
        .arg("--script")
        .arg(&path)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let base = line
        .trim()
        .strip_prefix("LISTENING ")
        .expect("ready line")
        .to_string();
    assert!(base.starts_with("http://127.0.0.1:"), "{base}");
    let rec = exercise(&base).await;
    assert_eq!(rec["max_in_flight"], 1);
    child.kill().unwrap();
    child.wait().unwrap();
    std::fs::remove_file(&path).unwrap();
}

#[tokio::test]
async fn naive_plan_drives_straight_on_at_the_prompts_speed() {
    let script = r#"
rules:
  - when: { last_user_contains: "rep103" }
    replies: [{ kind: naive_plan, frame: rep103 }]
  - replies: [{ kind: naive_plan }]
"#;
    let server = ScriptedServer::start(Script::from_yaml_str(script).unwrap())
        .await
        .unwrap();
    let http = reqwest::Client::builder().no_proxy().build().unwrap();
    let base = server.base_url();
    let content = |v: &Value| {
        v["choices"][0]["message"]["content"]
            .as_str()
            .unwrap()
            .to_string()
    };
    // the speed comes from the last Heading Speed in the messages, in metres per 0.5 s
    let ego = "*****Ego States:*****\n - Heading Speed: (7.30)\n - Steering: (0.00)";
    let (s, v) = post(&http, &base, &chat("system", &format!("{ego}\nPlan"), &[])).await;
    assert_eq!(s, 200);
    assert_eq!(
        content(&v),
        "Planned Trajectory:\n[(0.00,7.30), (0.00,14.60), (0.00,21.90), (0.00,29.20), (0.00,36.50), (0.00,43.80)]"
    );
    let (_, v) = post(
        &http,
        &base,
        &chat("Heading Speed: (2.00)", "rep103 please", &[]),
    )
    .await;
    assert!(
        content(&v).ends_with(
            "[(2.00,0.00), (4.00,0.00), (6.00,0.00), (8.00,0.00), (10.00,0.00), (12.00,0.00)]"
        ),
        "{}",
        content(&v)
    );
    // no speed in the prompt: standing still
    let (_, v) = post(&http, &base, &chat("system", "Plan", &[])).await;
    assert!(
        content(&v).contains("(0.00,0.00), (0.00,0.00)"),
        "{}",
        content(&v)
    );
    server.shutdown().await;
}
