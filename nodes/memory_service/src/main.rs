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
use std::time::Instant;

use agent_driver_interfaces::agent_driver_msgs::srv::{
    AddExperience, AddExperienceResponse, QueryMemory,
};
use agent_driver_interfaces::topics;
use agent_driver_llm::LlmClient;
use agent_driver_llm_params as llm_params;
use agent_driver_memory::{Commonsense, ExperienceStore, Memory, MemoryServiceParams, OpenOptions};
use agent_driver_runtime::params::{self, ParamError};
use agent_driver_runtime::{ParamSchema, RosNode};
use anyhow::Context as _;

/// The node's parameters: [`MemoryServiceParams`] and the shared `llm.*` section.
fn schema() -> Result<ParamSchema, ParamError> {
    Ok(llm_params::declare(
        ParamSchema::of::<MemoryServiceParams>()?,
        "llm",
    ))
}

fn llm_client(node: &RosNode) -> anyhow::Result<LlmClient> {
    Ok(llm_params::client(node, "llm")?)
}

fn build_memory(node: &RosNode) -> anyhow::Result<Memory> {
    let params: MemoryServiceParams = params::config(node.params())?;
    let cfg = params.memory_config();
    let dir = PathBuf::from(&params.commonsense.dir);
    let commonsense = Commonsense::load_dir(&dir)?;
    let store_path = PathBuf::from(&params.store_path);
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
            create_if_missing: default_store || params.create_if_missing,
            history_dim: params.history_dim,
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
    let reranker = llm.map(|c| Box::new(c) as Box<dyn agent_driver_memory::Reranker>);
    Ok(Memory::new(commonsense, store, reranker, cfg)?)
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let node = RosNode::builder("memory_service")
        .schema(schema()?)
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

    let query_server = node.service_server::<QueryMemory>(topics::MEMORY_QUERY)?;
    let add_server = node.service_server::<AddExperience>(topics::MEMORY_ADD_EXPERIENCE)?;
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
