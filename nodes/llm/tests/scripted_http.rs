//! The client against the scripted server (test fixture) over real HTTP on 127.0.0.1.

use std::time::{Duration, Instant};

use agent_driver_llm::{
    ChatRequest, Constraint, FinishReason, LlmClient, LlmConfig, LlmError, Message, ServerFlavor,
    Tool, ToolChoice,
};
use agent_driver_scripted_llm::{Match, Reply, ReplyBody, Rule, Script, ScriptedServer};
use serde_json::json;

fn config(server: &ScriptedServer) -> LlmConfig {
    LlmConfig {
        base_url: server.base_url(),
        model: "scripted".into(),
        flavor: ServerFlavor::Openai,
        request_timeout_s: 5.0,
        deadline_s: 10.0,
        max_retries: 3,
        backoff_initial_s: 0.01,
        backoff_max_s: 0.05,
        ..LlmConfig::default()
    }
}

fn client(server: &ScriptedServer, tweak: impl FnOnce(&mut LlmConfig)) -> LlmClient {
    let mut cfg = config(server);
    tweak(&mut cfg);
    LlmClient::with_api_key(cfg, None).unwrap()
}

fn weather_tool() -> Tool {
    Tool {
        name: "get_weather".into(),
        description: "Current weather in a city".into(),
        parameters: json!({"type": "object", "properties": {"city": {"type": "string"}},
                           "required": ["city"]}),
    }
}

fn ask(text: &str) -> ChatRequest {
    ChatRequest::new(vec![
        Message::system("[stage:test] be brief"),
        Message::user(text),
    ])
}

async fn start(rules: Vec<Rule>) -> ScriptedServer {
    ScriptedServer::start(Script::new(rules)).await.unwrap()
}

#[tokio::test]
async fn tool_call_round_trip() {
    let server = start(vec![
        Rule::new(
            "call",
            Reply::tool_call(Some("call_1"), "get_weather", json!({"city": "Paris"})),
        )
        .when(Match {
            tools_include: vec!["get_weather".into()],
            after_tool_result: Some(false),
            ..Match::default()
        }),
        Rule::new("answer", Reply::text("Sunny in Paris.")).when(Match {
            after_tool_result: Some(true),
            ..Match::default()
        }),
    ])
    .await;
    let llm = client(&server, |_| {});
    let mut req = ask("Weather in Paris?");
    req.tools = vec![weather_tool()];
    req.tool_choice = ToolChoice::Function("get_weather".into());
    let first = llm.chat(&req).await.unwrap();
    assert_eq!(first.finish_reason, Some(FinishReason::ToolCalls));
    assert_eq!(first.content, None);
    let call = &first.tool_calls[0];
    assert_eq!(
        (call.id.as_str(), call.name.as_str()),
        ("call_1", "get_weather")
    );
    assert_eq!(call.parse_arguments().unwrap()["city"], "Paris");

    req.messages.push(Message::assistant_tool_calls(
        None,
        first.tool_calls.clone(),
    ));
    req.messages
        .push(Message::tool_result(&call.id, "sunny, 21 C"));
    let second = llm.chat(&req).await.unwrap();
    assert_eq!(second.text().unwrap(), "Sunny in Paris.");

    let reqs = server.requests();
    assert_eq!(reqs.len(), 2);
    let first_body = &reqs[0].body;
    assert_eq!(first_body["tools"][0]["function"]["name"], "get_weather");
    assert_eq!(first_body["tool_choice"]["function"]["name"], "get_weather");
    let msgs = reqs[1].body["messages"].as_array().unwrap();
    assert_eq!(msgs[2]["role"], "assistant");
    assert_eq!(
        msgs[2]["content"], "",
        "null content is sent as an empty string"
    );
    assert_eq!(msgs[2]["tool_calls"][0]["id"], "call_1");
    assert_eq!(msgs[3]["role"], "tool");
    assert_eq!(msgs[3]["tool_call_id"], "call_1");
    assert_eq!(reqs[1].rule.as_deref(), Some("answer"));

    let stats = llm.stats();
    assert_eq!((stats.calls, stats.succeeded, stats.attempts), (2, 2, 2));
    let tokens = |r: &agent_driver_llm::ChatResponse| r.usage.unwrap().prompt_tokens;
    assert_eq!(stats.prompt_tokens, tokens(&first) + tokens(&second));
    assert!(stats.completion_tokens > 0);
}

#[tokio::test]
async fn invalid_tool_arguments_are_a_typed_error_to_feed_back() {
    let server = start(vec![Rule::new(
        "bad",
        Reply::tool_call(Some("c9"), "get_weather", json!("{\"city\": \"Par")),
    )])
    .await;
    let llm = client(&server, |_| {});
    let mut req = ask("Weather?");
    req.tools = vec![weather_tool()];
    let resp = llm.chat(&req).await.expect("the call itself succeeds");
    let err = resp.tool_calls[0].parse_arguments().unwrap_err();
    match &err {
        LlmError::InvalidToolArguments {
            id,
            tool,
            raw_excerpt,
            ..
        } => {
            assert_eq!((id.as_str(), tool.as_str()), ("c9", "get_weather"));
            assert_eq!(raw_excerpt, "{\"city\": \"Par");
        }
        other => panic!("wrong error {other:?}"),
    }
    assert!(err.feedback().unwrap().contains("get_weather"));
}

#[tokio::test]
async fn legacy_function_call_ids_synthesized_and_missing_usage() {
    let server = start(vec![
        Rule::new(
            "legacy",
            Reply::body(ReplyBody::ToolCalls {
                calls: vec![agent_driver_scripted_llm::ScriptedCall {
                    id: None,
                    name: "get_weather".into(),
                    arguments: json!({"city": "Oslo"}),
                }],
                legacy_function_call: true,
                omit_usage: true,
            }),
        )
        .when(Match::marker("legacy")),
        Rule::new(
            "no_ids",
            Reply::body(ReplyBody::ToolCalls {
                calls: vec![
                    agent_driver_scripted_llm::ScriptedCall {
                        id: None,
                        name: "a".into(),
                        arguments: json!({}),
                    },
                    agent_driver_scripted_llm::ScriptedCall {
                        id: None,
                        name: "b".into(),
                        arguments: json!({"x": 1}),
                    },
                ],
                legacy_function_call: false,
                omit_usage: false,
            }),
        ),
    ])
    .await;
    let llm = client(&server, |_| {});
    let r = llm.chat(&ask("legacy please")).await.unwrap();
    assert_eq!(r.tool_calls.len(), 1);
    assert_eq!(r.tool_calls[0].parse_arguments().unwrap()["city"], "Oslo");
    assert!(!r.tool_calls[0].id.is_empty());
    assert_eq!(r.usage, None);
    let r = llm.chat(&ask("two calls")).await.unwrap();
    assert_eq!(r.tool_calls.len(), 2);
    assert_ne!(r.tool_calls[0].id, r.tool_calls[1].id);
    let s = llm.stats();
    assert_eq!((s.calls_without_usage, s.succeeded), (1, 2));
}

#[tokio::test]
async fn retry_honours_retry_after_seconds() {
    let server = start(vec![Rule::new(
        "limited",
        Reply::http_retry_after(429, "1"),
    )
    .then(Reply::text("finally"))])
    .await;
    let llm = client(&server, |_| {});
    let t0 = Instant::now();
    let r = llm.chat(&ask("hi")).await.unwrap();
    assert_eq!(r.text().unwrap(), "finally");
    assert_eq!(r.attempts, 2);
    let reqs = server.requests();
    assert_eq!(reqs.len(), 2);
    // Backoff alone would wait at most 50 ms; the server asked for 1 s.
    let gap = reqs[1].received_ms - reqs[0].received_ms;
    assert!(gap >= 950, "retried after {gap} ms, Retry-After was 1 s");
    assert!(t0.elapsed() < Duration::from_secs(5));
    assert_eq!(llm.stats().attempts, 2);
}

#[tokio::test]
async fn retry_honours_retry_after_http_date() {
    let when = std::time::SystemTime::now() + Duration::from_secs(2);
    let date = httpdate::fmt_http_date(when);
    let server = start(vec![
        Rule::new("busy", Reply::http_retry_after(503, &date)).then(Reply::text("ok"))
    ])
    .await;
    let llm = client(&server, |_| {});
    let r = llm.chat(&ask("hi")).await.unwrap();
    assert_eq!(r.attempts, 2);
    let reqs = server.requests();
    // HTTP-dates have 1 s resolution: the wait is between 1 and 2 s.
    let gap = reqs[1].received_ms - reqs[0].received_ms;
    assert!(
        gap >= 900,
        "retried after {gap} ms, Retry-After date was ~2 s ahead"
    );
}

#[tokio::test]
async fn retry_after_beyond_the_deadline_fails_fast_with_the_cause() {
    let server = start(vec![Rule::new(
        "limited",
        Reply::http_retry_after(429, "30"),
    )])
    .await;
    let llm = client(&server, |c| c.deadline_s = 3.0);
    let t0 = Instant::now();
    let err = llm.chat(&ask("hi")).await.unwrap_err();
    match err {
        LlmError::Http {
            status: 429,
            retry_after,
            ..
        } => {
            assert_eq!(retry_after, Some(Duration::from_secs(30)))
        }
        other => panic!("wrong error {other:?}"),
    }
    assert!(
        t0.elapsed() < Duration::from_secs(2),
        "did not sleep into the deadline"
    );
    assert_eq!(server.requests().len(), 1);
}

#[tokio::test]
async fn server_errors_are_retried_then_reported_with_body() {
    let server = start(vec![Rule::new("broken", Reply::http(500))]).await;
    let llm = client(&server, |c| c.max_retries = 2);
    let err = llm.chat(&ask("hi")).await.unwrap_err();
    match &err {
        LlmError::Http {
            status: 500,
            body_excerpt,
            ..
        } => {
            assert!(body_excerpt.contains("scripted HTTP 500"), "{body_excerpt}")
        }
        other => panic!("wrong error {other:?}"),
    }
    assert_eq!(server.requests().len(), 3, "1 attempt + 2 retries");
    let s = llm.stats();
    assert_eq!((s.calls, s.failed, s.attempts), (1, 1, 3));

    // 4xx other than 429 is not retried.
    let server = start(vec![Rule::new("bad", Reply::http(400))]).await;
    let llm = client(&server, |_| {});
    assert_eq!(llm.chat(&ask("hi")).await.unwrap_err().kind(), "http");
    assert_eq!(server.requests().len(), 1);
}

#[tokio::test]
async fn deadline_cuts_a_slow_response() {
    let server = start(vec![Rule::new(
        "slow",
        Reply::text("too late").after(Duration::from_secs(20)),
    )])
    .await;
    let llm = client(&server, |c| {
        c.request_timeout_s = 30.0;
        c.deadline_s = 30.0;
    });
    let mut req = ask("hi");
    req.deadline = Some(Duration::from_millis(300));
    let t0 = Instant::now();
    let err = llm.chat(&req).await.unwrap_err();
    assert!(
        matches!(err, LlmError::DeadlineExceeded { attempts: 1, .. }),
        "{err:?}"
    );
    assert!(t0.elapsed() < Duration::from_secs(5));
    assert_eq!(llm.stats().failed, 1);
}

#[tokio::test]
async fn attempt_timeout_is_retried_within_the_deadline() {
    let server = start(vec![Rule::new(
        "slow_once",
        Reply::text("late").after(Duration::from_secs(20)),
    )
    .then(Reply::text("quick"))])
    .await;
    let llm = client(&server, |c| {
        c.request_timeout_s = 0.3;
        c.deadline_s = 10.0;
    });
    let r = llm.chat(&ask("hi")).await.unwrap();
    assert_eq!((r.text().unwrap(), r.attempts), ("quick", 2));

    // With no retries left the attempt timeout is reported as such.
    let slow = start(vec![Rule::new(
        "slow",
        Reply::text("x").after(Duration::from_secs(20)),
    )])
    .await;
    let llm = client(&slow, |c| {
        c.request_timeout_s = 0.3;
        c.max_retries = 1;
        c.deadline_s = 10.0;
    });
    let err = llm.chat(&ask("hi")).await.unwrap_err();
    assert!(
        matches!(err, LlmError::Timeout { attempts: 2, .. }),
        "{err:?}"
    );
}

#[tokio::test]
async fn concurrency_limit_is_respected() {
    let rules = || {
        vec![Rule::new(
            "slow",
            Reply::text("ok").after(Duration::from_millis(300)),
        )]
    };
    for (limit, expect_max) in [(2u32, 2usize), (6, 6)] {
        let server = start(rules()).await;
        let llm = client(&server, |c| c.max_concurrency = limit);
        let calls: Vec<_> = (0..6)
            .map(|i| {
                let llm = llm.clone();
                tokio::spawn(async move { llm.chat(&ask(&format!("q{i}"))).await })
            })
            .collect();
        for c in calls {
            c.await.unwrap().unwrap();
        }
        assert_eq!(server.requests().len(), 6);
        // With limit 6 all six overlap, which shows the measurement can see overlap.
        assert_eq!(server.max_in_flight(), expect_max, "limit {limit}");
    }
}

#[tokio::test]
async fn closed_client_refuses_new_calls() {
    let server = start(vec![Rule::new("ok", Reply::text("ok"))]).await;
    let llm = client(&server, |_| {});
    llm.close();
    assert!(matches!(
        llm.chat(&ask("hi")).await.unwrap_err(),
        LlmError::ConcurrencyClosed
    ));
    assert!(server.requests().is_empty());
}

#[tokio::test]
async fn broken_bodies_are_typed_errors() {
    let server = start(vec![
        Rule::new("malformed", Reply::body(ReplyBody::MalformedJson))
            .when(Match::marker("malformed")),
        Rule::new("garbage", Reply::body(ReplyBody::Garbage { text: None }))
            .when(Match::marker("garbage")),
        Rule::new(
            "truncated",
            Reply::body(ReplyBody::Truncated { content: None }),
        )
        .when(Match::marker("truncated")),
        Rule::new(
            "shape",
            Reply::body(ReplyBody::Json {
                status: None,
                body: json!({"result": 42}),
            }),
        )
        .when(Match::marker("shape")),
        Rule::new(
            "err200",
            Reply::body(ReplyBody::Json {
                status: None,
                body: json!({"error": {"message": "model is loading"}}),
            }),
        )
        .when(Match::marker("err200")),
    ])
    .await;
    let llm = client(&server, |c| c.max_retries = 1);
    for (marker, kind) in [
        ("malformed", "protocol"),
        ("garbage", "protocol"),
        ("truncated", "transport"),
        ("shape", "protocol"),
        ("err200", "protocol"),
    ] {
        let err = llm.chat(&ask(marker)).await.unwrap_err();
        assert_eq!(err.kind(), kind, "{marker}: {err}");
    }
    // A truncated body is a transport failure and is retried; a bad body is not.
    assert_eq!(server.hits("truncated"), 2);
    assert_eq!(server.hits("malformed"), 1);
}

#[tokio::test]
async fn connection_refused_is_a_connect_error() {
    let server = start(vec![]).await;
    let url = server.base_url();
    server.shutdown().await;
    let llm = LlmClient::with_api_key(
        LlmConfig {
            base_url: url,
            model: "m".into(),
            flavor: ServerFlavor::Openai,
            max_retries: 1,
            backoff_initial_s: 0.01,
            backoff_max_s: 0.01,
            ..LlmConfig::default()
        },
        None,
    )
    .unwrap();
    let err = llm.chat(&ask("hi")).await.unwrap_err();
    assert_eq!(err.kind(), "connect", "{err}");
    assert_eq!(llm.stats().attempts, 2, "connection errors are retried");
}

#[tokio::test]
async fn auto_flavor_maps_constraints_as_the_server_expects() {
    for (owned_by, field) in [
        ("vllm", "guided_json"),
        ("me", "response_format"),
        ("system", "response_format"),
    ] {
        let mut script = Script::new(vec![Rule::new("json", Reply::text("{\"ok\": true}"))]);
        script.owned_by = Some(owned_by.into());
        let server = ScriptedServer::start(script).await.unwrap();
        let llm = client(&server, |c| c.flavor = ServerFlavor::Auto);
        let mut req = ask("json please");
        req.constraint = Constraint::JsonSchema(json!({"type": "object"}));
        let r = llm.chat(&req).await.unwrap();
        assert_eq!(r.json().unwrap()["ok"], true);
        let body = &server.requests()[0].body;
        assert!(body.get(field).is_some(), "{owned_by}: {body}");
        let expected = match owned_by {
            "vllm" => ServerFlavor::Vllm,
            "me" => ServerFlavor::Llamacpp,
            _ => ServerFlavor::Openai,
        };
        assert_eq!(llm.flavor().await, expected);
        if owned_by == "me" {
            assert_eq!(body["response_format"]["type"], "json_object");
            assert_eq!(body["response_format"]["schema"]["type"], "object");
        }
    }
}

#[tokio::test]
async fn json_mode_sampling_options_and_models_listing() {
    let mut script = Script::new(vec![Rule::new("j", Reply::text("{\"a\": [1, 2]}"))]);
    script.models = vec!["m1".into(), "m2".into()];
    let server = ScriptedServer::start(script).await.unwrap();
    let llm = client(&server, |_| {});
    assert_eq!(llm.list_models().await.unwrap(), vec!["m1", "m2"]);
    let mut req = ask("json");
    req.json_mode = true;
    req.temperature = Some(0.0);
    req.max_tokens = Some(32);
    req.seed = Some(42);
    req.stop = vec!["###".into()];
    req.model = Some("m2".into());
    let r = llm.chat(&req).await.unwrap();
    assert_eq!(r.json().unwrap()["a"][1], 2);
    assert_eq!(r.model.as_deref(), Some("m2"));
    let body = &server.requests()[0].body;
    assert_eq!(body["response_format"], json!({"type": "json_object"}));
    assert_eq!(body["model"], "m2");
    assert_eq!(
        (body["seed"].as_i64(), body["max_tokens"].as_u64()),
        (Some(42), Some(32))
    );
    assert_eq!(body["stop"], json!(["###"]));
}

#[tokio::test]
async fn flavor_detection_retries_when_the_server_was_not_up() {
    // Reserve a port, start nothing on it yet.
    let probe = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = probe.local_addr().unwrap();
    drop(probe);
    let llm = LlmClient::with_api_key(
        LlmConfig {
            base_url: format!("http://{addr}/v1"),
            model: "m".into(),
            flavor: ServerFlavor::Auto,
            max_retries: 0,
            ..LlmConfig::default()
        },
        None,
    )
    .unwrap();
    assert_eq!(
        llm.flavor().await,
        ServerFlavor::Openai,
        "fallback while down"
    );
    let mut script = Script::new(vec![Rule::new("ok", Reply::text("ok"))]);
    script.owned_by = Some("vllm".into());
    let _server = ScriptedServer::start_on(script, addr).await.unwrap();
    assert_eq!(
        llm.flavor().await,
        ServerFlavor::Vllm,
        "detected once it is up"
    );
}
