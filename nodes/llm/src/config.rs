//! Client configuration: a plain serde struct that nodes fill from ROS parameters
//! (`llm.base_url`, `llm.model`, ...) and check with [`LlmConfig::validate`] at start-up.
//!
//! The API key itself is never part of the configuration: only the *name* of the
//! environment variable that holds it, so parameter files, launch files, bags and traces
//! can be shared without leaking it.

use std::time::Duration;

use serde::{Deserialize, Serialize};

/// Which OpenAI-compatible dialect the server speaks; decides how constrained decoding
/// and a few quirks are mapped onto the request (see `docs/llm.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ServerFlavor {
    /// Detect from `GET /models` (`owned_by`) and the URL once, on first use.
    #[default]
    Auto,
    /// api.openai.com and strict OpenAI clones: structured outputs via `response_format`.
    Openai,
    /// vLLM: `guided_json` / `guided_grammar` request extensions.
    Vllm,
    /// llama.cpp's `llama-server` and `llama-cpp-python`: `grammar`, `response_format` +
    /// `schema`; assistant `content: null` is rejected.
    Llamacpp,
    /// Ollama's `/v1` endpoint: structured outputs via `response_format`, no grammars.
    Ollama,
}

impl ServerFlavor {
    /// Parses the parameter spelling (`auto`, `openai`, `vllm`, `llamacpp`, `ollama`).
    pub fn parse(s: &str) -> Option<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "auto" | "" => Some(Self::Auto),
            "openai" => Some(Self::Openai),
            "vllm" => Some(Self::Vllm),
            "llamacpp" | "llama.cpp" | "llama_cpp" | "llama-cpp" => Some(Self::Llamacpp),
            "ollama" => Some(Self::Ollama),
            _ => None,
        }
    }
}

/// Settings of one LLM endpoint. Durations are seconds (`f64`) so they map one to one
/// onto ROS `double` parameters.
#[derive(Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LlmConfig {
    /// Base URL up to and including the API version, e.g. `http://127.0.0.1:8080/v1`.
    pub base_url: String,
    /// Model name sent in every request.
    pub model: String,
    /// Name of the environment variable holding the API key; empty = send no key.
    pub api_key_env: String,
    /// Server dialect; `auto` detects it.
    pub flavor: ServerFlavor,
    /// Limit for one HTTP attempt (connect + response), seconds.
    pub request_timeout_s: f64,
    /// Limit for one logical call including queueing, retries and backoff, seconds.
    pub deadline_s: f64,
    /// Retries after the first attempt on 429, 5xx, connection errors and attempt timeouts.
    pub max_retries: u32,
    /// First backoff delay, seconds; doubles per retry, with jitter.
    pub backoff_initial_s: f64,
    /// Upper bound of one backoff delay, seconds (`Retry-After` is honoured above it).
    pub backoff_max_s: f64,
    /// Calls in flight at once through one client; the rest wait (within their deadline).
    pub max_concurrency: u32,
}

impl Default for LlmConfig {
    fn default() -> Self {
        Self {
            base_url: "http://127.0.0.1:8080/v1".to_string(),
            model: String::new(),
            api_key_env: String::new(),
            flavor: ServerFlavor::Auto,
            request_timeout_s: 30.0,
            deadline_s: 60.0,
            max_retries: 3,
            backoff_initial_s: 0.5,
            backoff_max_s: 8.0,
            max_concurrency: 4,
        }
    }
}

// Hand-written so that a future field holding anything secret cannot slip into logs by
// a derive; today no field is secret, but the key's *name* is fine to show.
impl std::fmt::Debug for LlmConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LlmConfig")
            .field("base_url", &self.base_url)
            .field("model", &self.model)
            .field("api_key_env", &self.api_key_env)
            .field("flavor", &self.flavor)
            .field("request_timeout_s", &self.request_timeout_s)
            .field("deadline_s", &self.deadline_s)
            .field("max_retries", &self.max_retries)
            .field("backoff_initial_s", &self.backoff_initial_s)
            .field("backoff_max_s", &self.backoff_max_s)
            .field("max_concurrency", &self.max_concurrency)
            .finish()
    }
}

/// A configuration value that names the offending field (with its parameter prefix).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid parameter `{field}`: {reason}")]
pub struct ConfigError {
    /// Full parameter name, e.g. `llm.request_timeout_s`.
    pub field: String,
    /// What is wrong and what is expected.
    pub reason: String,
}

/// A parameter value as ROS parameters carry it, independent of any ROS crate.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamValue {
    /// `bool` parameter.
    Bool(bool),
    /// `integer` parameter.
    Integer(i64),
    /// `double` parameter.
    Double(f64),
    /// `string` parameter.
    String(String),
}

/// Names of the parameters [`LlmConfig::from_params`] reads, without prefix.
pub const PARAM_NAMES: [&str; 10] = [
    "base_url",
    "model",
    "api_key_env",
    "flavor",
    "request_timeout_s",
    "deadline_s",
    "max_retries",
    "backoff_initial_s",
    "backoff_max_s",
    "max_concurrency",
];

impl LlmConfig {
    /// Builds a config from flat parameters `{prefix}.{name}` (or `{name}` when `prefix`
    /// is empty); missing ones keep their defaults. The result is validated.
    ///
    /// ```
    /// use agent_driver_llm::{LlmConfig, ParamValue};
    /// let cfg = LlmConfig::from_params("llm", |k| match k {
    ///     "llm.model" => Some(ParamValue::String("smollm2".into())),
    ///     "llm.max_retries" => Some(ParamValue::Integer(1)),
    ///     _ => None,
    /// }).unwrap();
    /// assert_eq!(cfg.max_retries, 1);
    /// ```
    pub fn from_params(
        prefix: &str,
        get: impl Fn(&str) -> Option<ParamValue>,
    ) -> Result<Self, ConfigError> {
        let key = |name: &str| {
            if prefix.is_empty() {
                name.to_string()
            } else {
                format!("{prefix}.{name}")
            }
        };
        let mut cfg = LlmConfig::default();
        for name in PARAM_NAMES {
            let full = key(name);
            let Some(value) = get(&full) else { continue };
            let wrong = |expected: &str| ConfigError {
                field: full.clone(),
                reason: format!("expected {expected}, got {value:?}"),
            };
            let as_string = || match &value {
                ParamValue::String(s) => Ok(s.clone()),
                _ => Err(wrong("a string")),
            };
            let as_f64 = || match &value {
                ParamValue::Double(d) => Ok(*d),
                ParamValue::Integer(i) => Ok(*i as f64),
                _ => Err(wrong("a number of seconds")),
            };
            let as_u32 = || match &value {
                ParamValue::Integer(i) if (0..=i64::from(u32::MAX)).contains(i) => Ok(*i as u32),
                _ => Err(wrong("a non-negative integer")),
            };
            match name {
                "base_url" => cfg.base_url = as_string()?,
                "model" => cfg.model = as_string()?,
                "api_key_env" => cfg.api_key_env = as_string()?,
                "flavor" => {
                    let s = as_string()?;
                    cfg.flavor = ServerFlavor::parse(&s)
                        .ok_or_else(|| wrong("one of auto, openai, vllm, llamacpp, ollama"))?;
                }
                "request_timeout_s" => cfg.request_timeout_s = as_f64()?,
                "deadline_s" => cfg.deadline_s = as_f64()?,
                "max_retries" => cfg.max_retries = as_u32()?,
                "backoff_initial_s" => cfg.backoff_initial_s = as_f64()?,
                "backoff_max_s" => cfg.backoff_max_s = as_f64()?,
                "max_concurrency" => cfg.max_concurrency = as_u32()?,
                _ => unreachable!("PARAM_NAMES and this match list the same names"),
            }
        }
        cfg.validate_with_prefix(prefix)?;
        Ok(cfg)
    }

    /// Checks every field; the error names the first bad one (without prefix).
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_with_prefix("")
    }

    fn validate_with_prefix(&self, prefix: &str) -> Result<(), ConfigError> {
        let err = |name: &str, reason: String| {
            let field = if prefix.is_empty() {
                name.to_string()
            } else {
                format!("{prefix}.{name}")
            };
            Err(ConfigError { field, reason })
        };
        match reqwest::Url::parse(&self.base_url) {
            Ok(u) if matches!(u.scheme(), "http" | "https") && u.host().is_some() => {
                if !u.username().is_empty() || u.password().is_some() {
                    return err(
                        "base_url",
                        "must not carry credentials; use api_key_env".to_string(),
                    );
                }
            }
            Ok(_) => return err("base_url", "expected an http:// or https:// URL".into()),
            Err(e) => return err("base_url", format!("not a URL ({e})")),
        }
        if self.model.trim().is_empty() {
            return err("model", "must not be empty".into());
        }
        if !self.api_key_env.is_empty() && !is_env_name(&self.api_key_env) {
            return err(
                "api_key_env",
                "must be the NAME of an environment variable ([A-Za-z_][A-Za-z0-9_]*), not the key"
                    .into(),
            );
        }
        for (name, v) in [
            ("request_timeout_s", self.request_timeout_s),
            ("deadline_s", self.deadline_s),
            ("backoff_max_s", self.backoff_max_s),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 86_400.0) {
                return err(name, format!("expected seconds in (0, 86400], got {v}"));
            }
        }
        if !(self.backoff_initial_s.is_finite()
            && self.backoff_initial_s >= 0.0
            && self.backoff_initial_s <= self.backoff_max_s)
        {
            return err(
                "backoff_initial_s",
                format!(
                    "expected seconds in [0, backoff_max_s = {}], got {}",
                    self.backoff_max_s, self.backoff_initial_s
                ),
            );
        }
        if self.max_retries > 100 {
            return err(
                "max_retries",
                format!("expected at most 100, got {}", self.max_retries),
            );
        }
        if self.max_concurrency == 0 || self.max_concurrency > 10_000 {
            return err(
                "max_concurrency",
                format!("expected 1..=10000, got {}", self.max_concurrency),
            );
        }
        Ok(())
    }

    /// [`Self::request_timeout_s`] as a `Duration`.
    pub fn request_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.request_timeout_s)
    }

    /// [`Self::deadline_s`] as a `Duration`.
    pub fn deadline(&self) -> Duration {
        Duration::from_secs_f64(self.deadline_s)
    }
}

fn is_env_name(s: &str) -> bool {
    let mut chars = s.chars();
    matches!(chars.next(), Some(c) if c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

#[cfg(test)]
mod tests {
    use super::*;

    fn valid() -> LlmConfig {
        LlmConfig {
            model: "m".into(),
            ..LlmConfig::default()
        }
    }

    #[test]
    fn default_with_model_is_valid() {
        assert_eq!(valid().validate(), Ok(()));
    }

    #[test]
    fn validate_names_the_bad_field() {
        let cases: Vec<(LlmConfig, &str)> = vec![
            (LlmConfig::default(), "model"),
            (
                LlmConfig {
                    base_url: "ftp://x".into(),
                    ..valid()
                },
                "base_url",
            ),
            (
                LlmConfig {
                    base_url: "not a url".into(),
                    ..valid()
                },
                "base_url",
            ),
            (
                LlmConfig {
                    base_url: "http://u:p@h/v1".into(),
                    ..valid()
                },
                "base_url",
            ),
            (
                LlmConfig {
                    api_key_env: "sk-abc123".into(),
                    ..valid()
                },
                "api_key_env",
            ),
            (
                LlmConfig {
                    request_timeout_s: 0.0,
                    ..valid()
                },
                "request_timeout_s",
            ),
            (
                LlmConfig {
                    deadline_s: f64::NAN,
                    ..valid()
                },
                "deadline_s",
            ),
            (
                LlmConfig {
                    backoff_initial_s: 9.0,
                    ..valid()
                },
                "backoff_initial_s",
            ),
            (
                LlmConfig {
                    max_concurrency: 0,
                    ..valid()
                },
                "max_concurrency",
            ),
            (
                LlmConfig {
                    max_retries: 1000,
                    ..valid()
                },
                "max_retries",
            ),
        ];
        for (cfg, field) in cases {
            let e = cfg.validate().unwrap_err();
            assert_eq!(e.field, field, "{cfg:?} -> {e}");
        }
    }

    #[test]
    fn from_params_reads_prefixed_keys_and_names_type_errors() {
        let cfg = LlmConfig::from_params("llm", |k| match k {
            "llm.base_url" => Some(ParamValue::String("http://127.0.0.1:9/v1".into())),
            "llm.model" => Some(ParamValue::String("smollm2".into())),
            "llm.flavor" => Some(ParamValue::String("llama.cpp".into())),
            "llm.deadline_s" => Some(ParamValue::Integer(5)),
            "llm.max_concurrency" => Some(ParamValue::Integer(2)),
            _ => None,
        })
        .unwrap();
        assert_eq!(cfg.flavor, ServerFlavor::Llamacpp);
        assert_eq!(cfg.deadline_s, 5.0);
        assert_eq!(cfg.max_concurrency, 2);
        assert_eq!(cfg.request_timeout_s, 30.0);

        let e = LlmConfig::from_params("llm", |k| match k {
            "llm.model" => Some(ParamValue::String("m".into())),
            "llm.max_retries" => Some(ParamValue::Double(1.5)),
            _ => None,
        })
        .unwrap_err();
        assert_eq!(e.field, "llm.max_retries");
        let e = LlmConfig::from_params("llm", |_| None).unwrap_err();
        assert_eq!(e.field, "llm.model");
        let e = LlmConfig::from_params("", |k| {
            (k == "flavor").then(|| ParamValue::String("gpt".into()))
        })
        .unwrap_err();
        assert_eq!(e.field, "flavor");
    }

    #[test]
    fn deserializes_from_yaml_and_rejects_unknown_keys() {
        let cfg: LlmConfig =
            serde_yaml::from_str("model: x\nflavor: vllm\nmax_retries: 0\n").unwrap();
        assert_eq!(cfg.flavor, ServerFlavor::Vllm);
        assert_eq!(cfg.max_retries, 0);
        assert!(serde_yaml::from_str::<LlmConfig>("model: x\napi_key: sk\n").is_err());
    }
}
