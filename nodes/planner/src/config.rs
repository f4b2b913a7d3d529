//! The planner's configuration: which stages run, their deadlines, and everything else
//! the chain needs besides its inputs and services. The node's parameters are declared
//! from these structs.

use std::time::Duration;

use agent_driver_tools::textframe::TextFrame;
use serde::{Deserialize, Serialize};

use crate::embedded::EmbeddedParams;
use crate::motion::MotionLimits;
use crate::reflect::ReflectionParams;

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
