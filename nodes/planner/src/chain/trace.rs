//! The frame's record: every step of the reasoning trace (as
//! `agent_driver_msgs/ReasoningStep`), what degraded the plan, the stage latencies and
//! the LLM's use. Each stage writes into one [`Trace`]; the output renders it.

use std::time::Instant;

use serde::Serialize;

use super::reason::Degradation;

/// A stage of the chain, as named in the trace and in `PlanResult.latencies`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// The node's wait for the keyframe's parts (before the chain).
    Sync,
    /// The keyframe's wait in the node's queue (before the chain).
    Queue,
    /// The ego prompt (and what the keyframe lacked).
    #[default]
    Ego,
    /// Tool use.
    Tools,
    /// Commonsense and experience memory.
    Memory,
    /// Notable objects and their effects.
    ChainOfThought,
    /// The driving plan.
    TaskPlan,
    /// The LLM's chain of thought and driving plan, in one reply.
    Reasoning,
    /// The six waypoints.
    MotionPlan,
    /// Collision check and optimisation.
    Reflection,
    /// A plan that replaced the proposal.
    Fallback,
}

impl Stage {
    /// As `ReasoningStep.stage` and `StageLatency.stage`.
    pub fn as_str(self) -> &'static str {
        match self {
            Stage::Sync => "sync",
            Stage::Queue => "queue",
            Stage::Ego => "ego",
            Stage::Tools => "tools",
            Stage::Memory => "memory",
            Stage::ChainOfThought => "chain_of_thought",
            Stage::TaskPlan => "task_plan",
            Stage::Reasoning => "reasoning",
            Stage::MotionPlan => "motion_plan",
            Stage::Reflection => "reflection",
            Stage::Fallback => "fallback",
        }
    }
}

/// Who speaks in a trace step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// A system prompt.
    System,
    /// A user prompt.
    User,
    /// A reasoner's answer.
    Assistant,
    /// A tool or service call and its answer.
    Tool,
    /// What the planner itself noted.
    #[default]
    Note,
}

impl Role {
    /// As `ReasoningStep.role`.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::System => "system",
            Role::User => "user",
            Role::Assistant => "assistant",
            Role::Tool => "tool",
            Role::Note => "note",
        }
    }
}

/// One step of the reasoning trace (as `agent_driver_msgs/ReasoningStep`).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TraceStep {
    /// The stage it belongs to.
    pub stage: Stage,
    /// Who speaks.
    pub role: Role,
    /// The text.
    pub text: String,
    /// Tool or service name, when a call.
    pub tool_name: String,
    /// Its arguments (JSON).
    pub arguments: String,
    /// Whether it worked.
    pub ok: bool,
    /// Seconds it took.
    pub duration: f64,
    /// LLM prompt tokens.
    pub prompt_tokens: u32,
    /// LLM completion tokens.
    pub completion_tokens: u32,
}

impl TraceStep {
    /// A step that worked.
    pub fn new(stage: Stage, role: Role, text: impl Into<String>) -> TraceStep {
        TraceStep {
            stage,
            role,
            text: text.into(),
            ok: true,
            ..TraceStep::default()
        }
    }

    /// The planner's own note.
    pub fn note(stage: Stage, text: impl Into<String>) -> TraceStep {
        TraceStep::new(stage, Role::Note, text)
    }

    /// The same step, marked as failed when `ok` is false.
    pub fn ok(mut self, ok: bool) -> TraceStep {
        self.ok = ok;
        self
    }
}

/// The LLM's use in one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LlmUsage {
    /// Calls made (failed ones too: they reached, or tried to reach, the server).
    pub calls: u32,
    /// Prompt tokens.
    pub prompt_tokens: u32,
    /// Completion tokens.
    pub completion_tokens: u32,
    /// Replies that failed validation.
    pub invalid: u32,
    /// Repair requests the frame may still make.
    pub repairs_left: u32,
}

impl Default for LlmUsage {
    fn default() -> Self {
        LlmUsage {
            calls: 0,
            prompt_tokens: 0,
            completion_tokens: 0,
            invalid: 0,
            // one repair per frame, across its stages
            repairs_left: 1,
        }
    }
}

/// Everything a frame records on its way through the chain.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trace {
    /// The reasoning trace, in order.
    pub steps: Vec<TraceStep>,
    /// What degraded the plan, in order (empty for a normal plan).
    pub degradations: Vec<Degradation>,
    /// Wall time per stage, seconds.
    pub latencies: Vec<(Stage, f64)>,
    /// The LLM's use.
    pub llm: LlmUsage,
}

impl Trace {
    /// Appends a step.
    pub fn push(&mut self, step: TraceStep) {
        self.steps.push(step);
    }

    /// Appends the planner's own note.
    pub fn note(&mut self, stage: Stage, text: impl Into<String>) {
        self.push(TraceStep::note(stage, text));
    }

    /// Records what degraded the plan.
    pub fn degrade(&mut self, d: Degradation) {
        self.degradations.push(d);
    }

    /// Records the latency of `stage`, which began at `since`.
    pub fn timed(&mut self, stage: Stage, since: Instant) {
        self.latencies.push((stage, since.elapsed().as_secs_f64()));
    }

    /// Marks the last step as failed.
    pub fn mark_last_failed(&mut self) {
        if let Some(last) = self.steps.last_mut() {
            last.ok = false;
        }
    }

    /// Steps of `role` from step `from` on.
    pub fn count_since(&self, from: usize, role: Role) -> usize {
        self.steps[from.min(self.steps.len())..]
            .iter()
            .filter(|s| s.role == role)
            .count()
    }
}
