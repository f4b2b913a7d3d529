//! The JSON that goes over the wire: request bodies per server flavour and a tolerant
//! parser for the chat-completion bodies real servers send.

use std::sync::atomic::{AtomicU64, Ordering};

use serde_json::{json, Map, Value};

use crate::config::ServerFlavor;
use crate::error::{excerpt, LlmError};
use crate::types::{ChatRequest, Constraint, FinishReason, Role, ToolCall, ToolChoice, Usage};

/// What the parser extracts from one completion body.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Completion {
    pub id: Option<String>,
    pub model: Option<String>,
    pub content: Option<String>,
    pub tool_calls: Vec<ToolCall>,
    pub finish_reason: Option<FinishReason>,
    pub usage: Option<Usage>,
}

/// Builds the request body. `flavor` must already be resolved (not `Auto`).
pub(crate) fn build_body(
    req: &ChatRequest,
    default_model: &str,
    flavor: ServerFlavor,
) -> Result<Value, LlmError> {
    let mut body = Map::new();
    body.insert(
        "model".into(),
        json!(req.model.as_deref().unwrap_or(default_model)),
    );
    let messages: Vec<Value> = req.messages.iter().map(message_json).collect();
    body.insert("messages".into(), Value::Array(messages));

    if !req.tools.is_empty() {
        let tools: Vec<Value> = req
            .tools
            .iter()
            .map(|t| {
                json!({"type": "function", "function": {
                    "name": t.name, "description": t.description, "parameters": t.parameters}})
            })
            .collect();
        body.insert("tools".into(), Value::Array(tools));
        let choice = match &req.tool_choice {
            ToolChoice::Auto => json!("auto"),
            ToolChoice::None => json!("none"),
            ToolChoice::Required => json!("required"),
            ToolChoice::Function(name) => {
                if !req.tools.iter().any(|t| &t.name == name) {
                    return Err(LlmError::InvalidOutput(format!(
                        "tool_choice forces `{name}`, which is not among the offered tools"
                    )));
                }
                json!({"type": "function", "function": {"name": name}})
            }
        };
        body.insert("tool_choice".into(), choice);
    }
    if let Some(t) = req.temperature {
        body.insert("temperature".into(), json!(t));
    }
    if let Some(m) = req.max_tokens {
        body.insert("max_tokens".into(), json!(m));
    }
    if let Some(s) = req.seed {
        body.insert("seed".into(), json!(s));
    }
    if !req.stop.is_empty() {
        body.insert("stop".into(), json!(req.stop));
    }

    match (&req.constraint, flavor) {
        (Constraint::None, _) => {
            if req.json_mode {
                body.insert("response_format".into(), json!({"type": "json_object"}));
            }
        }
        (Constraint::JsonSchema(schema), ServerFlavor::Llamacpp) => {
            // Both llama-server and llama-cpp-python accept this form; llama-cpp-python
            // rejects OpenAI's `json_schema` type with HTTP 500.
            body.insert(
                "response_format".into(),
                json!({"type": "json_object", "schema": schema}),
            );
        }
        (Constraint::JsonSchema(schema), ServerFlavor::Vllm) => {
            body.insert("guided_json".into(), schema.clone());
        }
        (Constraint::JsonSchema(schema), _) => {
            body.insert(
                "response_format".into(),
                json!({"type": "json_schema",
                       "json_schema": {"name": "output", "schema": schema, "strict": true}}),
            );
        }
        (Constraint::Grammar(g), ServerFlavor::Llamacpp) => {
            body.insert("grammar".into(), json!(g));
        }
        (Constraint::Grammar(g), ServerFlavor::Vllm) => {
            body.insert("guided_grammar".into(), json!(g));
        }
        (Constraint::Grammar(_), other) => {
            return Err(LlmError::Unsupported {
                flavor: other,
                what: "grammar-constrained decoding".into(),
            })
        }
    }
    Ok(Value::Object(body))
}

fn message_json(m: &crate::types::Message) -> Value {
    let role = match m.role {
        Role::System => "system",
        Role::User => "user",
        Role::Assistant => "assistant",
        Role::Tool => "tool",
    };
    let mut o = Map::new();
    o.insert("role".into(), json!(role));
    // Always a string: llama-cpp-python rejects `content: null` on assistant turns with
    // tool calls (HTTP 500), and every other server accepts "" there.
    o.insert("content".into(), json!(m.content.as_deref().unwrap_or("")));
    if !m.tool_calls.is_empty() {
        let calls: Vec<Value> = m
            .tool_calls
            .iter()
            .map(|c| {
                json!({"id": c.id, "type": "function",
                       "function": {"name": c.name, "arguments": c.arguments}})
            })
            .collect();
        o.insert("tool_calls".into(), Value::Array(calls));
    }
    if let Some(id) = &m.tool_call_id {
        o.insert("tool_call_id".into(), json!(id));
    }
    Value::Object(o)
}

static SYNTH_IDS: AtomicU64 = AtomicU64::new(0);

/// Parses a (non-streaming) chat-completion body; any shape problem is a `Protocol` error
/// with an excerpt of the body.
pub(crate) fn parse_completion(bytes: &[u8]) -> Result<Completion, LlmError> {
    let text = String::from_utf8_lossy(bytes);
    let v: Value = serde_json::from_slice(bytes).map_err(|e| {
        LlmError::Protocol(format!(
            "response is not JSON ({e}): {}",
            excerpt(&text, 300)
        ))
    })?;
    let proto = |what: &str| LlmError::Protocol(format!("{what}: {}", excerpt(&text, 300)));
    let obj = v
        .as_object()
        .ok_or_else(|| proto("response is not a JSON object"))?;
    if let (Some(err), None) = (obj.get("error"), obj.get("choices")) {
        let msg = err
            .get("message")
            .and_then(Value::as_str)
            .map(str::to_string)
            .unwrap_or_else(|| err.to_string());
        return Err(LlmError::Protocol(format!(
            "server reported an error: {}",
            excerpt(&msg, 300)
        )));
    }
    let choice = obj
        .get("choices")
        .and_then(Value::as_array)
        .and_then(|c| c.first())
        .ok_or_else(|| proto("response has no choices"))?;
    let message = choice
        .get("message")
        .and_then(Value::as_object)
        .ok_or_else(|| proto("first choice has no message object"))?;

    let content = match message.get("content") {
        None | Some(Value::Null) => None,
        Some(Value::String(s)) => Some(s.clone()),
        // Content-part arrays: [{"type":"text","text":"..."}].
        Some(Value::Array(parts)) => Some(
            parts
                .iter()
                .filter_map(|p| p.get("text").and_then(Value::as_str))
                .collect::<String>(),
        ),
        Some(_) => return Err(proto("message content is neither text nor null")),
    };

    let batch = SYNTH_IDS.fetch_add(1, Ordering::Relaxed);
    let mut tool_calls = Vec::new();
    match message.get("tool_calls") {
        None | Some(Value::Null) => {}
        Some(Value::Array(calls)) => {
            for (i, c) in calls.iter().enumerate() {
                tool_calls.push(
                    parse_tool_call(c, batch, i)
                        .ok_or_else(|| proto(&format!("tool call {i} has no function name")))?,
                );
            }
        }
        Some(_) => return Err(proto("message tool_calls is not an array")),
    }
    // Legacy single `function_call` (older servers; llama-cpp-python sends both forms).
    if tool_calls.is_empty() {
        if let Some(fc) = message.get("function_call").filter(|f| f.is_object()) {
            let wrapped = json!({"function": fc});
            tool_calls.push(
                parse_tool_call(&wrapped, batch, 0)
                    .ok_or_else(|| proto("function_call has no name"))?,
            );
        }
    }

    let usage = obj.get("usage").and_then(Value::as_object).map(|u| Usage {
        prompt_tokens: u.get("prompt_tokens").and_then(Value::as_u64).unwrap_or(0),
        completion_tokens: u
            .get("completion_tokens")
            .and_then(Value::as_u64)
            .unwrap_or(0),
    });
    Ok(Completion {
        id: obj.get("id").and_then(Value::as_str).map(str::to_string),
        model: obj.get("model").and_then(Value::as_str).map(str::to_string),
        content,
        tool_calls,
        finish_reason: choice
            .get("finish_reason")
            .and_then(Value::as_str)
            .map(FinishReason::parse),
        usage,
    })
}

fn parse_tool_call(c: &Value, batch: u64, index: usize) -> Option<ToolCall> {
    let f = c.get("function")?;
    // llama-cpp-python's chatml-function-calling returns names like "get_weather:".
    let name = f
        .get("name")?
        .as_str()?
        .trim()
        .trim_end_matches(':')
        .trim()
        .to_string();
    if name.is_empty() {
        return None;
    }
    let arguments = match f.get("arguments") {
        None | Some(Value::Null) => String::new(),
        Some(Value::String(s)) => s.clone(),
        // Some servers (older Ollama) send the arguments as an object, not a string.
        Some(other) => other.to_string(),
    };
    let id = c
        .get("id")
        .and_then(Value::as_str)
        .filter(|s| !s.is_empty())
        .map(str::to_string)
        .unwrap_or_else(|| format!("call_synth_{batch}_{index}"));
    Some(ToolCall {
        id,
        name,
        arguments,
    })
}

/// Guesses the flavour from `GET /models` (`owned_by` of the models); `None` if unknown.
pub(crate) fn flavor_from_models(v: &Value) -> Option<ServerFlavor> {
    let owners: Vec<&str> = v
        .get("data")?
        .as_array()?
        .iter()
        .filter_map(|m| m.get("owned_by").and_then(Value::as_str))
        .collect();
    owners.iter().find_map(|o| match *o {
        "vllm" => Some(ServerFlavor::Vllm),
        // llama-server says "llamacpp"; llama-cpp-python says "me".
        "llamacpp" | "me" => Some(ServerFlavor::Llamacpp),
        "library" | "ollama" => Some(ServerFlavor::Ollama),
        "openai" | "system" | "openai-internal" => Some(ServerFlavor::Openai),
        _ => None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::{Message, Tool};

    fn tool() -> Tool {
        Tool {
            name: "get_weather".into(),
            description: "d".into(),
            parameters: json!({"type": "object", "properties": {"city": {"type": "string"}}}),
        }
    }

    #[test]
    fn assistant_tool_call_turn_sends_empty_string_content() {
        let call = ToolCall {
            id: "c1".into(),
            name: "get_weather".into(),
            arguments: "{}".into(),
        };
        let req = ChatRequest::new(vec![
            Message::user("hi"),
            Message::assistant_tool_calls(None, vec![call]),
            Message::tool_result("c1", "sunny"),
        ]);
        let b = build_body(&req, "m", ServerFlavor::Llamacpp).unwrap();
        assert_eq!(b["messages"][1]["content"], "");
        assert_eq!(
            b["messages"][1]["tool_calls"][0]["function"]["name"],
            "get_weather"
        );
        assert_eq!(b["messages"][2]["role"], "tool");
        assert_eq!(b["messages"][2]["tool_call_id"], "c1");
        assert!(b.get("tools").is_none() && b.get("tool_choice").is_none());
    }

    #[test]
    fn constraint_maps_per_flavor() {
        let schema = json!({"type": "object"});
        let mut req = ChatRequest::new(vec![Message::user("x")]);
        req.constraint = Constraint::JsonSchema(schema.clone());
        let l = build_body(&req, "m", ServerFlavor::Llamacpp).unwrap();
        assert_eq!(
            l["response_format"],
            json!({"type": "json_object", "schema": schema})
        );
        let v = build_body(&req, "m", ServerFlavor::Vllm).unwrap();
        assert_eq!(v["guided_json"], schema);
        assert!(v.get("response_format").is_none());
        for f in [ServerFlavor::Openai, ServerFlavor::Ollama] {
            let o = build_body(&req, "m", f).unwrap();
            assert_eq!(o["response_format"]["type"], "json_schema");
            assert_eq!(o["response_format"]["json_schema"]["schema"], schema);
        }
        req.constraint = Constraint::Grammar("root ::= \"a\"".into());
        assert_eq!(
            build_body(&req, "m", ServerFlavor::Llamacpp).unwrap()["grammar"],
            "root ::= \"a\""
        );
        assert_eq!(
            build_body(&req, "m", ServerFlavor::Vllm).unwrap()["guided_grammar"],
            "root ::= \"a\""
        );
        let e = build_body(&req, "m", ServerFlavor::Openai).unwrap_err();
        assert_eq!(e.kind(), "unsupported");
    }

    #[test]
    fn tools_sampling_and_forced_choice() {
        let mut req = ChatRequest::new(vec![Message::user("x")]);
        req.tools = vec![tool()];
        req.tool_choice = ToolChoice::Function("get_weather".into());
        req.temperature = Some(0.0);
        req.max_tokens = Some(64);
        req.seed = Some(7);
        req.stop = vec!["\n\n".into()];
        req.json_mode = true;
        let b = build_body(&req, "m", ServerFlavor::Openai).unwrap();
        assert_eq!(b["tools"][0]["type"], "function");
        assert_eq!(b["tool_choice"]["function"]["name"], "get_weather");
        assert_eq!(
            (b["temperature"].as_f64(), b["max_tokens"].as_u64()),
            (Some(0.0), Some(64))
        );
        assert_eq!(
            (b["seed"].as_i64(), &b["stop"][0]),
            (Some(7), &json!("\n\n"))
        );
        assert_eq!(b["response_format"], json!({"type": "json_object"}));
        req.tool_choice = ToolChoice::Function("nope".into());
        assert!(build_body(&req, "m", ServerFlavor::Openai).is_err());
    }

    #[test]
    fn parses_llama_cpp_python_forced_tool_call() {
        let body = br#"{"id":"chatcmpl-1","object":"chat.completion","model":"smollm2",
          "choices":[{"index":0,"message":{"content":null,"role":"assistant",
            "tool_calls":[{"id":"call__0_get_weather_cmpl-1","type":"function",
              "function":{"name":"get_weather","arguments":"{ \"city\": \"Paris\" }"}}],
            "function_call":{"name":"get_weather:","arguments":"{ \"city\": \"Paris\" }"}},
            "logprobs":null,"finish_reason":"tool_calls"}],
          "usage":{"prompt_tokens":32,"completion_tokens":7,"total_tokens":39}}"#;
        let c = parse_completion(body).unwrap();
        assert_eq!(c.content, None);
        assert_eq!(c.tool_calls.len(), 1);
        assert_eq!(c.tool_calls[0].id, "call__0_get_weather_cmpl-1");
        assert_eq!(c.tool_calls[0].parse_arguments().unwrap()["city"], "Paris");
        assert_eq!(c.finish_reason, Some(FinishReason::ToolCalls));
        assert_eq!(
            c.usage,
            Some(Usage {
                prompt_tokens: 32,
                completion_tokens: 7
            })
        );
    }

    #[test]
    fn legacy_function_call_missing_ids_object_arguments_and_no_usage() {
        let body = br#"{"choices":[{"message":{"role":"assistant",
            "function_call":{"name":"get_weather:","arguments":"{\"city\":\"Oslo\"}"}}}]}"#;
        let c = parse_completion(body).unwrap();
        assert_eq!(c.tool_calls[0].name, "get_weather");
        assert!(c.tool_calls[0].id.starts_with("call_synth_"));
        assert_eq!(c.usage, None);

        let body = br#"{"choices":[{"message":{"role":"assistant","content":"",
            "tool_calls":[{"function":{"name":"a","arguments":{"x":1}}},
                          {"function":{"name":"b","arguments":"{}"}}]}}]}"#;
        let c = parse_completion(body).unwrap();
        assert_eq!(c.tool_calls[0].arguments, r#"{"x":1}"#);
        assert_ne!(c.tool_calls[0].id, c.tool_calls[1].id);
        let again = parse_completion(body).unwrap();
        assert_ne!(
            c.tool_calls[0].id, again.tool_calls[0].id,
            "ids unique per process"
        );
    }

    #[test]
    fn shape_problems_are_protocol_errors() {
        for body in [
            &b"{\"choices\": [ {\"message\": "[..],
            b"<html>502</html>",
            b"[]",
            b"{\"choices\": []}",
            b"{\"choices\": [{\"text\": \"legacy completion\"}]}",
            b"{\"error\": {\"message\": \"model not loaded\"}}",
            b"{\"choices\": [{\"message\": {\"content\": 5}}]}",
            b"{\"choices\": [{\"message\": {\"tool_calls\": [{\"function\": {}}]}}]}",
            b"\xff\xfe\x00garbage",
        ] {
            let e = parse_completion(body).unwrap_err();
            assert_eq!(e.kind(), "protocol", "{}", String::from_utf8_lossy(body));
        }
    }

    #[test]
    fn flavor_detection_from_models_listing() {
        let m = |o: &str| json!({"object": "list", "data": [{"id": "x", "owned_by": o}]});
        assert_eq!(flavor_from_models(&m("vllm")), Some(ServerFlavor::Vllm));
        assert_eq!(flavor_from_models(&m("me")), Some(ServerFlavor::Llamacpp));
        assert_eq!(
            flavor_from_models(&m("llamacpp")),
            Some(ServerFlavor::Llamacpp)
        );
        assert_eq!(
            flavor_from_models(&m("library")),
            Some(ServerFlavor::Ollama)
        );
        assert_eq!(flavor_from_models(&m("system")), Some(ServerFlavor::Openai));
        assert_eq!(flavor_from_models(&m("someone")), None);
    }
}
