//! Stage 3, memory: one `QueryMemory` (commonsense rules and the top experience, keyed by
//! the ego state, the goal and the history), with the in-process fallback when the
//! service fails.

use std::time::Instant;

use agent_driver_interfaces::agent_driver_msgs::srv::{QueryMemoryRequest, QueryMemoryResponse};
use agent_driver_memory::ExperienceKey;
use agent_driver_tools::frame::Vec2;
use agent_driver_tools::textframe::TextFrame;

use super::reason::{Degradation, MemoryFailure};
use super::tools::with_deadline;
use super::trace::{Role, Stage, Trace, TraceStep};
use super::{FrameInputs, Services};
use crate::config::ChainConfig;
use crate::ego::EgoState;
use crate::finetune::experience_text;
use crate::motion::{Waypoints, WAYPOINTS};

/// The experience the memory chose.
#[derive(Clone, Debug, PartialEq)]
pub struct Experience {
    /// Its trajectory (base_link).
    pub waypoints: Waypoints,
    /// The memory's score for it.
    pub score: f64,
    /// Its driving plan.
    pub driving_plan: String,
    /// The scenario text it was stored with (ego prompt and perception).
    pub description: String,
}

/// What the memory stage gathered.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Recall {
    /// The memory block of the prompt.
    pub text: String,
    /// The commonsense rules.
    pub commonsense: String,
    /// The chosen experience, when experience memory is on and one fits.
    pub experience: Option<Experience>,
}

/// The experience-memory key of a keyframe as the planner queries it: always in the
/// paper's convention (as the reference's records and `memory build` store it), whatever
/// text frame the prompts use, so a store serves planners of either convention.
pub fn experience_key(ego: &EgoState) -> ExperienceKey {
    ExperienceKey {
        ego: ego.vector(TextFrame::Paper).to_vec(),
        goal: ego.goal.one_hot().to_vec(),
        history: ego.history_vector(TextFrame::Paper).to_vec(),
    }
}

/// The scenario text the planner sends as memory context: ego prompt, then perception.
pub fn scenario_text(ego_prompt: &str, perception: &str) -> String {
    if perception.is_empty() {
        ego_prompt.to_string()
    } else {
        format!("{ego_prompt}{perception}")
    }
}

/// The query, from the service or its fallback: the answer and who gave it.
async fn query(
    services: &Services<'_>,
    cfg: &ChainConfig,
    req: QueryMemoryRequest,
    trace: &mut Trace,
) -> (Option<QueryMemoryResponse>, String) {
    let primary = services.memory.name().to_string();
    let failure =
        match with_deadline(cfg.deadlines.memory, services.memory.query(req.clone())).await {
            Ok(r) if r.ok => return (Some(r), primary),
            Ok(r) => MemoryFailure::Refused(r.error),
            Err(e) => MemoryFailure::Unreachable(e.to_string()),
        };
    let mut answered = None;
    let mut via = primary.clone();
    if let Some(fb) = services.memory_fallback {
        via = fb.name().to_string();
        answered = fb.query(req).await.ok().filter(|r| r.ok);
    }
    trace.degrade(Degradation::MemoryFailed {
        service: primary,
        failure,
        fallback: answered.as_ref().map(|_| via.clone()),
    });
    (answered, via)
}

/// The stage: what the memory recalled for the keyframe, with `context` (the scenario
/// text) for re-ranking.
pub async fn stage(
    inputs: &FrameInputs<'_>,
    services: &Services<'_>,
    cfg: &ChainConfig,
    context: String,
    trace: &mut Trace,
) -> Recall {
    let t = Instant::now();
    if !(cfg.switches.commonsense || cfg.switches.experience) {
        trace.note(Stage::Memory, "memory switched off");
        trace.timed(Stage::Memory, t);
        return Recall::default();
    }
    let key = experience_key(inputs.ego);
    let args = serde_json::json!({"ego_state": key.ego, "mission_goal": key.goal,
        "history": key.history, "top_k": cfg.top_k, "rerank": cfg.rerank})
    .to_string();
    let req = QueryMemoryRequest {
        stamp: inputs.stamp.clone(),
        context,
        ego_state: key.ego,
        mission_goal: key.goal,
        history: key.history,
        top_k: cfg.top_k,
        rerank: cfg.rerank,
        commonsense_sets: Vec::new(),
    };
    let (resp, via) = query(services, cfg, req, trace).await;
    let recall = resp.as_ref().map(|r| recall_of(r, cfg)).unwrap_or_default();
    let text = if resp.is_some() {
        recall.text.clone()
    } else {
        "no memory: the query failed and no fallback answered".into()
    };
    trace.push(TraceStep {
        tool_name: format!("query_memory via {via}"),
        arguments: args,
        duration: t.elapsed().as_secs_f64(),
        ..TraceStep::new(Stage::Memory, Role::Tool, text).ok(resp.is_some())
    });
    trace.timed(Stage::Memory, t);
    recall
}

/// What of the answer the switched-on memories use.
fn recall_of(r: &QueryMemoryResponse, cfg: &ChainConfig) -> Recall {
    let mut recall = Recall::default();
    let mut text = String::new();
    if cfg.switches.commonsense {
        recall.commonsense = r.commonsense.clone();
        text.push_str(&r.commonsense);
    }
    if cfg.switches.experience && r.has_experience && r.chosen.trajectory.len() == WAYPOINTS {
        let w: Waypoints =
            std::array::from_fn(|i| Vec2::new(r.chosen.trajectory[i].x, r.chosen.trajectory[i].y));
        if w.iter().all(|p| p.is_finite()) {
            text.push_str(&experience_text(&w, r.chosen.score, cfg.text_frame));
            recall.experience = Some(Experience {
                waypoints: w,
                score: r.chosen.score,
                driving_plan: r.chosen.driving_plan.clone(),
                description: r.chosen.description.clone(),
            });
        }
    }
    if !r.error.is_empty() {
        text.push_str(&format!("(memory note: {} via {})\n", r.error, r.path));
    }
    recall.text = text;
    recall
}

/// For the memory builder: a keyframe's experience key and its scenario description
/// exactly as the planner would see them with the embedded tool selection on `frame`.
pub fn describe_keyframe(
    ego: &EgoState,
    frame: &agent_driver_tools::Frame,
    tools: &agent_driver_tools::ToolParams,
    p: &crate::embedded::EmbeddedParams,
) -> (ExperienceKey, String) {
    let perception = super::tools::local_embedded_perception(ego, frame, tools, p);
    (
        experience_key(ego),
        scenario_text(&ego.prompt(tools.text_frame), &perception.text),
    )
}
