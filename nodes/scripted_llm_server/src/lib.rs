//! **TEST FIXTURE — not part of the product.** A scripted OpenAI-compatible server for
//! testing every LLM path of agent_driver over real HTTP on 127.0.0.1.
//!
//! It answers `POST /v1/chat/completions` from a [`Script`] of rules matched on the
//! request (a stage marker, the last user message, the offered tools) with text, tool
//! calls, HTTP errors (429 + `Retry-After`, 500), malformed JSON, truncated bodies,
//! garbage and delays; `GET /v1/models` lists the scripted models. Every request is
//! recorded (headers, body, the rule that answered) for the test to inspect, in Rust
//! through [`ScriptedServer::requests`] or over HTTP at `GET /_fixture/requests`.
//! It never decides what the product does: it only replays what a test scripted.
//!
//! ```
//! # #[tokio::main(flavor = "current_thread")] async fn main() {
//! use agent_driver_scripted_llm::{Reply, Rule, Script, ScriptedServer};
//! let server = ScriptedServer::start(Script::new(vec![Rule::new("hi", Reply::text("hello"))]))
//!     .await
//!     .unwrap();
//! assert!(server.base_url().starts_with("http://127.0.0.1:"));
//! server.shutdown().await;
//! # }
//! ```

mod script;

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use axum::body::{Body, Bytes};
use axum::extract::State;
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::Router;
use regex::Regex;
use serde::Serialize;
use serde_json::{json, Value};
use tokio::sync::oneshot;
use tracing::{debug, info};

pub use script::{Match, Reply, ReplyBody, Rule, Script, ScriptedCall};

/// Fixture failures.
#[derive(Debug, thiserror::Error)]
pub enum FixtureError {
    /// The script does not parse or has a bad regex.
    #[error("invalid script: {0}")]
    Script(String),
    /// Binding the socket failed.
    #[error("cannot listen: {0}")]
    Io(#[from] std::io::Error),
    /// Only loopback addresses are allowed.
    #[error("refusing to listen on non-loopback address {0}")]
    NotLoopback(SocketAddr),
}

/// One request as the server received it.
#[derive(Debug, Clone, Serialize)]
pub struct RecordedRequest {
    /// 0-based order of arrival.
    pub index: usize,
    /// Request path.
    pub path: String,
    /// Headers, lower-case names (values that are not UTF-8 are replaced).
    pub headers: BTreeMap<String, String>,
    /// The body as JSON (`Null` when it is not JSON).
    pub body: Value,
    /// Name of the rule that answered (or `"default"` / `None` when unnamed).
    pub rule: Option<String>,
    /// Milliseconds since the server started, at arrival.
    pub received_ms: u64,
}

impl RecordedRequest {
    /// Content of the last message with role `user`.
    pub fn last_user(&self) -> Option<&str> {
        messages(&self.body)
            .iter()
            .rev()
            .find(|m| m.get("role").and_then(Value::as_str) == Some("user"))
            .and_then(|m| m.get("content").and_then(Value::as_str))
    }
}

fn messages(body: &Value) -> &[Value] {
    body.get("messages")
        .and_then(Value::as_array)
        .map(Vec::as_slice)
        .unwrap_or(&[])
}

struct CompiledRule {
    rule: Rule,
    regex: Option<Regex>,
}

struct Shared {
    script: Script,
    rules: Vec<CompiledRule>,
    state: Mutex<FixtureState>,
    in_flight: AtomicUsize,
    max_in_flight: AtomicUsize,
    started: Instant,
}

#[derive(Default)]
struct FixtureState {
    hits: Vec<u32>,
    requests: Vec<RecordedRequest>,
}

/// A running scripted server; stops on [`ScriptedServer::shutdown`] or drop.
pub struct ScriptedServer {
    addr: SocketAddr,
    shared: Arc<Shared>,
    stop: Option<oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<()>>,
}

impl ScriptedServer {
    /// Starts on `127.0.0.1` with a free port.
    pub async fn start(script: Script) -> Result<Self, FixtureError> {
        Self::start_on(script, SocketAddr::from(([127, 0, 0, 1], 0))).await
    }

    /// Starts on a loopback address of the caller's choice.
    pub async fn start_on(script: Script, addr: SocketAddr) -> Result<Self, FixtureError> {
        if !addr.ip().is_loopback() {
            return Err(FixtureError::NotLoopback(addr));
        }
        let mut rules = Vec::new();
        for (i, rule) in script.rules.iter().enumerate() {
            if rule.replies.is_empty() {
                return Err(FixtureError::Script(format!("rule {i} has no replies")));
            }
            let regex = match &rule.when.last_user_regex {
                Some(r) => Some(
                    Regex::new(r).map_err(|e| FixtureError::Script(format!("rule {i}: {e}")))?,
                ),
                None => None,
            };
            rules.push(CompiledRule {
                rule: rule.clone(),
                regex,
            });
        }
        let shared = Arc::new(Shared {
            state: Mutex::new(FixtureState {
                hits: vec![0; rules.len()],
                requests: Vec::new(),
            }),
            script,
            rules,
            in_flight: AtomicUsize::new(0),
            max_in_flight: AtomicUsize::new(0),
            started: Instant::now(),
        });
        let app = Router::new()
            .route("/v1/chat/completions", post(chat))
            .route("/chat/completions", post(chat))
            .route("/v1/models", get(models))
            .route("/models", get(models))
            .route("/_fixture/requests", get(recorded))
            .with_state(shared.clone());
        let listener = tokio::net::TcpListener::bind(addr).await?;
        let addr = listener.local_addr()?;
        let (stop, stopped) = oneshot::channel::<()>();
        let task = tokio::spawn(async move {
            let serve = axum::serve(listener, app).with_graceful_shutdown(async {
                let _ = stopped.await;
            });
            if let Err(e) = serve.await {
                tracing::error!(error = %e, "scripted server stopped with an error");
            }
        });
        info!(%addr, "scripted LLM server (test fixture) listening");
        Ok(Self {
            addr,
            shared,
            stop: Some(stop),
            task: Some(task),
        })
    }

    /// The socket address.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Base URL for clients, `http://127.0.0.1:PORT/v1`.
    pub fn base_url(&self) -> String {
        format!("http://{}/v1", self.addr)
    }

    /// Every request so far, in order of arrival.
    pub fn requests(&self) -> Vec<RecordedRequest> {
        lock(&self.shared).requests.clone()
    }

    /// Highest number of chat requests being answered at the same time.
    pub fn max_in_flight(&self) -> usize {
        self.shared.max_in_flight.load(Ordering::SeqCst)
    }

    /// How often the rule named `name` answered.
    pub fn hits(&self, name: &str) -> u32 {
        let st = lock(&self.shared);
        self.shared
            .rules
            .iter()
            .zip(&st.hits)
            .filter(|(r, _)| r.rule.name.as_deref() == Some(name))
            .map(|(_, h)| *h)
            .sum()
    }

    /// Stops accepting connections and waits for the server task; in-flight delayed
    /// replies are cut after one second.
    pub async fn shutdown(mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(task) = self.task.take() {
            let abort = task.abort_handle();
            if tokio::time::timeout(Duration::from_secs(1), task)
                .await
                .is_err()
            {
                abort.abort();
            }
        }
    }
}

impl Drop for ScriptedServer {
    fn drop(&mut self) {
        if let Some(task) = self.task.take() {
            task.abort();
        }
    }
}

fn lock(shared: &Shared) -> std::sync::MutexGuard<'_, FixtureState> {
    // A panicking test thread must not make every later assertion fail on poison.
    shared.state.lock().unwrap_or_else(|p| p.into_inner())
}

struct InFlight<'a>(&'a Shared);

impl<'a> InFlight<'a> {
    fn enter(s: &'a Shared) -> Self {
        let now = s.in_flight.fetch_add(1, Ordering::SeqCst) + 1;
        s.max_in_flight.fetch_max(now, Ordering::SeqCst);
        InFlight(s)
    }
}

impl Drop for InFlight<'_> {
    fn drop(&mut self) {
        self.0.in_flight.fetch_sub(1, Ordering::SeqCst);
    }
}

fn matches(rule: &CompiledRule, body: &Value) -> bool {
    let m = &rule.rule.when;
    let msgs = messages(body);
    let text_of = |v: &Value| {
        v.get("content")
            .and_then(Value::as_str)
            .unwrap_or("")
            .to_string()
    };
    let role_of = |v: &Value| {
        v.get("role")
            .and_then(Value::as_str)
            .unwrap_or("")
            .to_string()
    };
    let last_user = msgs
        .iter()
        .rev()
        .find(|v| role_of(v) == "user")
        .map(text_of)
        .unwrap_or_default();
    let tools: Vec<&str> = body
        .get("tools")
        .and_then(Value::as_array)
        .map(|ts| {
            ts.iter()
                .filter_map(|t| t.pointer("/function/name").and_then(Value::as_str))
                .collect()
        })
        .unwrap_or_default();
    if let Some(marker) = &m.marker {
        let found = msgs
            .iter()
            .filter(|v| matches!(role_of(v).as_str(), "system" | "user"))
            .any(|v| text_of(v).contains(marker.as_str()));
        if !found {
            return false;
        }
    }
    if let Some(s) = &m.last_user_contains {
        if !last_user.contains(s.as_str()) {
            return false;
        }
    }
    if let Some(re) = &rule.regex {
        if !re.is_match(&last_user) {
            return false;
        }
    }
    if !m.tools_include.iter().all(|t| tools.contains(&t.as_str())) {
        return false;
    }
    if let Some(want) = m.has_tools {
        if want == tools.is_empty() {
            return false;
        }
    }
    if let Some(model) = &m.model {
        if body.get("model").and_then(Value::as_str) != Some(model.as_str()) {
            return false;
        }
    }
    if let Some(want) = m.after_tool_result {
        let last_is_tool = msgs.last().is_some_and(|v| role_of(v) == "tool");
        if want != last_is_tool {
            return false;
        }
    }
    true
}

async fn chat(State(shared): State<Arc<Shared>>, headers: HeaderMap, body: Bytes) -> Response {
    let _guard = InFlight::enter(&shared);
    let json_body: Value = serde_json::from_slice(&body).unwrap_or(Value::Null);
    let (reply, rule_name, index) = {
        let mut st = lock(&shared);
        let mut chosen = None;
        for (i, r) in shared.rules.iter().enumerate() {
            let exhausted = r.rule.max_hits.is_some_and(|m| st.hits[i] >= m);
            if !exhausted && matches(r, &json_body) {
                chosen = Some(i);
                break;
            }
        }
        let (reply, rule_name) = match chosen {
            Some(i) => {
                let hit = st.hits[i] as usize;
                st.hits[i] += 1;
                let replies = &shared.rules[i].rule.replies;
                (
                    Some(
                        replies[if shared.rules[i].rule.cycle {
                            hit % replies.len()
                        } else {
                            hit.min(replies.len() - 1)
                        }]
                        .clone(),
                    ),
                    shared.rules[i].rule.name.clone(),
                )
            }
            None => (shared.script.default.clone(), Some("default".to_string())),
        };
        let index = st.requests.len();
        st.requests.push(RecordedRequest {
            index,
            path: "/v1/chat/completions".into(),
            headers: headers
                .iter()
                .map(|(k, v)| {
                    (
                        k.as_str().to_string(),
                        String::from_utf8_lossy(v.as_bytes()).into(),
                    )
                })
                .collect(),
            body: json_body.clone(),
            rule: rule_name.clone(),
            received_ms: shared.started.elapsed().as_millis() as u64,
        });
        (reply, rule_name, index)
    };
    debug!(index, rule = ?rule_name, "scripted chat request");
    if json_body.is_null() {
        return error_response(StatusCode::BAD_REQUEST, "request body is not JSON", None);
    }
    let Some(reply) = reply else {
        return error_response(
            StatusCode::INTERNAL_SERVER_ERROR,
            "scripted server: no rule matched this request",
            None,
        );
    };
    if reply.delay_ms > 0 {
        tokio::time::sleep(Duration::from_millis(reply.delay_ms)).await;
    }
    let model = json_body
        .get("model")
        .and_then(Value::as_str)
        .unwrap_or("scripted")
        .to_string();
    render(reply.body, &model, index, &json_body, &headers)
}

fn error_response(status: StatusCode, message: &str, retry_after: Option<String>) -> Response {
    let body =
        json!({"error": {"message": message, "type": "scripted_error", "code": status.as_u16()}});
    let mut resp = (status, axum::Json(body)).into_response();
    if let Some(ra) = retry_after.and_then(|r| header::HeaderValue::from_str(&r).ok()) {
        resp.headers_mut().insert(header::RETRY_AFTER, ra);
    }
    resp
}

fn approx_tokens(text: &str) -> u64 {
    text.split_whitespace().count().max(1) as u64
}

fn completion(
    model: &str,
    index: usize,
    message: Value,
    finish: &str,
    usage: Option<(u64, u64)>,
) -> Value {
    let created = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let mut v = json!({
        "id": format!("chatcmpl-scripted-{index}"),
        "object": "chat.completion",
        "created": created,
        "model": model,
        "choices": [{"index": 0, "message": message, "finish_reason": finish}],
    });
    if let Some((p, c)) = usage {
        v["usage"] = json!({"prompt_tokens": p, "completion_tokens": c, "total_tokens": p + c});
    }
    v
}

fn prompt_tokens(body: &Value) -> u64 {
    messages(body)
        .iter()
        .map(|m| approx_tokens(m.get("content").and_then(Value::as_str).unwrap_or("")))
        .sum()
}

/// The last `Heading Speed: (d)` in the request's messages: in the reference's prompt
/// unit, metres per 0.5 s step.
fn heading_speed(req: &Value) -> f64 {
    let marker = "Heading Speed: (";
    messages(req)
        .iter()
        .filter_map(|m| m.get("content").and_then(Value::as_str))
        .filter_map(|text| {
            let at = text.rfind(marker)? + marker.len();
            let end = text[at..].find(')')? + at;
            text[at..end].trim().parse::<f64>().ok()
        })
        .next_back()
        .filter(|v| v.is_finite())
        .unwrap_or(0.0)
}

/// "Planned Trajectory:\n[(0.00,2.50), ...]": straight ahead at the request's speed.
fn naive_plan(req: &Value, rep103: bool) -> String {
    let per_step = heading_speed(req).max(0.0);
    let points: Vec<String> = (1..=6)
        .map(|i| {
            let ahead = per_step * f64::from(i);
            if rep103 {
                format!("({ahead:.2},0.00)")
            } else {
                format!("(0.00,{ahead:.2})")
            }
        })
        .collect();
    format!("Planned Trajectory:\n[{}]", points.join(", "))
}

fn render(
    body: ReplyBody,
    model: &str,
    index: usize,
    req: &Value,
    headers: &HeaderMap,
) -> Response {
    let json_ok = |v: Value| (StatusCode::OK, axum::Json(v)).into_response();
    match body {
        ReplyBody::Text {
            content,
            finish_reason,
            omit_usage,
        } => {
            let usage = (!omit_usage).then(|| (prompt_tokens(req), approx_tokens(&content)));
            let msg = json!({"role": "assistant", "content": content});
            json_ok(completion(
                model,
                index,
                msg,
                finish_reason.as_deref().unwrap_or("stop"),
                usage,
            ))
        }
        ReplyBody::ToolCalls {
            calls,
            legacy_function_call,
            omit_usage,
        } => {
            let fns: Vec<Value> = calls
                .iter()
                .map(|c| {
                    let args = match &c.arguments {
                        Value::String(s) => s.clone(),
                        other => other.to_string(),
                    };
                    json!({"name": c.name, "arguments": args})
                })
                .collect();
            let completion_tokens: u64 = fns
                .iter()
                .map(|f| approx_tokens(f["arguments"].as_str().unwrap_or("")))
                .sum();
            let usage = (!omit_usage).then(|| (prompt_tokens(req), completion_tokens));
            let msg = if legacy_function_call {
                json!({"role": "assistant", "content": null, "function_call": fns.first()})
            } else {
                let tcs: Vec<Value> = calls
                    .iter()
                    .zip(&fns)
                    .map(|(c, f)| {
                        let mut tc = json!({"type": "function", "function": f});
                        if let Some(id) = &c.id {
                            tc["id"] = json!(id);
                        }
                        tc
                    })
                    .collect();
                json!({"role": "assistant", "content": null, "tool_calls": tcs})
            };
            let finish = if legacy_function_call {
                "function_call"
            } else {
                "tool_calls"
            };
            json_ok(completion(model, index, msg, finish, usage))
        }
        ReplyBody::NaivePlan { frame } => {
            let content = naive_plan(req, frame.as_deref() == Some("rep103"));
            let usage = Some((prompt_tokens(req), approx_tokens(&content)));
            let msg = json!({"role": "assistant", "content": content});
            json_ok(completion(model, index, msg, "stop", usage))
        }
        ReplyBody::Json { status, body } => {
            let status = StatusCode::from_u16(status.unwrap_or(200)).unwrap_or(StatusCode::OK);
            (status, axum::Json(body)).into_response()
        }
        ReplyBody::Http {
            status,
            body,
            retry_after,
        } => {
            let code = StatusCode::from_u16(status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
            match body {
                None => error_response(code, &format!("scripted HTTP {status}"), retry_after),
                Some(text) => {
                    let mut resp = (code, text).into_response();
                    if let Some(ra) =
                        retry_after.and_then(|r| header::HeaderValue::from_str(&r).ok())
                    {
                        resp.headers_mut().insert(header::RETRY_AFTER, ra);
                    }
                    resp
                }
            }
        }
        ReplyBody::MalformedJson => {
            let text = format!(
                "{{\"id\":\"chatcmpl-scripted-{index}\",\"choices\":[{{\"index\":0,\"message\":{{\"role\":\"assistant\",\"content\":\"cut her"
            );
            ([(header::CONTENT_TYPE, "application/json")], text).into_response()
        }
        ReplyBody::Truncated { content } => {
            let msg = json!({"role": "assistant", "content": content.unwrap_or_else(|| "this body is cut short".repeat(8))});
            let full = completion(model, index, msg, "stop", Some((1, 1))).to_string();
            let half = Bytes::from(full.as_bytes()[..full.len() / 2].to_vec());
            let chunks: Vec<Result<Bytes, std::io::Error>> =
                vec![Ok(half), Err(std::io::Error::other("scripted truncation"))];
            Response::builder()
                .status(StatusCode::OK)
                .header(header::CONTENT_TYPE, "application/json")
                .header(header::CONTENT_LENGTH, full.len())
                .body(Body::from_stream(futures::stream::iter(chunks)))
                .unwrap_or_else(|_| StatusCode::INTERNAL_SERVER_ERROR.into_response())
        }
        ReplyBody::Garbage { text } => (
            [(header::CONTENT_TYPE, "application/json")],
            text.unwrap_or_else(|| "\u{0}\u{1}<html>��GARBAGE}{][".to_string()),
        )
            .into_response(),
        ReplyBody::EchoHeaders => {
            let echoed: Vec<String> = headers
                .iter()
                .map(|(k, v)| format!("{}: {}", k, String::from_utf8_lossy(v.as_bytes())))
                .collect();
            (
                StatusCode::INTERNAL_SERVER_ERROR,
                format!("bad gateway; request headers were:\n{}", echoed.join("\n")),
            )
                .into_response()
        }
    }
}

async fn models(State(shared): State<Arc<Shared>>) -> Response {
    let owned_by = shared
        .script
        .owned_by
        .clone()
        .unwrap_or_else(|| "scripted".into());
    let ids = if shared.script.models.is_empty() {
        vec!["scripted".to_string()]
    } else {
        shared.script.models.clone()
    };
    let data: Vec<Value> = ids
        .iter()
        .map(|id| json!({"id": id, "object": "model", "created": 0, "owned_by": owned_by}))
        .collect();
    axum::Json(json!({"object": "list", "data": data})).into_response()
}

async fn recorded(State(shared): State<Arc<Shared>>) -> Response {
    let reqs = lock(&shared).requests.clone();
    axum::Json(json!({
        "requests": reqs,
        "max_in_flight": shared.max_in_flight.load(Ordering::SeqCst),
    }))
    .into_response()
}
