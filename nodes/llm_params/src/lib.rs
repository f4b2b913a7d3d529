//! The `llm.*` parameters every node with an LLM client declares (planner, memory
//! service), and the client built from them, so the names, defaults and checks are the
//! same everywhere. The API key is never a parameter: `llm.api_key_env` names the
//! environment variable that holds it.

use agent_driver_llm::{LlmClient, LlmConfig};
use agent_driver_params::serde_json::{json, Value};
use agent_driver_params::{doc, Doc, Param};

use agent_driver_runtime::params::{ParamSchema, ParamSpec};
use agent_driver_runtime::{ParamValue, RosNode};

/// The `{prefix}.base_url`, `{prefix}.model`, ... parameters (see
/// `agent_driver_llm::PARAM_NAMES`), read-only, with the client's defaults
/// (`LlmConfig::default()`): the one source of their names, defaults and descriptions,
/// for the node's declarations, the YAML checks and the docs' tables.
pub fn schema(prefix: &str) -> Vec<Param> {
    let d = LlmConfig::default();
    let p = |name: &str, default: Value, doc: Doc| {
        Param::new(&format!("{prefix}.{name}"), default, doc.read_only())
            .expect("the LLM parameters' defaults have types")
    };
    vec![
        p(
            "base_url",
            json!(d.base_url),
            doc(
                "",
                "OpenAI-compatible endpoint up to the API version (…/v1)",
            ),
        ),
        p(
            "model",
            json!(""),
            doc("", "model name sent in every request"),
        ),
        p(
            "api_key_env",
            json!(""),
            doc(
                "",
                "name of the environment variable holding the API key (empty: none)",
            ),
        ),
        p(
            "flavor",
            json!("auto"),
            doc("", "server dialect (constrained decoding mapping)")
                .one_of(&["auto", "openai", "vllm", "llamacpp", "ollama"]),
        ),
        p(
            "request_timeout_s",
            json!(d.request_timeout_s),
            doc("", "one HTTP attempt, seconds"),
        ),
        p(
            "deadline_s",
            json!(d.deadline_s),
            doc("", "one call including retries, seconds"),
        ),
        p(
            "max_retries",
            json!(i64::from(d.max_retries)),
            doc("", "retries of a failed attempt within the deadline"),
        ),
        p(
            "backoff_initial_s",
            json!(d.backoff_initial_s),
            doc("", "first wait before a retry, seconds (doubling)"),
        ),
        p(
            "backoff_max_s",
            json!(d.backoff_max_s),
            doc("", "longest wait before a retry, seconds"),
        ),
        p(
            "max_concurrency",
            json!(i64::from(d.max_concurrency)),
            doc("", "requests in flight at most"),
        ),
    ]
}

/// Adds the [`schema`] parameters under `prefix` to `schema`.
pub fn declare(mut declared: ParamSchema, prefix: &str) -> ParamSchema {
    for p in schema(prefix) {
        declared = declared
            .param(ParamSpec::from_param(&p).expect("the LLM parameters' defaults have types"));
    }
    declared
}

/// The validated client configuration from the node's `{prefix}.*` parameters.
pub fn config(node: &RosNode, prefix: &str) -> Result<LlmConfig, agent_driver_llm::ConfigError> {
    LlmConfig::from_params(prefix, |name| {
        Some(match node.params().value(name)? {
            ParamValue::Bool(b) => agent_driver_llm::ParamValue::Bool(b),
            ParamValue::Integer(i) => agent_driver_llm::ParamValue::Integer(i),
            ParamValue::Double(d) => agent_driver_llm::ParamValue::Double(d),
            ParamValue::String(s) => agent_driver_llm::ParamValue::String(s),
            _ => return None,
        })
    })
}

/// A client from the node's `{prefix}.*` parameters.
pub fn client(node: &RosNode, prefix: &str) -> Result<LlmClient, agent_driver_llm::LlmError> {
    let cfg = config(node, prefix)?;
    LlmClient::new(cfg)
}
