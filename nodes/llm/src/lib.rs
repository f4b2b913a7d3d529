//! One OpenAI-compatible chat-completions client for every agent_driver node (the
//! planner's reasoning stages, the memory service's re-ranking).
//!
//! - [`LlmConfig`]: endpoint settings from ROS parameters (`llm.base_url`, ...); the API
//!   key is read from the environment variable named by `api_key_env`, never stored in
//!   the config, never printed.
//! - [`LlmClient::chat`]: messages, tools and tool calls, JSON mode, constrained decoding
//!   ([`Constraint`], mapped per [`ServerFlavor`]), retries with backoff and
//!   `Retry-After`, a total deadline, a concurrency limit, and [`LlmStats`] counters.
//! - [`LlmError`]: typed failures so callers pick a fallback.
//! - [`parse_waypoints`] / [`WAYPOINTS_GBNF`]: the 6-waypoint text format and a grammar
//!   that produces it.
//!
//! Server differences handled are listed in `docs/llm.md`.
//!
//! ```no_run
//! # async fn demo() -> Result<(), agent_driver_llm::LlmError> {
//! use agent_driver_llm::*;
//! let client = LlmClient::new(LlmConfig { model: "smollm2".into(), ..LlmConfig::default() })?;
//! let mut req = ChatRequest::new(vec![
//!     Message::system("You are a driving planner."),
//!     Message::user("Plan 6 waypoints."),
//! ]);
//! req.constraint = Constraint::Grammar(WAYPOINTS_GBNF.into());
//! let reply = client.chat(&req).await?;
//! let waypoints = parse_waypoints(reply.text()?).map_err(|e| LlmError::InvalidOutput(e.to_string()))?;
//! # let _ = waypoints; Ok(()) }
//! ```

#[cfg(feature = "client")]
mod client;
#[cfg(feature = "client")]
mod config;
#[cfg(feature = "client")]
mod error;
#[cfg(feature = "client")]
mod secret;
#[cfg(feature = "client")]
mod types;
mod waypoints;
#[cfg(feature = "client")]
mod wire;

#[cfg(feature = "client")]
pub use client::{parse_retry_after, LlmClient, LlmStats};
#[cfg(feature = "client")]
pub use config::{ConfigError, LlmConfig, ParamValue, ServerFlavor, PARAM_NAMES};
#[cfg(feature = "client")]
pub use error::LlmError;
#[cfg(feature = "client")]
pub use secret::ApiKey;
#[cfg(feature = "client")]
pub use types::{
    ChatRequest, ChatResponse, Constraint, FinishReason, Message, Role, Tool, ToolCall, ToolChoice,
    Usage,
};
pub use waypoints::{parse_waypoints, WaypointParseError, WAYPOINTS_GBNF, WAYPOINT_COUNT};
