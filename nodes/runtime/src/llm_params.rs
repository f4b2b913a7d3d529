//! The `llm.*` parameters every node with an LLM client declares (planner, memory
//! service), and the client built from them, so the names, defaults and checks are the
//! same everywhere. The API key is never a parameter: `llm.api_key_env` names the
//! environment variable that holds it.

use agent_driver_llm::{LlmClient, LlmConfig};

use crate::params::{ParamSchema, ParamSpec};
use crate::{ParamValue, RosNode};

/// Adds `{prefix}.base_url`, `{prefix}.model`, ... (see `agent_driver_llm::PARAM_NAMES`)
/// to `schema`, read-only, with the client's defaults.
pub fn declare(schema: ParamSchema, prefix: &str) -> ParamSchema {
    let d = LlmConfig::default();
    let n = |name: &str| format!("{prefix}.{name}");
    schema
        .param(
            ParamSpec::new(&n("base_url"), d.base_url.as_str())
                .read_only()
                .description("OpenAI-compatible endpoint up to the API version (…/v1)"),
        )
        .param(
            ParamSpec::new(&n("model"), "")
                .read_only()
                .description("model name sent in every request"),
        )
        .param(
            ParamSpec::new(&n("api_key_env"), "")
                .read_only()
                .description("name of the environment variable holding the API key (empty: none)"),
        )
        .param(
            ParamSpec::new(&n("flavor"), "auto")
                .one_of(&["auto", "openai", "vllm", "llamacpp", "ollama"])
                .read_only()
                .description("server dialect (constrained decoding mapping)"),
        )
        .param(
            ParamSpec::new(&n("request_timeout_s"), d.request_timeout_s)
                .read_only()
                .description("one HTTP attempt, seconds"),
        )
        .param(
            ParamSpec::new(&n("deadline_s"), d.deadline_s)
                .read_only()
                .description("one call including retries, seconds"),
        )
        .param(ParamSpec::new(&n("max_retries"), i64::from(d.max_retries)).read_only())
        .param(ParamSpec::new(&n("backoff_initial_s"), d.backoff_initial_s).read_only())
        .param(ParamSpec::new(&n("backoff_max_s"), d.backoff_max_s).read_only())
        .param(ParamSpec::new(&n("max_concurrency"), i64::from(d.max_concurrency)).read_only())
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
