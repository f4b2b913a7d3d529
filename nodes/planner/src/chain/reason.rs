//! Why a frame's plan is not the normal one: typed, so the node counts and tests match
//! them, and rendered to text only for `PlanResult.reason` and the log.

use std::fmt;

use crate::motion::MotionError;
use crate::safety::SafetyFallback;

/// Why an LLM stage gave no usable answer.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum LlmFailure {
    /// The stage's deadline passed before (or while) asking.
    #[error("stage deadline passed")]
    DeadlinePassed,
    /// The tool stage's deadline passed before an LLM round.
    #[error("tool stage deadline passed")]
    ToolDeadlinePassed,
    /// The call failed (transport, HTTP status, timeout).
    #[error("LLM call failed: {0}")]
    Call(String),
    /// The reply failed validation, and no repair was left.
    #[error("invalid reply ({0})")]
    Invalid(String),
    /// Neither the tool service nor its fallback listed the tool schemas.
    #[error("no tool schemas: {0}")]
    NoToolSchemas(String),
}

/// How a memory query failed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum MemoryFailure {
    /// The service answered with an error.
    Refused(String),
    /// The service could not be reached in time.
    Unreachable(String),
}

/// One thing that made a frame's plan other than the normal one.
// `Safety` carries the candidates it weighed; a frame has a handful of these at most, so
// the size is no cost, and a box would only get in the way of matching on them.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq)]
pub enum Degradation {
    /// The keyframe's sync gave up waiting for these parts.
    KeyframeIncomplete(Vec<String>),
    /// An input the node received was unusable.
    InputProblem(String),
    /// No odometry covered the keyframe: planned from standstill.
    NoOdometry,
    /// The LLM's tool selection failed; the embedded selection ran instead.
    ToolSelectionFailed(LlmFailure),
    /// The tool service failed (`why`); `fallback` answered the rest of the frame.
    ToolServiceFailed {
        /// The service and its error.
        why: String,
        /// The fallback that answered, if any.
        fallback: Option<String>,
    },
    /// The memory query failed; `fallback` answered, if any.
    MemoryFailed {
        /// The memory service's name.
        service: String,
        /// How it failed.
        failure: MemoryFailure,
        /// The fallback that answered, if any.
        fallback: Option<String>,
    },
    /// The embedded motion plan was implausible: a comfortable stop replaced it.
    EmbeddedPlanImplausible(MotionError),
    /// The LLM's chain of thought and plan failed; the embedded ones were used.
    ReasoningFailed(LlmFailure),
    /// The LLM's motion plan failed; the embedded plan was used.
    MotionPlanFailed(LlmFailure),
    /// Self-reflection flagged the plan and the safety rule chose another candidate (or
    /// found none clear).
    Safety(SafetyFallback),
}

impl fmt::Display for Degradation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Degradation::KeyframeIncomplete(missing) => {
                write!(f, "keyframe incomplete, missing: {}", missing.join(", "))
            }
            Degradation::InputProblem(p) => write!(f, "input: {p}"),
            Degradation::NoOdometry => {
                f.write_str("no odometry for this keyframe: planned from standstill")
            }
            Degradation::ToolSelectionFailed(e) => {
                write!(f, "tools: {e}; embedded tool selection used")
            }
            Degradation::ToolServiceFailed { why, fallback } => match fallback {
                Some(fb) => write!(f, "tools: {why}; used {fb}"),
                None => write!(f, "tools: {why}; no fallback, perception incomplete"),
            },
            Degradation::MemoryFailed {
                service,
                failure,
                fallback,
            } => {
                match failure {
                    MemoryFailure::Refused(e) => write!(f, "memory: {service} refused: {e}")?,
                    MemoryFailure::Unreachable(e) => write!(f, "memory: {service}: {e}")?,
                }
                match fallback {
                    Some(fb) => write!(f, "; used {fb}"),
                    None => Ok(()),
                }
            }
            Degradation::EmbeddedPlanImplausible(e) => {
                write!(f, "motion plan rejected ({e}); fallback: comfortable stop")
            }
            Degradation::ReasoningFailed(e) => {
                write!(f, "reasoning: {e}; embedded chain of thought and plan used")
            }
            Degradation::MotionPlanFailed(e) => write!(f, "motion plan: {e}; embedded plan used"),
            Degradation::Safety(s) => s.fmt(f),
        }
    }
}

/// The text of `PlanResult.reason`: every degradation, in order, `; `-separated (empty
/// for a normal plan).
pub fn reason_text(degradations: &[Degradation]) -> String {
    degradations
        .iter()
        .map(Degradation::to_string)
        .collect::<Vec<_>>()
        .join("; ")
}
