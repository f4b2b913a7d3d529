//! The planner's configuration: which stages run, their deadlines, and everything else
//! the chain needs besides its inputs and services. The node's parameters are declared
//! from these structs.

use std::time::Duration;

use agent_driver_tools::textframe::TextFrame;
use serde::{Deserialize, Serialize};

use crate::embedded::EmbeddedParams;
use crate::motion::MotionLimits;
use crate::prompts::{OpenAiSettings, ToolProtocol};
use crate::reflect::{ReflectionCost, ReflectionParams};

/// Which stages run (the paper's ablations). The ego prompt, the motion plan and the
/// fallback always run.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StageSwitches {
    /// Tool use (the tool library).
    pub tools: bool,
    /// Commonsense memory.
    pub commonsense: bool,
    /// Experience memory.
    pub experience: bool,
    /// Chain of thought (notable objects and their effects). The embedded motion plan
    /// reacts to objects only through it.
    pub chain_of_thought: bool,
    /// Task planning (the driving plan).
    pub task_plan: bool,
    /// Self-reflection (collision check and optimisation).
    pub reflection: bool,
}

impl Default for StageSwitches {
    fn default() -> Self {
        StageSwitches {
            tools: true,
            commonsense: true,
            experience: true,
            chain_of_thought: true,
            task_plan: true,
            reflection: true,
        }
    }
}

/// Deadlines of the stages that wait on something.
#[derive(Clone, Debug, PartialEq)]
pub struct StageDeadlines {
    /// All tool calls of a frame together.
    pub tools: Duration,
    /// The memory query.
    pub memory: Duration,
    /// Chain of thought and task plan (LLM calls).
    pub reasoning: Duration,
    /// The motion plan (LLM call).
    pub motion: Duration,
}

impl Default for StageDeadlines {
    fn default() -> Self {
        StageDeadlines {
            tools: Duration::from_millis(1500),
            memory: Duration::from_millis(1000),
            reasoning: Duration::from_secs(20),
            motion: Duration::from_secs(20),
        }
    }
}

/// Everything the chain needs besides its inputs and services.
#[derive(Clone, Debug, Default)]
pub struct ChainConfig {
    /// Stage switches.
    pub switches: StageSwitches,
    /// Stage deadlines.
    pub deadlines: StageDeadlines,
    /// The text layer's convention (must match the tool server's).
    pub text_frame: TextFrame,
    /// Plausibility limits of a motion plan.
    pub limits: MotionLimits,
    /// The embedded reasoner.
    pub embedded: EmbeddedParams,
    /// Self-reflection.
    pub reflection: ReflectionParams,
    /// Experiences asked for (0 = the memory's default).
    pub top_k: u32,
    /// Ask the memory to re-rank with its LLM.
    pub rerank: bool,
    /// Deceleration of the last-resort stop, m/s^2 (0 = 2.0).
    pub stop_decel: f64,
}

/// The `planner` node's parameters (besides the shared `llm.*` section): this struct's
/// `Default` is their one source. The node declares them from it (`agent_driver_params`),
/// `params/planner.yaml` and the table in `docs/planner.md` are checked against it. The
/// sub-structs' names are the chain's own (`stages.tools` is [`StageSwitches::tools`],
/// `embedded.idm_headway` is [`EmbeddedParams::idm_headway`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerParams {
    /// `embedded` or `openai`.
    pub reasoner: String,
    /// The text layer's convention.
    pub text_frame: TextFrame,
    /// Keyframe assembly.
    pub sync: SyncParams,
    /// Frames arriving while one is planned.
    pub queue: QueueParams,
    /// Stage deadlines, milliseconds.
    pub deadlines: DeadlineParams,
    /// Service calls.
    pub services: ServiceParams,
    /// Stage switches (the ablations).
    pub stages: StageSwitches,
    /// Memory queries.
    pub memory: MemoryQueryParams,
    /// The last-resort stop.
    pub fallback: FallbackParams,
    /// Plausibility limits of a motion plan.
    pub limits: LimitParams,
    /// Self-reflection.
    pub reflection: ReflectionNodeParams,
    /// The embedded reasoner.
    pub embedded: EmbeddedNodeParams,
    /// The openai reasoner.
    pub openai: OpenAiParams,
}

/// `sync.*`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SyncParams {
    /// After a keyframe's first part, wait at most this for the rest, ms.
    pub wait_ms: u64,
    /// Unreleased keyframes held at most.
    pub max_pending: usize,
}

/// `queue.*`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct QueueParams {
    /// `queue` (bounded, oldest dropped) or `skip`.
    pub policy: String,
    /// Queue length.
    pub size: usize,
}

/// `deadlines.*`: [`StageDeadlines`] in milliseconds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DeadlineParams {
    /// [`StageDeadlines::tools`].
    pub tools_ms: u64,
    /// [`StageDeadlines::memory`].
    pub memory_ms: u64,
    /// [`StageDeadlines::reasoning`].
    pub reasoning_ms: u64,
    /// [`StageDeadlines::motion`].
    pub motion_ms: u64,
}

/// `services.*`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServiceParams {
    /// One CallTool / ListTools call, ms.
    pub call_timeout_ms: u64,
    /// One QueryMemory call, ms.
    pub memory_timeout_ms: u64,
    /// A failed service is skipped this long, ms.
    pub retry_after_ms: u64,
}

/// `memory.*`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MemoryQueryParams {
    /// [`ChainConfig::top_k`].
    pub top_k: u32,
    /// [`ChainConfig::rerank`].
    pub rerank: bool,
}

/// `fallback.*`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FallbackParams {
    /// [`ChainConfig::stop_decel`].
    pub stop_decel: f64,
}

/// `limits.*`: the node-settable part of [`MotionLimits`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LimitParams {
    /// [`MotionLimits::max_speed`].
    pub max_speed: f64,
    /// [`MotionLimits::max_accel`].
    pub max_accel: f64,
    /// [`MotionLimits::max_jerk`].
    pub max_jerk: f64,
    /// [`MotionLimits::emergency_decel`].
    pub emergency_decel: f64,
    /// [`MotionLimits::max_lateral_jump`].
    pub max_lateral_jump: f64,
}

/// `reflection.*`: the node-settable part of [`ReflectionParams`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReflectionNodeParams {
    /// [`ReflectionParams::cost`]: `coupled` or `reference`.
    pub cost: String,
    /// [`ReflectionParams::clearance_m`].
    pub clearance_m: f64,
    /// [`ReflectionParams::track_lateral`].
    pub track_lateral: f64,
    /// [`ReflectionParams::drivable_weight`].
    pub drivable_weight: f64,
}

impl Default for ReflectionNodeParams {
    fn default() -> Self {
        PlannerParams::default().reflection
    }
}

/// `embedded.*`: the node-settable part of [`EmbeddedParams`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EmbeddedNodeParams {
    /// [`EmbeddedParams::experience_weight`].
    pub experience_weight: f64,
    /// [`EmbeddedParams::idm_headway`].
    pub idm_headway: f64,
    /// [`EmbeddedParams::idm_min_gap`].
    pub idm_min_gap: f64,
    /// [`EmbeddedParams::experience_speed_mismatch`].
    pub experience_speed_mismatch: f64,
    /// [`EmbeddedParams::experience_lateral_mismatch`].
    pub experience_lateral_mismatch: f64,
    /// [`EmbeddedParams::follow_speed_margin`].
    pub follow_speed_margin: f64,
    /// [`EmbeddedParams::follow_max_speed`].
    pub follow_max_speed: f64,
}

/// `openai.*`: the openai reasoner's settings ([`OpenAiSettings`], whose defaults these
/// are).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OpenAiParams {
    /// `all_at_once` or `per_module`.
    pub protocol: String,
    /// Tool calls executed per frame at most.
    pub max_tool_calls: usize,
    /// Send the waypoint grammar where the server supports one.
    pub constrained_motion: bool,
    /// Sampling temperature.
    pub temperature: f64,
}

impl Default for PlannerParams {
    fn default() -> Self {
        let d = StageDeadlines::default();
        let limits = MotionLimits::default();
        let embedded = EmbeddedParams::default();
        let reflection = ReflectionParams::default();
        let openai = OpenAiSettings::default();
        PlannerParams {
            reasoner: "embedded".into(),
            text_frame: TextFrame::default(),
            sync: SyncParams {
                wait_ms: 300,
                max_pending: 16,
            },
            queue: QueueParams {
                policy: "queue".into(),
                size: 4,
            },
            deadlines: DeadlineParams {
                tools_ms: d.tools.as_millis() as u64,
                memory_ms: d.memory.as_millis() as u64,
                reasoning_ms: d.reasoning.as_millis() as u64,
                motion_ms: d.motion.as_millis() as u64,
            },
            services: ServiceParams {
                call_timeout_ms: 500,
                memory_timeout_ms: 800,
                retry_after_ms: 2000,
            },
            stages: StageSwitches::default(),
            memory: MemoryQueryParams {
                top_k: 3,
                rerank: false,
            },
            fallback: FallbackParams { stop_decel: 2.0 },
            limits: LimitParams {
                max_speed: limits.max_speed,
                max_accel: limits.max_accel,
                max_jerk: limits.max_jerk,
                emergency_decel: limits.emergency_decel,
                max_lateral_jump: limits.max_lateral_jump,
            },
            reflection: ReflectionNodeParams {
                cost: reflection.cost.as_str().into(),
                clearance_m: reflection.clearance_m,
                track_lateral: reflection.track_lateral,
                drivable_weight: reflection.drivable_weight,
            },
            embedded: EmbeddedNodeParams {
                experience_weight: embedded.experience_weight,
                idm_headway: embedded.idm_headway,
                idm_min_gap: embedded.idm_min_gap,
                experience_speed_mismatch: embedded.experience_speed_mismatch,
                experience_lateral_mismatch: embedded.experience_lateral_mismatch,
                follow_speed_margin: embedded.follow_speed_margin,
                follow_max_speed: embedded.follow_max_speed,
            },
            openai: OpenAiParams {
                protocol: protocol_name(openai.protocol).into(),
                max_tool_calls: openai.max_tool_calls,
                constrained_motion: openai.constrained_motion,
                temperature: openai.temperature,
            },
        }
    }
}

impl Default for SyncParams {
    fn default() -> Self {
        PlannerParams::default().sync
    }
}
impl Default for QueueParams {
    fn default() -> Self {
        PlannerParams::default().queue
    }
}
impl Default for DeadlineParams {
    fn default() -> Self {
        PlannerParams::default().deadlines
    }
}
impl Default for ServiceParams {
    fn default() -> Self {
        PlannerParams::default().services
    }
}
impl Default for MemoryQueryParams {
    fn default() -> Self {
        PlannerParams::default().memory
    }
}
impl Default for FallbackParams {
    fn default() -> Self {
        PlannerParams::default().fallback
    }
}
impl Default for LimitParams {
    fn default() -> Self {
        PlannerParams::default().limits
    }
}
impl Default for EmbeddedNodeParams {
    fn default() -> Self {
        PlannerParams::default().embedded
    }
}
impl Default for OpenAiParams {
    fn default() -> Self {
        PlannerParams::default().openai
    }
}

/// The parameter spelling of a [`ToolProtocol`] (the inverse of [`ToolProtocol::parse`]).
fn protocol_name(p: ToolProtocol) -> &'static str {
    match p {
        ToolProtocol::AllAtOnce => "all_at_once",
        ToolProtocol::PerModule => "per_module",
    }
}

impl PlannerParams {
    /// The openai reasoner's settings.
    pub fn openai_settings(&self) -> OpenAiSettings {
        OpenAiSettings {
            protocol: ToolProtocol::parse(&self.openai.protocol).unwrap_or_default(),
            max_tool_calls: self.openai.max_tool_calls,
            constrained_motion: self.openai.constrained_motion,
            temperature: self.openai.temperature,
        }
    }

    /// The chain's configuration; what the node does not set keeps the chain's defaults.
    pub fn chain_config(&self) -> ChainConfig {
        let ms = Duration::from_millis;
        ChainConfig {
            switches: self.stages.clone(),
            deadlines: StageDeadlines {
                tools: ms(self.deadlines.tools_ms),
                memory: ms(self.deadlines.memory_ms),
                reasoning: ms(self.deadlines.reasoning_ms),
                motion: ms(self.deadlines.motion_ms),
            },
            text_frame: self.text_frame,
            limits: MotionLimits {
                max_speed: self.limits.max_speed,
                max_accel: self.limits.max_accel,
                max_jerk: self.limits.max_jerk,
                emergency_decel: self.limits.emergency_decel,
                max_lateral_jump: self.limits.max_lateral_jump,
                ..MotionLimits::default()
            },
            embedded: EmbeddedParams {
                experience_weight: self.embedded.experience_weight,
                idm_headway: self.embedded.idm_headway,
                idm_min_gap: self.embedded.idm_min_gap,
                experience_speed_mismatch: self.embedded.experience_speed_mismatch,
                experience_lateral_mismatch: self.embedded.experience_lateral_mismatch,
                follow_speed_margin: self.embedded.follow_speed_margin,
                follow_max_speed: self.embedded.follow_max_speed,
                ..EmbeddedParams::default()
            },
            reflection: ReflectionParams {
                cost: if self.reflection.cost == "reference" {
                    ReflectionCost::Reference
                } else {
                    ReflectionCost::Coupled
                },
                clearance_m: self.reflection.clearance_m,
                track_lateral: self.reflection.track_lateral,
                drivable_weight: self.reflection.drivable_weight,
                ..ReflectionParams::default()
            },
            top_k: self.memory.top_k,
            rerank: self.memory.rerank,
            stop_decel: self.fallback.stop_decel,
        }
    }
}

impl agent_driver_params::NodeParams for PlannerParams {
    const NODE: &'static str = "planner";

    fn docs() -> Vec<agent_driver_params::Doc> {
        use agent_driver_params::doc;
        let ms = |name: &str, text: &str| doc(name, text).range_i64(0, 600_000);
        vec![
            doc("reasoner", "who answers the reasoning stages: embedded (offline, deterministic) or openai (llm.*)")
                .one_of(&["embedded", "openai"]),
            doc("text_frame", "text-layer convention: paper (x right, y forward) or rep103; must match the tool_server's")
                .one_of(&["paper", "rep103"]),
            ms("sync.wait_ms", "after a keyframe's first part, wait at most this for the rest, ms"),
            doc("sync.max_pending", "unreleased keyframes held at most").range_i64(1, 1000),
            doc("queue.policy", "frames arriving while one is planned: queue (bounded, oldest dropped) or skip")
                .one_of(&["queue", "skip"]),
            doc("queue.size", "queued keyframes at most").range_i64(1, 1000),
            ms("deadlines.tools_ms", "all tool calls of a frame, ms; with reasoner openai this includes the LLM's tool-choice calls (raise it, e.g. 20000)"),
            ms("deadlines.memory_ms", "the memory query, ms"),
            ms("deadlines.reasoning_ms", "chain of thought and task plan, ms"),
            ms("deadlines.motion_ms", "the motion plan, ms"),
            ms("services.call_timeout_ms", "one CallTool / ListTools call, ms"),
            ms("services.memory_timeout_ms", "one QueryMemory call, ms"),
            ms("services.retry_after_ms", "a failed service is skipped this long (in-process fallback), ms"),
            doc("stages.tools", "ablation: tool use (the tool library)"),
            doc("stages.commonsense", "ablation: commonsense memory"),
            doc("stages.experience", "ablation: experience memory"),
            doc("stages.chain_of_thought", "ablation: notable objects and their effects"),
            doc("stages.task_plan", "ablation: the driving plan"),
            doc("stages.reflection", "ablation: self-reflection (collision check and optimisation)"),
            doc("memory.top_k", "experiences asked for (0: the memory's default)").range_i64(0, 32),
            doc("memory.rerank", "ask memory_service to re-rank with its LLM"),
            doc("fallback.stop_decel", "deceleration of the last-resort comfortable stop, m/s^2").range_f64(0.5, 10.0),
            doc("limits.max_speed", "a motion plan faster than this is rejected, m/s").range_f64(1.0, 100.0),
            doc("limits.max_accel", "comfort band: a plan changing speed faster than this (braking or accelerating) is implausible, m/s^2").range_f64(0.5, 20.0),
            doc("limits.max_jerk", "comfort band: a plan changing its acceleration faster than this is implausible, m/s^3").range_f64(0.5, 100.0),
            doc("limits.emergency_decel", "the hardest braking, allowed to the emergency stop only (and the least a reply must meet to parse), m/s^2").range_f64(1.0, 20.0),
            doc("reflection.cost", "self-reflection's optimiser: coupled (the whole trajectory, with acceleration, jerk and no-reversal terms) or reference (the paper's UniAD cost, each waypoint on its own)")
                .one_of(&["coupled", "reference"]),
            doc("reflection.clearance_m", "coupled: the gap ahead (m) the optimisation aims for beyond what the collision check asks").range_f64(0.0, 10.0),
            doc("reflection.track_lateral", "coupled: weight of leaving the planned path sideways, 1/m^2 (along it: 0.1; higher brakes rather than swerves)").range_f64(1e-6, 1e6),
            doc("reflection.drivable_weight", "coupled: repulsion of the map's non-drivable cells (0: off)").range_f64(0.0, 1e6),
            doc("limits.max_lateral_jump", "a motion plan jumping sideways more than this in one step is rejected, m").range_f64(0.1, 20.0),
            doc("embedded.experience_weight", "weight of the retrieved path at score 1").range_f64(0.0, 1.0),
            doc("embedded.idm_headway", "IDM time headway behind a leader, s").range_f64(0.1, 5.0),
            doc("embedded.idm_min_gap", "IDM standstill gap, m").range_f64(0.0, 20.0),
            doc("embedded.experience_speed_mismatch", "experience gating: the unexplained 3 s speed change, m/s, at which the experience's timing has no weight left (0: gating off)").range_f64(0.0, 20.0),
            doc("embedded.experience_lateral_mismatch", "experience gating: sideways move at 3 s, m, at which the experience's path shape has no weight left on a clear way (0: off)").range_f64(0.0, 20.0),
            doc("embedded.follow_speed_margin", "following: the desired speed may rise to the leader's plus this, m/s").range_f64(0.0, 10.0),
            doc("embedded.follow_max_speed", "following: the desired speed behind a leader never exceeds this, m/s").range_f64(1.0, 60.0),
            doc("openai.protocol", "tool choice: all_at_once (every schema in one call, <= 4 calls a frame) or per_module (the reference's YES/NO per module)")
                .one_of(&["all_at_once", "per_module"]),
            doc("openai.max_tool_calls", "tool calls executed per frame at most").range_i64(0, 64),
            doc("openai.constrained_motion", "send the waypoint grammar to llama.cpp / vLLM servers"),
            doc("openai.temperature", "sampling temperature").range_f64(0.0, 2.0),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nodes_defaults_are_the_chains() {
        let p = PlannerParams::default();
        let c = p.chain_config();
        assert_eq!(c.switches, StageSwitches::default());
        assert_eq!(c.deadlines, StageDeadlines::default());
        assert_eq!(c.limits, MotionLimits::default());
        assert_eq!(c.embedded, EmbeddedParams::default());
        assert_eq!((c.top_k, c.rerank, c.stop_decel), (3, false, 2.0));
        agent_driver_params::Schema::of::<PlannerParams>().unwrap();
    }

    #[test]
    fn the_openai_defaults_are_the_reasoners() {
        let s = OpenAiSettings::default();
        let p = PlannerParams::default().openai_settings();
        assert_eq!(p.protocol, s.protocol);
        assert_eq!(p.max_tool_calls, s.max_tool_calls);
        assert_eq!(p.constrained_motion, s.constrained_motion);
        assert_eq!(p.temperature, s.temperature);
        for proto in [ToolProtocol::AllAtOnce, ToolProtocol::PerModule] {
            assert_eq!(ToolProtocol::parse(protocol_name(proto)), Some(proto));
        }
    }
}
