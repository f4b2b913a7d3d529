//! The request and response model the callers use, independent of any server's JSON.

use std::time::Duration;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::error::{excerpt, LlmError};

/// Who speaks a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// Instructions.
    System,
    /// The caller's turn.
    User,
    /// The model's turn (text and/or tool calls).
    Assistant,
    /// A tool's result, answering one tool call by id.
    Tool,
}

/// One chat message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Message {
    /// Speaker.
    pub role: Role,
    /// Text; `None` only for an assistant turn that carries tool calls.
    pub content: Option<String>,
    /// Tool calls of an assistant turn.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub tool_calls: Vec<ToolCall>,
    /// For `Role::Tool`: the id of the call this answers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tool_call_id: Option<String>,
}

impl Message {
    fn text(role: Role, content: impl Into<String>) -> Self {
        Self {
            role,
            content: Some(content.into()),
            tool_calls: Vec::new(),
            tool_call_id: None,
        }
    }
    /// A system message.
    pub fn system(content: impl Into<String>) -> Self {
        Self::text(Role::System, content)
    }
    /// A user message.
    pub fn user(content: impl Into<String>) -> Self {
        Self::text(Role::User, content)
    }
    /// An assistant text message.
    pub fn assistant(content: impl Into<String>) -> Self {
        Self::text(Role::Assistant, content)
    }
    /// An assistant turn that made these tool calls (to replay a conversation).
    pub fn assistant_tool_calls(content: Option<String>, calls: Vec<ToolCall>) -> Self {
        Self {
            role: Role::Assistant,
            content,
            tool_calls: calls,
            tool_call_id: None,
        }
    }
    /// A tool result answering the call `call_id`.
    pub fn tool_result(call_id: impl Into<String>, content: impl Into<String>) -> Self {
        Self {
            role: Role::Tool,
            content: Some(content.into()),
            tool_calls: Vec::new(),
            tool_call_id: Some(call_id.into()),
        }
    }
}

/// A function the model may call, with a JSON Schema for its parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tool {
    /// Function name (`[a-zA-Z0-9_-]+`).
    pub name: String,
    /// What it does, for the model.
    pub description: String,
    /// JSON Schema of the arguments object.
    pub parameters: Value,
}

impl Tool {
    /// Builds a tool from OpenAI's `{"type":"function","function":{...}}` form or the bare
    /// `{"name","description","parameters"}` form (what `ListTools` returns).
    pub fn from_openai_json(v: &Value) -> Result<Self, LlmError> {
        let f = v.get("function").unwrap_or(v);
        let name = f
            .get("name")
            .and_then(Value::as_str)
            .filter(|n| !n.is_empty())
            .ok_or_else(|| LlmError::InvalidOutput("tool schema without a name".into()))?;
        Ok(Tool {
            name: name.to_string(),
            description: f
                .get("description")
                .and_then(Value::as_str)
                .unwrap_or_default()
                .to_string(),
            parameters: f
                .get("parameters")
                .cloned()
                .unwrap_or_else(|| serde_json::json!({"type": "object", "properties": {}})),
        })
    }
}

/// Whether and which tool the model must call.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum ToolChoice {
    /// The model decides (`"auto"`).
    #[default]
    Auto,
    /// No tool call (`"none"`).
    None,
    /// Some tool call (`"required"`; llama-cpp-python fails on it, see docs).
    Required,
    /// This function, forced.
    Function(String),
}

/// One tool call the model made. `arguments` is kept raw: parse it with
/// [`ToolCall::parse_arguments`], whose error the caller can feed back to the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ToolCall {
    /// Call id; synthesized (`call_<n>`) when the server sent none.
    pub id: String,
    /// Function name.
    pub name: String,
    /// The arguments as the server sent them (a JSON string, normally an object).
    pub arguments: String,
}

impl ToolCall {
    /// Parses the arguments as a JSON object (empty text counts as `{}`).
    pub fn parse_arguments(&self) -> Result<serde_json::Map<String, Value>, LlmError> {
        let raw = self.arguments.trim();
        if raw.is_empty() {
            return Ok(serde_json::Map::new());
        }
        match serde_json::from_str::<Value>(raw) {
            Ok(Value::Object(m)) => Ok(m),
            Ok(other) => {
                Err(self.invalid(format!("expected a JSON object, got {}", json_kind(&other))))
            }
            Err(e) => Err(self.invalid(e.to_string())),
        }
    }

    /// Parses the arguments into `T`; shape errors become [`LlmError::InvalidToolArguments`].
    pub fn parse_arguments_as<T: DeserializeOwned>(&self) -> Result<T, LlmError> {
        let map = self.parse_arguments()?;
        serde_json::from_value(Value::Object(map)).map_err(|e| self.invalid(e.to_string()))
    }

    fn invalid(&self, reason: String) -> LlmError {
        LlmError::InvalidToolArguments {
            id: self.id.clone(),
            tool: self.name.clone(),
            reason,
            raw_excerpt: excerpt(&self.arguments, 200),
        }
    }
}

fn json_kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// Constrained decoding: makes the output parseable by construction where the server can.
/// Mapped per [`crate::ServerFlavor`] (see `docs/llm.md`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub enum Constraint {
    /// Free text.
    #[default]
    None,
    /// The content must be JSON matching this schema.
    JsonSchema(Value),
    /// The content must match this GBNF grammar (llama.cpp) / Lark-EBNF (vLLM per backend).
    Grammar(String),
}

/// One chat-completions request.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ChatRequest {
    /// The conversation.
    pub messages: Vec<Message>,
    /// Functions offered.
    pub tools: Vec<Tool>,
    /// Tool policy; only sent when `tools` is non-empty.
    pub tool_choice: ToolChoice,
    /// `response_format: {"type":"json_object"}`; ignored when `constraint` is a schema.
    pub json_mode: bool,
    /// Constrained decoding.
    pub constraint: Constraint,
    /// Sampling temperature.
    pub temperature: Option<f64>,
    /// Output token cap.
    pub max_tokens: Option<u32>,
    /// Sampling seed, for servers that honour it.
    pub seed: Option<i64>,
    /// Stop sequences.
    pub stop: Vec<String>,
    /// Overrides the configured model.
    pub model: Option<String>,
    /// Overrides the configured total deadline (e.g. a planner stage's own deadline).
    pub deadline: Option<Duration>,
}

impl ChatRequest {
    /// A request with these messages and defaults elsewhere.
    pub fn new(messages: Vec<Message>) -> Self {
        Self {
            messages,
            ..Self::default()
        }
    }
}

/// Token counts the server reported for one call.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Usage {
    /// Prompt tokens.
    pub prompt_tokens: u64,
    /// Generated tokens.
    pub completion_tokens: u64,
}

/// Why generation stopped.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum FinishReason {
    /// Natural end or stop sequence.
    Stop,
    /// `max_tokens` reached: the content may be cut.
    Length,
    /// The model called tools.
    ToolCalls,
    /// Content filter.
    ContentFilter,
    /// Anything else, verbatim.
    Other(String),
}

impl FinishReason {
    pub(crate) fn parse(s: &str) -> Self {
        match s {
            "stop" | "eos" => FinishReason::Stop,
            "length" => FinishReason::Length,
            "tool_calls" | "function_call" => FinishReason::ToolCalls,
            "content_filter" => FinishReason::ContentFilter,
            other => FinishReason::Other(other.to_string()),
        }
    }
}

/// The first choice of a chat completion, normalised across servers.
#[derive(Debug, Clone, PartialEq)]
pub struct ChatResponse {
    /// Completion id, if sent.
    pub id: Option<String>,
    /// Model that answered, if sent.
    pub model: Option<String>,
    /// Text content (`None` when absent or null).
    pub content: Option<String>,
    /// Tool calls (from `tool_calls`, or the legacy `function_call`).
    pub tool_calls: Vec<ToolCall>,
    /// Why it stopped, if sent.
    pub finish_reason: Option<FinishReason>,
    /// Token counts; `None` when the server sent no `usage`.
    pub usage: Option<Usage>,
    /// HTTP attempts this call took (1 = no retry).
    pub attempts: u32,
    /// Wall time of the call including queueing and retries.
    pub latency: Duration,
}

impl ChatResponse {
    /// The content, or [`LlmError::InvalidOutput`] when there is none.
    pub fn text(&self) -> Result<&str, LlmError> {
        self.content
            .as_deref()
            .ok_or_else(|| LlmError::InvalidOutput("the reply has no text content".into()))
    }

    /// The content parsed as JSON (tolerating a ```json fence some models add).
    pub fn json(&self) -> Result<Value, LlmError> {
        let text = self.text()?;
        let body = strip_code_fence(text);
        serde_json::from_str(body).map_err(|e| {
            LlmError::InvalidOutput(format!("content is not JSON ({e}): {}", excerpt(text, 200)))
        })
    }

    /// The content parsed as JSON into `T`.
    pub fn json_as<T: DeserializeOwned>(&self) -> Result<T, LlmError> {
        serde_json::from_value(self.json()?)
            .map_err(|e| LlmError::InvalidOutput(format!("content JSON has the wrong shape: {e}")))
    }
}

fn strip_code_fence(text: &str) -> &str {
    let t = text.trim();
    if let Some(rest) = t.strip_prefix("```") {
        let rest = rest.strip_prefix("json").unwrap_or(rest);
        if let Some(inner) = rest.strip_suffix("```") {
            return inner.trim();
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    fn call(args: &str) -> ToolCall {
        ToolCall {
            id: "c1".into(),
            name: "get_objects".into(),
            arguments: args.into(),
        }
    }

    #[test]
    fn arguments_parse_or_give_typed_feedback() {
        assert_eq!(call(" { \"k\": 3 } ").parse_arguments().unwrap()["k"], 3);
        assert!(call("").parse_arguments().unwrap().is_empty());
        for bad in ["{\"k\": ", "[1,2]", "\"x\"", "nonsense"] {
            let e = call(bad).parse_arguments().unwrap_err();
            assert_eq!(e.kind(), "invalid_tool_arguments", "{bad}");
            assert!(e.feedback().unwrap().contains("get_objects"));
        }
        #[derive(Debug, Deserialize)]
        struct A {
            #[allow(dead_code)]
            k: u32,
        }
        let e = call("{\"k\": -1}").parse_arguments_as::<A>().unwrap_err();
        assert!(matches!(e, LlmError::InvalidToolArguments { .. }), "{e}");
    }

    #[test]
    fn json_content_tolerates_fences() {
        let mut r = ChatResponse {
            id: None,
            model: None,
            content: Some("```json\n{\"a\": 1}\n```".into()),
            tool_calls: vec![],
            finish_reason: None,
            usage: None,
            attempts: 1,
            latency: Duration::ZERO,
        };
        assert_eq!(r.json().unwrap()["a"], 1);
        r.content = Some("{oops".into());
        assert_eq!(r.json().unwrap_err().kind(), "invalid_output");
        r.content = None;
        assert_eq!(r.text().unwrap_err().kind(), "invalid_output");
    }
}
