//! `memory_service`'s parameters (besides the shared `llm.*` section): this struct's
//! `Default` is their one source. The node declares them from it; `params/memory_service.yaml`
//! and the table in `docs/memory.md` are checked against it.

use std::time::Duration;

use agent_driver_params::{doc, Doc, NodeParams, PathDefault};
use serde::{Deserialize, Serialize};

use crate::{MemoryConfig, SearchConfig, SearchWeights, DEFAULT_HISTORY_DIM};

/// Parameters of `memory_service` (all read-only: the store and rules load at start-up).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MemoryServiceParams {
    /// Experience store file; relative default under `$ROS_HOME/agent_driver`.
    pub store_path: String,
    /// Create an empty store when a given `store_path` does not exist.
    pub create_if_missing: bool,
    /// History values per key for a newly created store.
    pub history_dim: usize,
    /// Commonsense rules.
    pub commonsense: CommonsenseParams,
    /// Stage-one search.
    pub search: SearchParams,
    /// Stage-two LLM re-ranking.
    pub rerank: RerankParams,
}

/// `commonsense.*`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CommonsenseParams {
    /// Directory of rule files; relative default in the package's share directory.
    pub dir: String,
    /// Rule sets applied when a query names none.
    pub sets: Vec<String>,
    /// Also apply sets whose context keywords occur in the query context.
    pub from_context: bool,
}

/// `search.*`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SearchParams {
    /// K when a query asks for 0.
    pub top_k: usize,
    /// Largest K a query may ask for.
    pub max_top_k: usize,
    /// Weights of the ego, goal and history blocks.
    pub weights: Vec<f64>,
    /// Divide each key column by its variance over the store.
    pub standardize: bool,
}

/// `rerank.*`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RerankParams {
    /// Allow stage-two LLM re-ranking (needs `llm.model`).
    pub enabled: bool,
    /// Deadline of one re-ranking call, seconds.
    pub deadline_s: f64,
}

impl Default for MemoryServiceParams {
    fn default() -> Self {
        MemoryServiceParams {
            store_path: "experience.sqlite".into(),
            create_if_missing: false,
            history_dim: DEFAULT_HISTORY_DIM,
            commonsense: CommonsenseParams::default(),
            search: SearchParams::default(),
            rerank: RerankParams::default(),
        }
    }
}

impl Default for CommonsenseParams {
    fn default() -> Self {
        CommonsenseParams {
            dir: "params/commonsense".into(),
            sets: vec!["default".into()],
            from_context: true,
        }
    }
}

impl Default for SearchParams {
    fn default() -> Self {
        let w = SearchConfig::default().weights;
        SearchParams {
            top_k: 3,
            max_top_k: 32,
            weights: vec![w.ego, w.goal, w.history],
            standardize: false,
        }
    }
}

impl Default for RerankParams {
    fn default() -> Self {
        RerankParams {
            enabled: false,
            deadline_s: 10.0,
        }
    }
}

impl MemoryServiceParams {
    /// The service's configuration (after [`NodeParams::check`] passed).
    pub fn memory_config(&self) -> MemoryConfig {
        let w = &self.search.weights;
        MemoryConfig {
            commonsense_sets: self.commonsense.sets.clone(),
            commonsense_from_context: self.commonsense.from_context,
            default_top_k: self.search.top_k,
            max_top_k: self.search.max_top_k,
            search: SearchConfig {
                weights: SearchWeights {
                    ego: w[0],
                    goal: w[1],
                    history: w[2],
                },
                standardize: self.search.standardize,
            },
            rerank_enabled: self.rerank.enabled,
            rerank_deadline: Duration::from_secs_f64(self.rerank.deadline_s),
        }
    }
}

impl NodeParams for MemoryServiceParams {
    const NODE: &'static str = "memory_service";

    fn docs() -> Vec<Doc> {
        vec![
            doc(
                "store_path",
                "experience store (SQLite) file; default $ROS_HOME/agent_driver/experience.sqlite \
                 (created empty on first start), a given relative path is relative to the working directory",
            )
            .path_default(PathDefault::State)
            .read_only(),
            doc(
                "create_if_missing",
                "create an empty store when a given store_path does not exist (the default store is always created)",
            )
            .read_only(),
            doc("history_dim", "history values per key for a newly created store")
                .range_i64(1, 1000)
                .read_only(),
            doc(
                "commonsense.dir",
                "directory of commonsense rule files (*.yaml); default the package's params/commonsense \
                 (share/agent_driver, or the checkout)",
            )
            .path_default(PathDefault::Share)
            .read_only(),
            doc("commonsense.sets", "rule sets applied when a query names none").read_only(),
            doc(
                "commonsense.from_context",
                "also apply sets whose context_keywords occur in the query context",
            )
            .read_only(),
            doc("search.top_k", "K when a query asks for 0; <= search.max_top_k")
                .range_i64(1, 1000)
                .read_only(),
            doc("search.max_top_k", "largest K a query may ask for")
                .range_i64(1, 1000)
                .read_only(),
            doc(
                "search.weights",
                "stage-one weights of the ego, goal and history blocks (3 values, finite, >= 0)",
            )
            .read_only(),
            doc(
                "search.standardize",
                "divide each key column by its variance over the store",
            )
            .read_only(),
            doc("rerank.enabled", "allow stage-two LLM re-ranking (needs llm.model)").read_only(),
            doc("rerank.deadline_s", "deadline of one re-ranking call, seconds")
                .range_f64(0.01, 600.0)
                .read_only(),
        ]
    }

    fn check(&self) -> Result<(), String> {
        let weights = &self.search.weights;
        if weights.len() != 3 {
            return Err(format!(
                "invalid parameter `search.weights`: expected 3 values (ego, goal, history), got {weights:?}"
            ));
        }
        if weights.iter().any(|w| !(w.is_finite() && *w >= 0.0)) {
            return Err(format!(
                "invalid parameter `search.weights`: weights must be finite and >= 0, got {weights:?}"
            ));
        }
        if self.search.top_k > self.search.max_top_k {
            return Err(format!(
                "invalid parameter `search.top_k`: {} exceeds search.max_top_k = {}",
                self.search.top_k, self.search.max_top_k
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use agent_driver_params::{flatten, serde_json::json};

    #[test]
    fn the_defaults_make_the_services_config_and_bad_values_are_refused() {
        let cfg = MemoryServiceParams::default().memory_config();
        assert_eq!(cfg.search, SearchConfig::default());
        assert_eq!((cfg.default_top_k, cfg.max_top_k), (3, 32));
        assert!(!cfg.rerank_enabled);
        let mut v = flatten(
            &agent_driver_params::serde_json::to_value(MemoryServiceParams::default()).unwrap(),
        );
        v.insert("search.weights".into(), json!([1.0, 2.0]));
        let e = MemoryServiceParams::from_values(&v)
            .unwrap_err()
            .to_string();
        assert!(e.contains("expected 3 values"), "{e}");
        v.insert("search.weights".into(), json!([1.0, 2.0, 3.0]));
        v.insert("search.top_k".into(), json!(40));
        let e = MemoryServiceParams::from_values(&v)
            .unwrap_err()
            .to_string();
        assert!(e.contains("exceeds search.max_top_k = 32"), "{e}");
    }
}
