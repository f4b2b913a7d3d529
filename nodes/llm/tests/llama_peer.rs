//! Against a real llama.cpp peer (llama-cpp-python serving SmolLM2-135M): proves we speak
//! the protocol as a real server does. Checks transport and parsing, not answer quality.
//! Ignored by default; `tests/llm/run_llama_test.sh` installs and starts the server and
//! runs these with `AGENT_DRIVER_LLAMA_URL=http://127.0.0.1:PORT/v1`.

use agent_driver_llm::{
    parse_waypoints, ChatRequest, Constraint, LlmClient, LlmConfig, Message, ServerFlavor, Tool,
    ToolChoice, WAYPOINTS_GBNF,
};
use serde_json::json;

fn client() -> LlmClient {
    let url = std::env::var("AGENT_DRIVER_LLAMA_URL").expect(
        "set AGENT_DRIVER_LLAMA_URL to a llama.cpp server's /v1 URL (tests/llm/run_llama_test.sh does)",
    );
    LlmClient::new(LlmConfig {
        base_url: url,
        model: std::env::var("AGENT_DRIVER_LLAMA_MODEL").unwrap_or_else(|_| "smollm2".into()),
        flavor: ServerFlavor::Auto,
        request_timeout_s: 120.0,
        deadline_s: 180.0,
        max_retries: 0,
        max_concurrency: 1,
        ..LlmConfig::default()
    })
    .unwrap()
}

fn base(user: &str) -> ChatRequest {
    let mut req = ChatRequest::new(vec![
        Message::system("You are a concise driving assistant."),
        Message::user(user),
    ]);
    req.temperature = Some(0.0);
    req.seed = Some(1);
    req
}

#[tokio::test]
#[ignore = "needs a llama.cpp server: tests/llm/run_llama_test.sh"]
async fn detects_llamacpp_flavor_and_lists_the_model() {
    let llm = client();
    assert_eq!(llm.flavor().await, ServerFlavor::Llamacpp);
    assert!(!llm.list_models().await.unwrap().is_empty());
}

#[tokio::test]
#[ignore = "needs a llama.cpp server: tests/llm/run_llama_test.sh"]
async fn forced_tool_call_arguments_parse_and_the_conversation_continues() {
    let llm = client();
    let mut req = base("What is the speed of the car ahead of us?");
    req.tools = vec![Tool {
        name: "get_object_speed".into(),
        description: "Speed of a detected object, m/s".into(),
        parameters: json!({"type": "object",
            "properties": {"object_id": {"type": "integer"}, "frame": {"type": "string"}},
            "required": ["object_id", "frame"]}),
    }];
    req.tool_choice = ToolChoice::Function("get_object_speed".into());
    req.max_tokens = Some(64);
    let r = llm.chat(&req).await.unwrap();
    let call = r.tool_calls.first().expect("a forced tool call comes back");
    assert_eq!(call.name, "get_object_speed");
    assert!(!call.id.is_empty());
    let args = call
        .parse_arguments()
        .expect("grammar-generated arguments parse");
    assert!(args.contains_key("object_id"), "{args:?}");
    assert!(r.usage.is_some_and(|u| u.prompt_tokens > 0));

    // Replaying the assistant turn: llama-cpp-python rejects `content: null` here with
    // HTTP 500, so this passes only because the client sends "".
    req.messages
        .push(Message::assistant_tool_calls(None, r.tool_calls.clone()));
    req.messages
        .push(Message::tool_result(&call.id, "{\"speed\": 7.5}"));
    req.tools.clear();
    req.tool_choice = ToolChoice::Auto;
    req.max_tokens = Some(24);
    let r2 = llm.chat(&req).await.unwrap();
    assert!(r2.content.is_some());
    assert_eq!(llm.stats().succeeded, 2);
}

#[tokio::test]
#[ignore = "needs a llama.cpp server: tests/llm/run_llama_test.sh"]
async fn json_mode_returns_json() {
    let llm = client();
    let mut req = base("Describe the ego car as JSON with fields speed and lane.");
    req.json_mode = true;
    req.max_tokens = Some(64);
    let r = llm.chat(&req).await.unwrap();
    let v = r.json().unwrap_or_else(|e| panic!("{e}: {:?}", r.content));
    assert!(v.is_object() || v.is_array(), "{v}");
}

#[tokio::test]
#[ignore = "needs a llama.cpp server: tests/llm/run_llama_test.sh"]
async fn json_schema_constraint_gives_six_waypoints() {
    let llm = client();
    let mut req = base("Plan 6 waypoints for the next 3 seconds.");
    req.constraint = Constraint::JsonSchema(json!({
        "type": "object",
        "properties": {"waypoints": {"type": "array", "minItems": 6, "maxItems": 6,
            "items": {"type": "array", "minItems": 2, "maxItems": 2, "items": {"type": "number"}}}},
        "required": ["waypoints"]
    }));
    req.max_tokens = Some(160);
    let r = llm.chat(&req).await.unwrap();
    let v = r.json().unwrap_or_else(|e| panic!("{e}: {:?}", r.content));
    let wps = v["waypoints"].as_array().expect("waypoints array");
    assert_eq!(wps.len(), 6, "{v}");
    assert!(wps.iter().all(|p| p
        .as_array()
        .is_some_and(|xy| xy.len() == 2 && xy.iter().all(|n| n.is_number()))));
}

#[tokio::test]
#[ignore = "needs a llama.cpp server: tests/llm/run_llama_test.sh"]
async fn grammar_constrained_waypoints_parse_strictly() {
    let llm = client();
    let mut req =
        base("Ego speed (0.0,8.0) m/s. Output the planned trajectory as [(x1,y1),...,(x6,y6)].");
    req.constraint = Constraint::Grammar(WAYPOINTS_GBNF.into());
    req.max_tokens = Some(160);
    let r = llm.chat(&req).await.unwrap();
    let text = r.text().unwrap();
    let wps = parse_waypoints(text).unwrap_or_else(|e| panic!("{e}: {text:?}"));
    assert!(wps.iter().all(|(x, y)| x.is_finite() && y.is_finite()));
}
