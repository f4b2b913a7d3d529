//! The API key reaches the server's `Authorization` header and nowhere else: not in any
//! log line (captured at TRACE level, every crate), not in errors, not in Debug output.
//! Own test binary because it installs a process-wide tracing subscriber.

use std::io::Write;
use std::sync::{Arc, Mutex};

use agent_driver_llm::{ChatRequest, LlmClient, LlmConfig, Message, ServerFlavor};
use agent_driver_scripted_llm::{Match, Reply, ReplyBody, Rule, Script, ScriptedServer};

#[derive(Clone, Default)]
struct Capture(Arc<Mutex<Vec<u8>>>);

impl Write for Capture {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

const KEY: &str = "sk-test-7f3a9c0d2e5b4a61-do-not-leak";
const VAR: &str = "AGENT_DRIVER_LLM_TEST_KEY";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn api_key_never_appears_in_logs_errors_or_debug() {
    let capture = Capture::default();
    let writer = capture.clone();
    tracing_subscriber::fmt()
        .with_max_level(tracing::Level::TRACE)
        .with_writer(move || writer.clone())
        .with_ansi(false)
        .init();
    // Single test in this binary, set before any client reads it.
    std::env::set_var(VAR, KEY);

    let server = ScriptedServer::start(Script::new(vec![
        Rule::new("echo", Reply::body(ReplyBody::EchoHeaders)).when(Match::marker("echo")),
        Rule::new("limited", Reply::http_retry_after(429, "0")).max_hits(1),
        Rule::new("ok", Reply::text("fine")),
    ]))
    .await
    .unwrap();
    let cfg = LlmConfig {
        base_url: server.base_url(),
        model: "scripted".into(),
        api_key_env: VAR.into(),
        flavor: ServerFlavor::Auto,
        max_retries: 1,
        backoff_initial_s: 0.01,
        backoff_max_s: 0.02,
        ..LlmConfig::default()
    };
    let llm = LlmClient::new(cfg.clone()).unwrap();
    let mut outputs = vec![format!("{llm:?}"), format!("{cfg:?}")];

    let ok = llm
        .chat(&ChatRequest::new(vec![Message::user("hello")]))
        .await
        .unwrap();
    assert_eq!(ok.attempts, 2, "429 then success, both logged");
    outputs.push(format!("{ok:?}"));

    let err = llm
        .chat(&ChatRequest::new(vec![Message::user("echo my headers")]))
        .await
        .unwrap_err();
    outputs.push(err.to_string());
    outputs.push(format!("{err:?}"));
    assert!(
        err.to_string().contains("<redacted>"),
        "echoed key is redacted: {err}"
    );

    // The key did travel: the server saw it in the Authorization header.
    let reqs = server.requests();
    assert!(reqs.len() >= 3);
    for r in &reqs {
        assert_eq!(
            r.headers.get("authorization").map(String::as_str),
            Some(&*format!("Bearer {KEY}"))
        );
    }
    server.shutdown().await;

    let logs = String::from_utf8(capture.0.lock().unwrap().clone()).unwrap();
    assert!(logs.contains("LLM call done"), "capture works: {logs}");
    assert!(logs.contains("retrying"), "retry was logged");
    assert!(logs.contains("LLM call failed"), "failure was logged");
    for (i, line) in logs
        .lines()
        .chain(outputs.iter().map(String::as_str))
        .enumerate()
    {
        assert!(!line.contains(KEY), "key leaked in line {i}: {line}");
        assert!(
            !line.contains("7f3a9c0d2e5b4a61"),
            "key fragment leaked in line {i}: {line}"
        );
    }
}
