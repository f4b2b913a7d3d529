//! Cognitive memory of agent_driver (the paper's second pillar), without ROS:
//!
//! - [`commonsense`]: named text rule sets from `params/commonsense/*.yaml`, selected per
//!   query by parameter, by request and by keywords in the scenario text.
//! - [`store`]: the durable experience store (SQLite, WAL, `synchronous=FULL`), loaded
//!   once into a contiguous key matrix.
//! - [`search`]: stage one, weighted squared distance over `[ego | goal | history]`
//!   (paper weights 1/10/1, optional per-column standardisation), top-K with scores.
//! - [`rerank`]: stage two, the LLM picks one of the K (any of them), with a fallback
//!   to the stage-one best that says why.
//! - [`service`]: `QueryMemory` / `AddExperience` requests to responses.
//! - [`build`]: building a store from records (`memory_build`).
//!
//! ```
//! # #[tokio::main(flavor = "current_thread")] async fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use agent_driver_memory::*;
//! use agent_driver_interfaces::agent_driver_msgs::srv::QueryMemoryRequest;
//! let dir = tempfile::tempdir()?;
//! std::fs::write(dir.path().join("rules.yaml"),
//!     "sets:\n  default:\n    title: Traffic rules\n    rules: [Keep a safe gap.]\n")?;
//! let store = ExperienceStore::open(&dir.path().join("m.sqlite"),
//!     OpenOptions { create_if_missing: true, ..OpenOptions::default() })?;
//! let memory = Memory::new(Commonsense::load_dir(dir.path())?, store, None, MemoryConfig::default())?;
//! let resp = memory.query(&QueryMemoryRequest {
//!     ego_state: vec![0.0; 9], mission_goal: vec![0.0, 0.0, 1.0], history: vec![0.0; 10],
//!     ..QueryMemoryRequest::default()
//! }).await;
//! assert!(resp.ok && !resp.has_experience);
//! assert_eq!(resp.commonsense, "*****Traffic rules:*****\n- Keep a safe gap.\n");
//! # Ok(()) }
//! ```

#![warn(missing_docs)]

pub mod build;
pub mod commonsense;
pub mod node_params;
pub mod record;
pub mod rerank;
pub mod search;
pub mod service;
pub mod store;
pub mod synthetic;

pub use build::{build_store, read_jsonl, BuildOptions, JsonlError};
pub use commonsense::{Commonsense, CommonsenseError, RuleSet};
pub use node_params::MemoryServiceParams;
pub use record::{
    ExperienceKey, ExperienceRecord, RecordError, Waypoint, DEFAULT_HISTORY_DIM, EGO_DIM, GOAL_DIM,
    TRAJECTORY_LEN,
};
#[cfg(feature = "llm")]
pub use rerank::rerank;
pub use rerank::{parse_choice, ChoiceError, RerankItem, RerankOutcome};
pub use search::{Hit, KeyIndex, SearchConfig, SearchWeights};
pub use service::{Memory, MemoryConfig, Reranker, PATH_FALLBACK, PATH_RERANK, PATH_STAGE_ONE};
pub use store::{
    Candidate, ExperienceStore, Inserted, OpenOptions, Payload, StoreError, MAX_REQUEST_TOKEN_LEN,
    SCHEMA_VERSION,
};
