//! The client: one per endpoint, cheap to clone, shared by all tasks of a node.

use std::hash::{BuildHasher, Hasher};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use reqwest::header::{HeaderValue, AUTHORIZATION, CONTENT_TYPE, RETRY_AFTER};
use tokio::sync::{OnceCell, Semaphore};
use tracing::{debug, info, warn};

use crate::config::{LlmConfig, ServerFlavor};
use crate::error::{excerpt, LlmError};
use crate::secret::ApiKey;
use crate::types::{ChatRequest, ChatResponse};
use crate::wire;

/// Counters since the client was created. Snapshot with [`LlmClient::stats`]; the
/// difference of two snapshots ([`LlmStats::since`]) gives per-frame numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LlmStats {
    /// Logical calls started (`chat`).
    pub calls: u64,
    /// Calls that returned a response.
    pub succeeded: u64,
    /// Calls that returned an error.
    pub failed: u64,
    /// HTTP attempts made (calls + retries).
    pub attempts: u64,
    /// Prompt tokens reported by the server.
    pub prompt_tokens: u64,
    /// Completion tokens reported by the server.
    pub completion_tokens: u64,
    /// Successful calls whose response had no `usage` (their tokens count as 0).
    pub calls_without_usage: u64,
}

impl LlmStats {
    /// `self - earlier`, field by field.
    pub fn since(&self, earlier: &LlmStats) -> LlmStats {
        LlmStats {
            calls: self.calls - earlier.calls,
            succeeded: self.succeeded - earlier.succeeded,
            failed: self.failed - earlier.failed,
            attempts: self.attempts - earlier.attempts,
            prompt_tokens: self.prompt_tokens - earlier.prompt_tokens,
            completion_tokens: self.completion_tokens - earlier.completion_tokens,
            calls_without_usage: self.calls_without_usage - earlier.calls_without_usage,
        }
    }
}

#[derive(Default)]
struct Counters {
    calls: AtomicU64,
    succeeded: AtomicU64,
    failed: AtomicU64,
    attempts: AtomicU64,
    prompt_tokens: AtomicU64,
    completion_tokens: AtomicU64,
    calls_without_usage: AtomicU64,
}

struct Inner {
    cfg: LlmConfig,
    http: reqwest::Client,
    key: Option<ApiKey>,
    sem: Arc<Semaphore>,
    flavor: OnceCell<ServerFlavor>,
    chat_url: reqwest::Url,
    models_url: reqwest::Url,
    counters: Counters,
}

/// An OpenAI-compatible chat-completions client with retries, deadline, concurrency
/// limit and counters.
///
/// ```no_run
/// # async fn demo() -> Result<(), agent_driver_llm::LlmError> {
/// use agent_driver_llm::{ChatRequest, LlmClient, LlmConfig, Message};
/// let client = LlmClient::new(LlmConfig {
///     base_url: "http://127.0.0.1:8080/v1".into(),
///     model: "smollm2".into(),
///     ..LlmConfig::default()
/// })?;
/// let reply = client.chat(&ChatRequest::new(vec![Message::user("Hello")])).await?;
/// println!("{}", reply.text()?);
/// # Ok(()) }
/// ```
#[derive(Clone)]
pub struct LlmClient {
    inner: Arc<Inner>,
}

impl std::fmt::Debug for LlmClient {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LlmClient")
            .field("config", &self.inner.cfg)
            .field("api_key", &self.inner.key.as_ref().map(|_| "<redacted>"))
            .finish()
    }
}

struct Progress {
    attempts: u32,
    last_error: Option<String>,
}

impl LlmClient {
    /// Validates `cfg` and reads the key from the variable named by `api_key_env`.
    pub fn new(cfg: LlmConfig) -> Result<Self, LlmError> {
        cfg.validate()?;
        let key = if cfg.api_key_env.is_empty() {
            None
        } else {
            Some(
                ApiKey::from_env(&cfg.api_key_env).ok_or_else(|| LlmError::MissingApiKey {
                    var: cfg.api_key_env.clone(),
                })?,
            )
        };
        Self::with_api_key(cfg, key)
    }

    /// Like [`Self::new`] with an explicit key (tests, secrets from elsewhere).
    pub fn with_api_key(cfg: LlmConfig, key: Option<ApiKey>) -> Result<Self, LlmError> {
        cfg.validate()?;
        let base = cfg.base_url.trim_end_matches('/').to_string();
        let url = |tail: &str| {
            reqwest::Url::parse(&format!("{base}/{tail}")).map_err(|e| {
                LlmError::Config(crate::ConfigError {
                    field: "base_url".into(),
                    reason: e.to_string(),
                })
            })
        };
        let chat_url = url("chat/completions")?;
        let models_url = url("models")?;
        let host = chat_url
            .host_str()
            .unwrap_or_default()
            .trim_matches(|c| c == '[' || c == ']');
        let loopback = host == "localhost"
            || host
                .parse::<std::net::IpAddr>()
                .is_ok_and(|a| a.is_loopback());
        let mut builder = reqwest::Client::builder()
            .user_agent(concat!("agent_driver_llm/", env!("CARGO_PKG_VERSION")))
            .connect_timeout(cfg.request_timeout().min(Duration::from_secs(10)));
        if loopback {
            // A proxy from the environment must not intercept a local server.
            builder = builder.no_proxy();
        }
        let http = builder
            .build()
            .map_err(|e| LlmError::Connect(format!("cannot build the HTTP client: {e}")))?;
        Ok(Self {
            inner: Arc::new(Inner {
                sem: Arc::new(Semaphore::new(cfg.max_concurrency as usize)),
                cfg,
                http,
                key,
                flavor: OnceCell::new(),
                chat_url,
                models_url,
                counters: Counters::default(),
            }),
        })
    }

    /// The configuration in effect.
    pub fn config(&self) -> &LlmConfig {
        &self.inner.cfg
    }

    /// Counters since creation.
    pub fn stats(&self) -> LlmStats {
        let c = &self.inner.counters;
        let l = |a: &AtomicU64| a.load(Ordering::Relaxed);
        LlmStats {
            calls: l(&c.calls),
            succeeded: l(&c.succeeded),
            failed: l(&c.failed),
            attempts: l(&c.attempts),
            prompt_tokens: l(&c.prompt_tokens),
            completion_tokens: l(&c.completion_tokens),
            calls_without_usage: l(&c.calls_without_usage),
        }
    }

    /// Stops accepting calls: waiting and new calls fail with `ConcurrencyClosed`;
    /// calls already in flight finish.
    pub fn close(&self) {
        self.inner.sem.close();
    }

    /// The server flavour: the configured one, or detected once from `GET /models`.
    pub async fn flavor(&self) -> ServerFlavor {
        if self.inner.cfg.flavor != ServerFlavor::Auto {
            return self.inner.cfg.flavor;
        }
        let detected = self
            .inner
            .flavor
            .get_or_try_init(|| async {
                let host = self.inner.chat_url.host_str().unwrap_or_default();
                let flavor = if host == "api.openai.com" {
                    Some(ServerFlavor::Openai)
                } else if self.inner.chat_url.port() == Some(11434) {
                    Some(ServerFlavor::Ollama)
                } else {
                    wire::flavor_from_models(&self.get_json(self.inner.models_url.clone()).await?)
                };
                let resolved = flavor.unwrap_or(ServerFlavor::Openai);
                info!(flavor = ?resolved, recognised = flavor.is_some(), "LLM server flavour");
                Ok::<_, LlmError>(resolved)
            })
            .await;
        match detected {
            Ok(f) => *f,
            Err(e) => {
                // Not cached: a server that is still starting is asked again next call.
                warn!(error = %e, "cannot list models to detect the server flavour; assuming openai");
                ServerFlavor::Openai
            }
        }
    }

    /// Model ids the server lists (`GET /models`).
    pub async fn list_models(&self) -> Result<Vec<String>, LlmError> {
        let v = self.get_json(self.inner.models_url.clone()).await?;
        let data = v
            .get("data")
            .and_then(|d| d.as_array())
            .ok_or_else(|| LlmError::Protocol("models listing has no `data` array".into()))?;
        Ok(data
            .iter()
            .filter_map(|m| m.get("id").and_then(|i| i.as_str()).map(str::to_string))
            .collect())
    }

    /// One chat completion: waits for a concurrency slot, retries transient failures with
    /// backoff (honouring `Retry-After`), all within the call's deadline
    /// (`req.deadline` or `deadline_s`).
    pub async fn chat(&self, req: &ChatRequest) -> Result<ChatResponse, LlmError> {
        let c = &self.inner.counters;
        c.calls.fetch_add(1, Ordering::Relaxed);
        let started = Instant::now();
        let deadline_len = req.deadline.unwrap_or_else(|| self.inner.cfg.deadline());
        let deadline = tokio::time::Instant::from_std(started + deadline_len);
        let mut progress = Progress {
            attempts: 0,
            last_error: None,
        };
        let outcome =
            tokio::time::timeout_at(deadline, self.chat_inner(req, deadline, &mut progress)).await;
        let result = match outcome {
            Ok(r) => r,
            Err(_) => Err(LlmError::DeadlineExceeded {
                deadline: deadline_len,
                attempts: progress.attempts,
                last_error: progress.last_error.clone(),
            }),
        };
        c.attempts
            .fetch_add(u64::from(progress.attempts), Ordering::Relaxed);
        match result {
            Ok(done) => {
                c.succeeded.fetch_add(1, Ordering::Relaxed);
                match done.usage {
                    Some(u) => {
                        c.prompt_tokens
                            .fetch_add(u.prompt_tokens, Ordering::Relaxed);
                        c.completion_tokens
                            .fetch_add(u.completion_tokens, Ordering::Relaxed);
                    }
                    None => {
                        c.calls_without_usage.fetch_add(1, Ordering::Relaxed);
                    }
                }
                let resp = ChatResponse {
                    id: done.id,
                    model: done.model,
                    content: done.content,
                    tool_calls: done.tool_calls,
                    finish_reason: done.finish_reason,
                    usage: done.usage,
                    attempts: progress.attempts,
                    latency: started.elapsed(),
                };
                info!(
                    attempts = resp.attempts,
                    latency_ms = resp.latency.as_millis() as u64,
                    prompt_tokens = resp.usage.map(|u| u.prompt_tokens),
                    completion_tokens = resp.usage.map(|u| u.completion_tokens),
                    tool_calls = resp.tool_calls.len(),
                    "LLM call done"
                );
                Ok(resp)
            }
            Err(e) => {
                c.failed.fetch_add(1, Ordering::Relaxed);
                warn!(error = %e, kind = e.kind(), attempts = progress.attempts, "LLM call failed");
                Err(e)
            }
        }
    }

    async fn chat_inner(
        &self,
        req: &ChatRequest,
        deadline: tokio::time::Instant,
        progress: &mut Progress,
    ) -> Result<wire::Completion, LlmError> {
        let _permit = self
            .inner
            .sem
            .clone()
            .acquire_owned()
            .await
            .map_err(|_| LlmError::ConcurrencyClosed)?;
        let flavor = self.flavor().await;
        let body = wire::build_body(req, &self.inner.cfg.model, flavor)?;
        let bytes = serde_json::to_vec(&body)
            .map_err(|e| LlmError::InvalidOutput(format!("cannot encode the request: {e}")))?;
        let max_retries = self.inner.cfg.max_retries;
        for retry in 0..=max_retries {
            progress.attempts += 1;
            debug!(
                attempt = progress.attempts,
                ?flavor,
                messages = req.messages.len(),
                tools = req.tools.len(),
                body_bytes = bytes.len(),
                "LLM request"
            );
            let err = match self.attempt(bytes.clone()).await {
                Ok(done) => return Ok(done),
                Err(e) => e,
            };
            let err = match err {
                LlmError::Timeout { after, .. } => LlmError::Timeout {
                    after,
                    attempts: progress.attempts,
                },
                other => other,
            };
            progress.last_error = Some(err.to_string());
            if !err.is_retryable() || retry == max_retries {
                return Err(err);
            }
            let delay = match &err {
                LlmError::Http {
                    retry_after: Some(d),
                    ..
                } => *d,
                _ => self.backoff(retry),
            };
            if tokio::time::Instant::now() + delay >= deadline {
                // Waiting would cross the deadline: fail now with the real cause.
                return Err(err);
            }
            warn!(error = %err, retry = retry + 1, delay_ms = delay.as_millis() as u64, "LLM attempt failed; retrying");
            tokio::time::sleep(delay).await;
        }
        unreachable!("the loop returns on its last iteration")
    }

    fn backoff(&self, retry: u32) -> Duration {
        let cfg = &self.inner.cfg;
        let base = (cfg.backoff_initial_s * 2f64.powi(retry.min(30) as i32)).min(cfg.backoff_max_s);
        // Jitter in [0.5, 1.0) so clients that failed together do not retry together.
        // RandomState is randomly seeded per process, enough for jitter without a rand dep.
        let mut h = std::collections::hash_map::RandomState::new().build_hasher();
        h.write_u32(retry);
        let unit = (h.finish() >> 11) as f64 / (1u64 << 53) as f64;
        Duration::from_secs_f64(base * (0.5 + 0.5 * unit))
    }

    fn authorized(&self, rb: reqwest::RequestBuilder) -> Result<reqwest::RequestBuilder, LlmError> {
        let Some(key) = &self.inner.key else {
            return Ok(rb);
        };
        let mut value =
            HeaderValue::from_str(&format!("Bearer {}", key.expose())).map_err(|_| {
                LlmError::Config(crate::ConfigError {
                    field: "api_key_env".into(),
                    reason: "the key contains characters not allowed in an HTTP header".into(),
                })
            })?;
        // Keeps the value out of HTTP/2 header tables and hyper's debug output.
        value.set_sensitive(true);
        Ok(rb.header(AUTHORIZATION, value))
    }

    fn redact(&self, text: String) -> String {
        match &self.inner.key {
            Some(k) => k.redact(&text),
            None => text,
        }
    }

    fn transport_error(&self, e: reqwest::Error, reading_body: bool) -> LlmError {
        // reqwest's Display hides the cause; the chain says e.g. "connection refused".
        let mut msg = e.to_string();
        let mut src = std::error::Error::source(&e);
        while let Some(s) = src {
            msg.push_str(": ");
            msg.push_str(&s.to_string());
            src = s.source();
        }
        let msg = self.redact(msg);
        if e.is_timeout() {
            LlmError::Timeout {
                after: self.inner.cfg.request_timeout(),
                attempts: 1,
            }
        } else if e.is_connect() && !reading_body {
            LlmError::Connect(msg)
        } else {
            LlmError::Transport(msg)
        }
    }

    async fn attempt(&self, body: Vec<u8>) -> Result<wire::Completion, LlmError> {
        let timeout = self.inner.cfg.request_timeout();
        let fut = async {
            let rb = self
                .inner
                .http
                .post(self.inner.chat_url.clone())
                .header(CONTENT_TYPE, "application/json")
                .body(body);
            let resp = self
                .authorized(rb)?
                .send()
                .await
                .map_err(|e| self.transport_error(e, false))?;
            let status = resp.status();
            let retry_after = resp
                .headers()
                .get(RETRY_AFTER)
                .and_then(|v| v.to_str().ok())
                .and_then(parse_retry_after);
            let bytes = resp
                .bytes()
                .await
                .map_err(|e| self.transport_error(e, true))?;
            if !status.is_success() {
                let text = String::from_utf8_lossy(&bytes);
                return Err(LlmError::Http {
                    status: status.as_u16(),
                    body_excerpt: self.redact(excerpt(text.trim(), 500)),
                    retry_after,
                });
            }
            wire::parse_completion(&bytes).map_err(|e| match e {
                LlmError::Protocol(m) => LlmError::Protocol(self.redact(m)),
                other => other,
            })
        };
        match tokio::time::timeout(timeout, fut).await {
            Ok(r) => r,
            Err(_) => Err(LlmError::Timeout {
                after: timeout,
                attempts: 1,
            }),
        }
    }

    async fn get_json(&self, url: reqwest::Url) -> Result<serde_json::Value, LlmError> {
        let fut = async {
            let resp = self
                .authorized(self.inner.http.get(url))?
                .send()
                .await
                .map_err(|e| self.transport_error(e, false))?;
            let status = resp.status();
            let bytes = resp
                .bytes()
                .await
                .map_err(|e| self.transport_error(e, true))?;
            let text = String::from_utf8_lossy(&bytes);
            if !status.is_success() {
                return Err(LlmError::Http {
                    status: status.as_u16(),
                    body_excerpt: self.redact(excerpt(text.trim(), 500)),
                    retry_after: None,
                });
            }
            serde_json::from_slice(&bytes).map_err(|e| {
                LlmError::Protocol(self.redact(format!("not JSON ({e}): {}", excerpt(&text, 300))))
            })
        };
        let timeout = self.inner.cfg.request_timeout();
        tokio::time::timeout(timeout, fut)
            .await
            .unwrap_or(Err(LlmError::Timeout {
                after: timeout,
                attempts: 1,
            }))
    }
}

/// Parses `Retry-After`: delta-seconds (`"2"`, `"1.5"` from some proxies) or an HTTP-date.
pub fn parse_retry_after(value: &str) -> Option<Duration> {
    let v = value.trim();
    if let Ok(secs) = v.parse::<f64>() {
        return (secs.is_finite() && secs >= 0.0).then(|| Duration::from_secs_f64(secs));
    }
    let when = httpdate::parse_http_date(v).ok()?;
    Some(
        when.duration_since(SystemTime::now())
            .unwrap_or(Duration::ZERO),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn retry_after_seconds_and_dates() {
        assert_eq!(parse_retry_after(" 3 "), Some(Duration::from_secs(3)));
        assert_eq!(parse_retry_after("0.25"), Some(Duration::from_millis(250)));
        assert_eq!(parse_retry_after("-1"), None);
        assert_eq!(parse_retry_after("soon"), None);
        let later = SystemTime::now() + Duration::from_secs(30);
        let d = parse_retry_after(&httpdate::fmt_http_date(later)).unwrap();
        assert!(
            d > Duration::from_secs(28) && d <= Duration::from_secs(30),
            "{d:?}"
        );
        assert_eq!(
            parse_retry_after("Wed, 21 Oct 2015 07:28:00 GMT"),
            Some(Duration::ZERO)
        );
    }

    #[test]
    fn backoff_doubles_within_jitter_and_caps() {
        let client = LlmClient::with_api_key(
            LlmConfig {
                model: "m".into(),
                backoff_initial_s: 1.0,
                backoff_max_s: 4.0,
                ..LlmConfig::default()
            },
            None,
        )
        .unwrap();
        for (retry, base) in [(0u32, 1.0f64), (1, 2.0), (2, 4.0), (5, 4.0)] {
            let d = client.backoff(retry).as_secs_f64();
            assert!(d >= base * 0.5 && d < base, "retry {retry}: {d}");
        }
    }

    #[test]
    fn missing_key_variable_is_named_not_leaked() {
        let e = LlmClient::new(LlmConfig {
            model: "m".into(),
            api_key_env: "AGENT_DRIVER_TEST_SURELY_UNSET_KEY".into(),
            ..LlmConfig::default()
        })
        .unwrap_err();
        assert_eq!(e.kind(), "missing_api_key");
        assert!(e.to_string().contains("AGENT_DRIVER_TEST_SURELY_UNSET_KEY"));
    }
}
