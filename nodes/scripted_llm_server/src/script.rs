//! The script format: rules matched against each chat request, each answering with a
//! list of replies (the last one repeats). Deserializes from YAML or JSON.

use std::time::Duration;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::FixtureError;

/// A whole script.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Script {
    /// Model ids `GET /v1/models` lists (default: `["scripted"]`).
    #[serde(default)]
    pub models: Vec<String>,
    /// `owned_by` of the listed models (default `"scripted"`); set `"vllm"`, `"me"`,
    /// `"library"` to impersonate a server for flavour detection.
    #[serde(default)]
    pub owned_by: Option<String>,
    /// Rules, tried in order; the first that matches and has hits left answers.
    #[serde(default)]
    pub rules: Vec<Rule>,
    /// Reply when no rule matches (default: HTTP 500 "no rule matched").
    #[serde(default)]
    pub default: Option<Reply>,
}

impl Script {
    /// A script with these rules.
    pub fn new(rules: Vec<Rule>) -> Self {
        Self {
            rules,
            ..Self::default()
        }
    }
    /// Parses YAML (JSON is accepted too, as YAML).
    pub fn from_yaml_str(text: &str) -> Result<Self, FixtureError> {
        serde_yaml::from_str(text).map_err(|e| FixtureError::Script(e.to_string()))
    }
    /// Parses JSON.
    pub fn from_json_str(text: &str) -> Result<Self, FixtureError> {
        serde_json::from_str(text).map_err(|e| FixtureError::Script(e.to_string()))
    }
    /// Reads a `.json` file as JSON, anything else as YAML.
    pub fn from_path(path: &std::path::Path) -> Result<Self, FixtureError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| FixtureError::Script(format!("{}: {e}", path.display())))?;
        if path.extension().is_some_and(|e| e == "json") {
            Self::from_json_str(&text)
        } else {
            Self::from_yaml_str(&text)
        }
    }
}

/// One rule: a condition and the replies it gives, in order.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rule {
    /// Name recorded with each request it answered.
    #[serde(default)]
    pub name: Option<String>,
    /// Condition; an empty one matches every request.
    #[serde(default)]
    pub when: Match,
    /// Replies for the 1st, 2nd, ... hit; the last repeats.
    pub replies: Vec<Reply>,
    /// After this many hits the rule no longer matches.
    #[serde(default)]
    pub max_hits: Option<u32>,
    /// Repeat the replies in a cycle instead of repeating the last one (e.g. a timeout
    /// every third request).
    #[serde(default)]
    pub cycle: bool,
}

impl Rule {
    /// A rule matching everything with one reply.
    pub fn new(name: &str, reply: Reply) -> Self {
        Self {
            name: Some(name.to_string()),
            when: Match::default(),
            replies: vec![reply],
            max_hits: None,
            cycle: false,
        }
    }
    /// Adds a reply for the next hit.
    pub fn then(mut self, reply: Reply) -> Self {
        self.replies.push(reply);
        self
    }
    /// Sets the condition.
    pub fn when(mut self, m: Match) -> Self {
        self.when = m;
        self
    }
    /// Cycles through the replies.
    pub fn cycle(mut self) -> Self {
        self.cycle = true;
        self
    }
    /// Limits the hits.
    pub fn max_hits(mut self, n: u32) -> Self {
        self.max_hits = Some(n);
        self
    }
}

/// Conditions on a request; all that are set must hold.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Match {
    /// Substring of some system or user message (a stage marker like `[stage:plan]`).
    #[serde(default)]
    pub marker: Option<String>,
    /// Substring of the last user message.
    #[serde(default)]
    pub last_user_contains: Option<String>,
    /// Regex the last user message matches.
    #[serde(default)]
    pub last_user_regex: Option<String>,
    /// Tool names that must all be offered.
    #[serde(default)]
    pub tools_include: Vec<String>,
    /// `true`: tools must be offered; `false`: none may be.
    #[serde(default)]
    pub has_tools: Option<bool>,
    /// Requested model.
    #[serde(default)]
    pub model: Option<String>,
    /// The last message has role `tool` (the model is being given tool results).
    #[serde(default)]
    pub after_tool_result: Option<bool>,
}

impl Match {
    /// Matches a marker substring in a system/user message.
    pub fn marker(m: &str) -> Self {
        Self {
            marker: Some(m.to_string()),
            ..Self::default()
        }
    }
}

/// A reply, optionally delayed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Reply {
    /// Wait this long before answering (the request counts as in flight meanwhile).
    #[serde(default)]
    pub delay_ms: u64,
    /// What to answer.
    #[serde(flatten)]
    pub body: ReplyBody,
}

/// One scripted tool call.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScriptedCall {
    /// Call id; omitted from the response when `None`.
    #[serde(default)]
    pub id: Option<String>,
    /// Function name.
    pub name: String,
    /// A string is sent verbatim (so invalid JSON can be scripted); anything else is
    /// serialized to a JSON string.
    pub arguments: Value,
}

/// What a reply sends.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ReplyBody {
    /// A normal text completion.
    Text {
        /// The content.
        content: String,
        /// `finish_reason` (default `stop`).
        #[serde(default)]
        finish_reason: Option<String>,
        /// Leave `usage` out of the response.
        #[serde(default)]
        omit_usage: bool,
    },
    /// An assistant message with tool calls (content null).
    ToolCalls {
        /// The calls.
        calls: Vec<ScriptedCall>,
        /// Send only the legacy `function_call` (first call) instead of `tool_calls`.
        #[serde(default)]
        legacy_function_call: bool,
        /// Leave `usage` out of the response.
        #[serde(default)]
        omit_usage: bool,
    },
    /// This exact JSON body with this status.
    Json {
        /// HTTP status (default 200).
        #[serde(default)]
        status: Option<u16>,
        /// The body.
        body: Value,
    },
    /// An HTTP error.
    Http {
        /// Status code, e.g. 429, 500, 503.
        status: u16,
        /// Body text (default: an OpenAI-style error object).
        #[serde(default)]
        body: Option<String>,
        /// `Retry-After` header value, verbatim (`"1"` or an HTTP-date).
        #[serde(default)]
        retry_after: Option<String>,
    },
    /// HTTP 200 with a JSON body cut in the middle (the HTTP message itself is complete).
    MalformedJson,
    /// A completion whose `Content-Length` promises more than is sent before the
    /// connection is aborted.
    Truncated {
        /// Content of the completion being cut.
        #[serde(default)]
        content: Option<String>,
    },
    /// HTTP 200 `application/json` whose body is not JSON at all.
    Garbage {
        /// The body (default: some binary-ish nonsense).
        #[serde(default)]
        text: Option<String>,
    },
    /// HTTP 500 whose body echoes every request header (a badly behaved proxy), to test
    /// that clients redact what servers echo.
    EchoHeaders,
    /// The naive motion plan an LLM often writes: straight ahead at the current speed,
    /// six waypoints 0.5 s apart, whatever is in the way. The speed is read from the
    /// request's last `Heading Speed: (d)` (the ego prompt; the reference's unit, metres
    /// per 0.5 s step), 0 without one.
    NaivePlan {
        /// Text frame of the waypoints: `paper` (x right, y forward; the default) or
        /// `rep103` (x forward, y left).
        #[serde(default)]
        frame: Option<String>,
    },
}

impl Reply {
    fn of(body: ReplyBody) -> Self {
        Self { delay_ms: 0, body }
    }
    /// A text completion.
    pub fn text(content: &str) -> Self {
        Self::of(ReplyBody::Text {
            content: content.to_string(),
            finish_reason: None,
            omit_usage: false,
        })
    }
    /// One tool call with these arguments (a `Value::String` is sent verbatim).
    pub fn tool_call(id: Option<&str>, name: &str, arguments: Value) -> Self {
        Self::of(ReplyBody::ToolCalls {
            calls: vec![ScriptedCall {
                id: id.map(str::to_string),
                name: name.to_string(),
                arguments,
            }],
            legacy_function_call: false,
            omit_usage: false,
        })
    }
    /// An HTTP error with the default error body.
    pub fn http(status: u16) -> Self {
        Self::of(ReplyBody::Http {
            status,
            body: None,
            retry_after: None,
        })
    }
    /// An HTTP error with a `Retry-After` header.
    pub fn http_retry_after(status: u16, retry_after: &str) -> Self {
        Self::of(ReplyBody::Http {
            status,
            body: None,
            retry_after: Some(retry_after.to_string()),
        })
    }
    /// Any reply body.
    pub fn body(body: ReplyBody) -> Self {
        Self::of(body)
    }
    /// Delays this reply.
    pub fn after(mut self, delay: Duration) -> Self {
        self.delay_ms = delay.as_millis() as u64;
        self
    }
}
