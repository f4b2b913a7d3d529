//! `memory_service` executable: serves agent_driver's cognitive memory over ROS 2.
//!
//! - `/agent_driver/memory/query` (`agent_driver_msgs/srv/QueryMemory`)
//! - `/agent_driver/memory/add_experience` (`agent_driver_msgs/srv/AddExperience`),
//!   answered only after the record is committed.
//!
//! The logic is `agent_driver_memory::Memory`; this file reads parameters and wires DDS.
//! Parameters are listed in `docs/memory.md` and `params/memory_service.yaml`.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use agent_driver_interfaces::agent_driver_msgs::srv::{
    AddExperience, AddExperienceResponse, QueryMemory,
};
use agent_driver_llm::LlmClient;
use agent_driver_memory::{
    Commonsense, ExperienceStore, Memory, MemoryConfig, OpenOptions, SearchConfig, SearchWeights,
    DEFAULT_HISTORY_DIM,
};
use agent_driver_runtime::{llm_params, ParamSchema, ParamSpec, PathBase, RosNode};
use anyhow::{bail, Context as _};

/// The query service.
const QUERY_SERVICE: &str = "/agent_driver/memory/query";
/// The insert service.
const ADD_SERVICE: &str = "/agent_driver/memory/add_experience";

fn schema() -> ParamSchema {
    let schema = ParamSchema::new()
        .param(
            ParamSpec::new("store_path", "experience.sqlite")
                .path_default(PathBase::State)
                .read_only()
                .description(
                    "experience store (SQLite) file; default $ROS_HOME/agent_driver/experience.sqlite \
                     (created empty on first start), a given relative path is relative to the \
                     working directory",
                ),
        )
        .param(
            ParamSpec::new("create_if_missing", false)
                .read_only()
                .description(
                    "create an empty store when a given store_path does not exist \
                     (the default store is always created)",
                ),
        )
        .param(
            ParamSpec::new("history_dim", DEFAULT_HISTORY_DIM as i64)
                .range_i64(1, 1000)
                .read_only()
                .description("history values per key for a newly created store"),
        )
        .param(
            ParamSpec::new("commonsense.dir", "params/commonsense")
                .path_default(PathBase::Share)
                .read_only()
                .description(
                    "directory of commonsense rule files (*.yaml); default the package's \
                     params/commonsense (share/agent_driver, or the checkout)",
                ),
        )
        .param(
            ParamSpec::new("commonsense.sets", vec!["default".to_string()])
                .read_only()
                .description("rule sets applied when a query names none"),
        )
        .param(
            ParamSpec::new("commonsense.from_context", true)
                .read_only()
                .description("also apply sets whose context_keywords occur in the query context"),
        )
        .param(
            ParamSpec::new("search.top_k", 3_i64)
                .range_i64(1, 1000)
                .read_only()
                .description("K when a query asks for 0"),
        )
        .param(
            ParamSpec::new("search.max_top_k", 32_i64)
                .range_i64(1, 1000)
                .read_only()
                .description("largest K a query may ask for"),
        )
        .param(
            ParamSpec::new("search.weights", vec![1.0, 10.0, 1.0])
                .read_only()
                .description("stage-one weights of the ego, goal and history blocks"),
        )
        .param(
            ParamSpec::new("search.standardize", false)
                .read_only()
                .description("divide each key column by its variance over the store"),
        )
        .param(
            ParamSpec::new("rerank.enabled", false)
                .read_only()
                .description("allow stage-two LLM re-ranking (needs llm.model)"),
        )
        .param(
            ParamSpec::new("rerank.deadline_s", 10.0)
                .range_f64(0.01, 600.0)
                .read_only()
                .description("deadline of one re-ranking call, seconds"),
        );
    llm_params::declare(schema, "llm")
}

fn llm_client(node: &RosNode) -> anyhow::Result<LlmClient> {
    Ok(llm_params::client(node, "llm")?)
}

fn memory_config(node: &RosNode) -> anyhow::Result<MemoryConfig> {
    let weights: Vec<f64> = node.param("search.weights")?;
    let [ego, goal, history] = weights[..] else {
        bail!("invalid parameter `search.weights`: expected 3 values (ego, goal, history), got {weights:?}");
    };
    if weights.iter().any(|w| !(w.is_finite() && *w >= 0.0)) {
        bail!(
            "invalid parameter `search.weights`: weights must be finite and >= 0, got {weights:?}"
        );
    }
    let default_top_k: i64 = node.param("search.top_k")?;
    let max_top_k: i64 = node.param("search.max_top_k")?;
    if default_top_k > max_top_k {
        bail!("invalid parameter `search.top_k`: {default_top_k} exceeds search.max_top_k = {max_top_k}");
    }
    Ok(MemoryConfig {
        commonsense_sets: node.param("commonsense.sets")?,
        commonsense_from_context: node.param("commonsense.from_context")?,
        default_top_k: default_top_k as usize,
        max_top_k: max_top_k as usize,
        search: SearchConfig {
            weights: SearchWeights { ego, goal, history },
            standardize: node.param("search.standardize")?,
        },
        rerank_enabled: node.param("rerank.enabled")?,
        rerank_deadline: Duration::from_secs_f64(node.param("rerank.deadline_s")?),
    })
}

fn build_memory(node: &RosNode) -> anyhow::Result<Memory> {
    let cfg = memory_config(node)?;
    let dir = PathBuf::from(node.param::<String>("commonsense.dir")?);
    let commonsense = Commonsense::load_dir(&dir)?;
    let store_path = PathBuf::from(node.param::<String>("store_path")?);
    // The default store is this node's own state: made on first start, directories too.
    let default_store = node.params().is_default("store_path");
    let create_default = default_store && !store_path.exists();
    if create_default {
        if let Some(dir) = store_path.parent() {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
        }
    }
    let store = ExperienceStore::open(
        &store_path,
        OpenOptions {
            create_if_missing: default_store || node.param("create_if_missing")?,
            history_dim: node.param::<i64>("history_dim")? as usize,
        },
    )?;
    if create_default {
        tracing::info!(
            store = %store_path.display(),
            "created an empty experience store (the default store_path, under $ROS_HOME)"
        );
    }
    let llm = if cfg.rerank_enabled {
        Some(
            llm_client(node)
                .context("rerank.enabled is true but the llm.* parameters are not usable")?,
        )
    } else {
        None
    };
    Ok(Memory::new(commonsense, store, llm, cfg)?)
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let node = RosNode::builder("memory_service")
        .schema(schema())
        .build()
        .context("cannot start memory_service")?;
    let load = Instant::now();
    let memory = Arc::new(build_memory(&node).context("memory_service cannot start")?);
    let load_s = load.elapsed().as_secs_f64();
    let records = memory.store().len();
    tracing::info!(
        records,
        store = %memory.store().path().display(),
        load_s,
        "memory_service ready"
    );

    let query_server = node.service_server::<QueryMemory>(QUERY_SERVICE)?;
    let add_server = node.service_server::<AddExperience>(ADD_SERVICE)?;
    let queries = {
        let node = node.clone();
        let memory = memory.clone();
        tokio::spawn(async move {
            query_server
                .serve(node.wait_for_shutdown(), |req| {
                    let memory = memory.clone();
                    async move { memory.query(&req).await }
                })
                .await;
        })
    };
    let adds = {
        let node = node.clone();
        tokio::spawn(async move {
            add_server
                .serve(node.wait_for_shutdown(), |req| {
                    let memory = memory.clone();
                    async move {
                        // The commit waits for the disk sync: keep it off the executor.
                        tokio::task::spawn_blocking(move || memory.add(&req))
                            .await
                            .unwrap_or_else(|e| AddExperienceResponse {
                                ok: false,
                                error: format!("insert task failed: {e}"),
                                id: 0,
                            })
                    }
                })
                .await;
        })
    };
    // Printed for scripts and tests that wait for readiness (and for the start-up figure).
    println!("memory_service ready ({records} records, loaded in {load_s:.3} s)");
    node.wait_for_shutdown().await;
    let _ = tokio::join!(queries, adds);
    Ok(())
}
