//! Typed errors, so callers can choose a fallback per kind (retry later, re-ask the model,
//! give up and plan safely).

use std::time::Duration;

use crate::config::{ConfigError, ServerFlavor};

/// Everything a call through [`crate::LlmClient`] can fail with. No variant ever holds the
/// API key: server text is redacted before it is stored.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LlmError {
    /// The configuration is invalid; names the field.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// `api_key_env` names a variable that is unset or empty.
    #[error("environment variable `{var}` (named by api_key_env) is not set or empty")]
    MissingApiKey {
        /// The variable's name.
        var: String,
    },
    /// One HTTP attempt ran past `request_timeout_s` and no retry was left.
    #[error("LLM request timed out after {after:?} ({attempts} attempt(s))")]
    Timeout {
        /// The per-attempt limit that fired.
        after: Duration,
        /// Attempts made.
        attempts: u32,
    },
    /// The whole call (queueing, attempts, backoff) ran past its deadline.
    #[error("LLM call deadline of {deadline:?} exceeded after {attempts} attempt(s){}", last_error.as_ref().map(|e| format!("; last error: {e}")).unwrap_or_default())]
    DeadlineExceeded {
        /// The deadline of the call.
        deadline: Duration,
        /// Attempts started.
        attempts: u32,
        /// The last attempt's error, if one finished.
        last_error: Option<String>,
    },
    /// The server answered with a non-success status.
    #[error("LLM server answered HTTP {status}: {body_excerpt}")]
    Http {
        /// HTTP status code.
        status: u16,
        /// The first bytes of the body (redacted), for the log and the trace.
        body_excerpt: String,
        /// Parsed `Retry-After`, when the server sent one.
        retry_after: Option<Duration>,
    },
    /// No connection could be made (refused, DNS, TLS).
    #[error("cannot reach the LLM server: {0}")]
    Connect(String),
    /// The connection broke while sending or reading (e.g. a truncated body).
    #[error("transport error talking to the LLM server: {0}")]
    Transport(String),
    /// The body is not a chat completion (malformed JSON, wrong shape, no choices).
    #[error("LLM protocol error: {0}")]
    Protocol(String),
    /// A tool call's `arguments` are not a JSON object; feed [`LlmError::feedback`] back.
    #[error("tool call `{tool}` (id {id}) has invalid JSON arguments: {reason}")]
    InvalidToolArguments {
        /// The tool call id (possibly synthesized).
        id: String,
        /// The function name.
        tool: String,
        /// Parser message.
        reason: String,
        /// The first characters of the raw arguments.
        raw_excerpt: String,
    },
    /// The content does not have the form the caller asked for.
    #[error("invalid LLM output: {0}")]
    InvalidOutput(String),
    /// The request asks for something this server flavour cannot do (e.g. a grammar on OpenAI).
    #[error("{what} is not supported by the {flavor:?} server flavour")]
    Unsupported {
        /// The flavour in effect.
        flavor: ServerFlavor,
        /// The feature.
        what: String,
    },
    /// The client was closed; no new calls are accepted.
    #[error("the LLM client is closed")]
    ConcurrencyClosed,
}

impl LlmError {
    /// Whether another attempt may succeed (429, 5xx, connection problems, attempt timeouts).
    pub fn is_retryable(&self) -> bool {
        match self {
            LlmError::Http { status, .. } => *status == 429 || (500..=599).contains(status),
            LlmError::Connect(_) | LlmError::Transport(_) | LlmError::Timeout { .. } => true,
            _ => false,
        }
    }

    /// Short stable name of the variant, for traces, metrics and `PlanResult.reason`.
    pub fn kind(&self) -> &'static str {
        match self {
            LlmError::Config(_) => "config",
            LlmError::MissingApiKey { .. } => "missing_api_key",
            LlmError::Timeout { .. } => "timeout",
            LlmError::DeadlineExceeded { .. } => "deadline_exceeded",
            LlmError::Http { .. } => "http",
            LlmError::Connect(_) => "connect",
            LlmError::Transport(_) => "transport",
            LlmError::Protocol(_) => "protocol",
            LlmError::InvalidToolArguments { .. } => "invalid_tool_arguments",
            LlmError::InvalidOutput(_) => "invalid_output",
            LlmError::Unsupported { .. } => "unsupported",
            LlmError::ConcurrencyClosed => "closed",
        }
    }

    /// For [`LlmError::InvalidToolArguments`]: the text of a `tool` message that tells the
    /// model what was wrong, so the caller can answer the call and let it try again.
    pub fn feedback(&self) -> Option<String> {
        match self {
            LlmError::InvalidToolArguments { tool, reason, .. } => Some(format!(
                "Error: the arguments of your call to `{tool}` are not a valid JSON object ({reason}). \
                 Call it again with arguments that are one JSON object matching the parameters schema."
            )),
            _ => None,
        }
    }
}

/// Cuts `text` to at most `max` bytes on a char boundary, marking the cut.
pub(crate) fn excerpt(text: &str, max: usize) -> String {
    if text.len() <= max {
        return text.to_string();
    }
    let mut end = max;
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    format!("{}... ({} bytes)", &text[..end], text.len())
}
