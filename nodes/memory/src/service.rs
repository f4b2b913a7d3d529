//! The memory service's logic, without ROS: a `QueryMemory` request in, a response out;
//! an `AddExperience` request committed, then answered. The `memory_service` node only
//! wires these to DDS.

use std::time::Duration;

use agent_driver_interfaces::agent_driver_msgs::msg::Experience;
use agent_driver_interfaces::agent_driver_msgs::srv::{
    AddExperienceRequest, AddExperienceResponse, QueryMemoryRequest, QueryMemoryResponse,
};
use agent_driver_interfaces::builtin_interfaces::msg::Time;
use agent_driver_interfaces::geometry_msgs::msg::Point;

use crate::commonsense::{Commonsense, CommonsenseError};
use crate::record::{ExperienceKey, ExperienceRecord, Waypoint};
use crate::rerank::{RerankItem, RerankOutcome};
use crate::search::SearchConfig;
use crate::store::{Candidate, ExperienceStore};

/// `path` value: the LLM chose among the candidates.
pub const PATH_RERANK: &str = "rerank";
/// `path` value: stage one only, as asked (or nothing to choose from).
pub const PATH_STAGE_ONE: &str = "stage_one";
/// `path` value: re-ranking was asked for but failed; the reason is in `error`.
pub const PATH_FALLBACK: &str = "stage_one_fallback";

/// Settings of [`Memory`] (from the node's parameters).
#[derive(Debug, Clone, PartialEq)]
pub struct MemoryConfig {
    /// Rule sets applied when a query names none.
    pub commonsense_sets: Vec<String>,
    /// Also apply sets whose keywords occur in the query's context text.
    pub commonsense_from_context: bool,
    /// K when a query asks for 0.
    pub default_top_k: usize,
    /// Largest K a query may ask for.
    pub max_top_k: usize,
    /// Stage-one ranking.
    pub search: SearchConfig,
    /// Whether stage two may call the LLM at all.
    pub rerank_enabled: bool,
    /// Deadline of one re-ranking call (queueing and retries included).
    pub rerank_deadline: Duration,
}

impl Default for MemoryConfig {
    fn default() -> Self {
        Self {
            commonsense_sets: vec!["default".into()],
            commonsense_from_context: true,
            default_top_k: 3,
            max_top_k: 32,
            search: SearchConfig::default(),
            rerank_enabled: true,
            rerank_deadline: Duration::from_secs(10),
        }
    }
}

/// Stage two: chooses one of the stage-one candidates for the scenario text. Never fails:
/// falls back to the stage-one best with a reason.
pub trait Reranker: Send + Sync {
    /// The choice among `items` for `scenario`, within `deadline`.
    fn rerank<'a>(
        &'a self,
        scenario: &'a str,
        items: &'a [RerankItem<'a>],
        deadline: Duration,
    ) -> std::pin::Pin<Box<dyn std::future::Future<Output = RerankOutcome> + Send + 'a>>;
}

/// An OpenAI-compatible LLM as the re-ranker (the reference's stage two).
#[cfg(feature = "llm")]
impl Reranker for agent_driver_llm::LlmClient {
    fn rerank<'a>(
        &'a self,
        scenario: &'a str,
        items: &'a [RerankItem<'a>],
        deadline: Duration,
    ) -> std::pin::Pin<Box<dyn std::future::Future<Output = RerankOutcome> + Send + 'a>> {
        Box::pin(crate::rerank::rerank(self, scenario, items, deadline))
    }
}

/// Commonsense rules, the experience store and (optionally) a re-ranker, answering
/// requests.
pub struct Memory {
    commonsense: Commonsense,
    store: ExperienceStore,
    llm: Option<Box<dyn Reranker>>,
    cfg: MemoryConfig,
}

/// Converts `builtin_interfaces/Time` to ns since the epoch.
pub fn time_to_nanos(t: &Time) -> i64 {
    agent_driver_interfaces::time::nanos_from_time(t)
}

/// Converts ns since the epoch to `builtin_interfaces/Time` (saturating at i32 seconds).
pub fn nanos_to_time(ns: i64) -> Time {
    agent_driver_interfaces::time::time_from_nanos(ns)
}

fn experience(c: &Candidate) -> Experience {
    Experience {
        id: c.hit.id as u64,
        description: c.payload.description.clone(),
        driving_plan: c.payload.driving_plan.clone(),
        trajectory: c
            .payload
            .trajectory
            .iter()
            .map(|w| Point {
                x: w.x,
                y: w.y,
                z: w.z,
            })
            .collect(),
        score: c.hit.score,
        source_bag: c.payload.source_bag.clone(),
        source_stamp: nanos_to_time(c.payload.source_stamp_ns),
    }
}

fn failed(error: String) -> QueryMemoryResponse {
    QueryMemoryResponse {
        ok: false,
        error,
        ..QueryMemoryResponse::default()
    }
}

impl Memory {
    /// Checks that the configured rule sets exist.
    pub fn new(
        commonsense: Commonsense,
        store: ExperienceStore,
        llm: Option<Box<dyn Reranker>>,
        cfg: MemoryConfig,
    ) -> Result<Self, CommonsenseError> {
        commonsense.check_names(&cfg.commonsense_sets)?;
        Ok(Self {
            commonsense,
            store,
            llm,
            cfg,
        })
    }

    /// The experience store.
    pub fn store(&self) -> &ExperienceStore {
        &self.store
    }

    /// Answers a `QueryMemory` request. Stage two never makes the query fail: it falls
    /// back to the stage-one best and says why in `error`, with `path` =
    /// [`PATH_FALLBACK`].
    pub async fn query(&self, req: &QueryMemoryRequest) -> QueryMemoryResponse {
        let context = (self.cfg.commonsense_from_context && !req.context.trim().is_empty())
            .then_some(req.context.as_str());
        let sets = match self.commonsense.select(
            &req.commonsense_sets,
            &self.cfg.commonsense_sets,
            context,
        ) {
            Ok(s) => s,
            Err(e) => return failed(e.to_string()),
        };
        let commonsense = Commonsense::render(&sets);
        let k = if req.top_k == 0 {
            self.cfg.default_top_k
        } else {
            req.top_k as usize
        };
        if k > self.cfg.max_top_k {
            return failed(format!(
                "top_k {k} exceeds the maximum {} (parameter search.max_top_k)",
                self.cfg.max_top_k
            ));
        }
        let key = ExperienceKey {
            ego: req.ego_state.clone(),
            goal: req.mission_goal.clone(),
            history: req.history.clone(),
        };
        let candidates = match self.store.search(&key, k, &self.cfg.search) {
            Ok(c) => c,
            Err(e) => return failed(format!("invalid query: {e}")),
        };
        let mut resp = QueryMemoryResponse {
            ok: true,
            commonsense,
            path: PATH_STAGE_ONE.into(),
            ..QueryMemoryResponse::default()
        };
        if candidates.is_empty() {
            return resp;
        }
        let mut chosen = 0;
        if req.rerank && candidates.len() > 1 {
            let outcome = match (&self.llm, self.cfg.rerank_enabled) {
                (Some(llm), true) => {
                    let items: Vec<RerankItem<'_>> = candidates
                        .iter()
                        .map(|c| RerankItem {
                            description: &c.payload.description,
                            driving_plan: &c.payload.driving_plan,
                            score: c.hit.score,
                        })
                        .collect();
                    llm.rerank(&req.context, &items, self.cfg.rerank_deadline)
                        .await
                }
                _ => RerankOutcome::Fallback {
                    reason: "re-ranking is disabled on this node (parameter rerank.enabled)".into(),
                },
            };
            match outcome {
                RerankOutcome::Chosen { index } => {
                    chosen = index;
                    resp.path = PATH_RERANK.into();
                }
                RerankOutcome::Fallback { reason } => {
                    tracing::warn!("memory re-ranking fell back to stage one: {reason}");
                    resp.path = PATH_FALLBACK.into();
                    resp.error = reason;
                }
            }
        }
        resp.has_experience = true;
        resp.chosen = experience(&candidates[chosen]);
        resp.candidates = candidates.iter().map(experience).collect();
        resp
    }

    /// Inserts the experience; returns only after the commit, so the record is durable
    /// and visible to the next query. Blocks on the disk sync: call it off the async
    /// executor (e.g. `spawn_blocking`).
    ///
    /// A non-empty `request_token` makes it idempotent: a request whose token is stored
    /// already (a DDS re-delivery, or a client's retry after a lost answer or a restart)
    /// writes nothing and gets the original reply, `ok` with the original `id`.
    pub fn add(&self, req: &AddExperienceRequest) -> AddExperienceResponse {
        let record = ExperienceRecord {
            key: ExperienceKey {
                ego: req.ego_state.clone(),
                goal: req.mission_goal.clone(),
                history: req.history.clone(),
            },
            description: req.description.clone(),
            driving_plan: req.driving_plan.clone(),
            trajectory: req
                .trajectory
                .iter()
                .map(|p| Waypoint {
                    x: p.x,
                    y: p.y,
                    z: p.z,
                })
                .collect(),
            source_bag: req.source_bag.clone(),
            source_stamp_ns: time_to_nanos(&req.source_stamp),
        };
        match self.store.insert_once(&record, &req.request_token) {
            Ok(done) => {
                if done.repeated {
                    tracing::debug!(
                        token = %req.request_token,
                        id = done.id,
                        "AddExperience repeated: answered with the stored record"
                    );
                }
                AddExperienceResponse {
                    ok: true,
                    error: String::new(),
                    id: done.id as u64,
                }
            }
            Err(e) => AddExperienceResponse {
                ok: false,
                error: e.to_string(),
                id: 0,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_conversions_round_trip() {
        for ns in [0, 1, 1_700_000_000_123_456_789, -1_700_000_000] {
            assert_eq!(time_to_nanos(&nanos_to_time(ns)), ns);
        }
        assert_eq!(
            nanos_to_time(-1_700_000_000),
            Time {
                sec: -2,
                nanosec: 300_000_000
            }
        );
    }
}
