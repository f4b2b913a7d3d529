//! What an LLM reasoner says and how it is set: its settings, the prompts of the
//! reference's stages (in our text frame) and the parsing of its reasoning reply. Plain
//! text, no HTTP client: the fine-tuning export writes exactly what the `openai` reasoner
//! (crate feature `openai`) sends, and the node's parameters map onto the settings.

use agent_driver_tools::textframe::TextFrame;

/// How the LLM chooses perception functions.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ToolProtocol {
    /// One call offering every schema (plus one follow-up when a call failed): the
    /// default, at most 4 LLM calls per frame in all.
    #[default]
    AllAtOnce,
    /// The reference's protocol: per module a YES/NO question, then on `YES` one function
    /// round offering that module's schemas (up to 8 tool-stage calls).
    PerModule,
}

impl ToolProtocol {
    /// Parses the parameter spelling (`all_at_once`, `per_module`).
    pub fn parse(s: &str) -> Option<ToolProtocol> {
        match s {
            "all_at_once" => Some(ToolProtocol::AllAtOnce),
            "per_module" => Some(ToolProtocol::PerModule),
            _ => None,
        }
    }
}

/// Settings of the openai reasoner.
#[derive(Clone, Debug)]
pub struct OpenAiSettings {
    /// How functions are chosen.
    pub protocol: ToolProtocol,
    /// At most this many tool calls are executed per frame.
    pub max_tool_calls: usize,
    /// Send the waypoint grammar as a constraint (to llama.cpp and vLLM servers).
    pub constrained_motion: bool,
    /// Temperature (the reference uses 0).
    pub temperature: f64,
}

impl Default for OpenAiSettings {
    fn default() -> Self {
        OpenAiSettings {
            protocol: ToolProtocol::AllAtOnce,
            max_tool_calls: 6,
            constrained_motion: true,
            temperature: 0.0,
        }
    }
}

/// The role text of every call.
pub fn system_prompt(tf: TextFrame) -> String {
    format!(
        "You are the planner of an autonomous car. Coordinates: {}; waypoints are 0.5 s apart. \
         You get the ego state, perception results from tools, traffic rules and past experience, \
         and you answer exactly in the format asked for.",
        tf.describe()
    )
}

/// The tool-use request: all schemas, the ego prompt.
pub fn tool_prompt(max_calls: usize) -> String {
    format!(
        "Call the perception functions you need to plan the next 3 seconds (at most {max_calls} \
         calls; detections and predictions matter most, and the lane dividers or shoulders \
         near the ego). Call them now; do not answer in text."
    )
}

/// The follow-up after tool calls that failed: their errors are in the tool results.
pub fn tool_retry_prompt() -> &'static str {
    "Some calls failed; their errors are in the results above. Correct them if the \
     information is needed, or answer DONE."
}

/// The per-module question (answered YES or NO, as in the reference).
pub fn module_question(module: agent_driver_tools::Module) -> String {
    let what = match module {
        agent_driver_tools::Module::Detection => {
            "object detections (positions and sizes of nearby objects)"
        }
        agent_driver_tools::Module::Prediction => "predicted future trajectories of objects",
        agent_driver_tools::Module::Occupancy => {
            "the occupancy forecast (whether locations are occupied at future times)"
        }
        agent_driver_tools::Module::Map => {
            "map information (drivable area, lane dividers, shoulders, crossings)"
        }
    };
    format!("Do you need {what} to plan the next 3 seconds? Answer YES or NO only.")
}

/// Whether a module answer means yes (the reference takes exactly `YES`; we accept
/// case and trailing punctuation).
pub fn is_yes(reply: &str) -> bool {
    let t = reply.trim().trim_end_matches(['.', '!']).trim();
    t.eq_ignore_ascii_case("yes")
}

/// The per-module function round.
pub fn module_function_prompt(module: agent_driver_tools::Module, names: &[String]) -> String {
    format!(
        "Call the {} functions you need (available: {}); do not repeat a call already made.",
        module.name(),
        names.join(", ")
    )
}

/// The reasoning request.
pub fn reasoning_prompt() -> &'static str {
    "Think about the notable objects (ahead of the ego, or within 1.5 m) and their potential \
     effects, then choose the driving plan. Answer exactly in this form:\n\
     Thoughts:\n - Notable Objects: <object and position>\n   Potential Effects: <effect>\n\
     Driving Plan: <BEHAVIOUR> WITH <SPEED>\n\
     BEHAVIOUR is one of MOVE FORWARD, CHANGE LANE TO LEFT, CHANGE LANE TO RIGHT, TURN LEFT, \
     TURN RIGHT, STOP; SPEED is one of A CONSTANT SPEED, A DECELERATION, A QUICK DECELERATION, \
     A DECELERATION TO ZERO, AN ACCELERATION, A QUICK ACCELERATION; STOP takes no speed."
}

/// The motion request.
pub fn motion_prompt() -> &'static str {
    "Plan a safe 3-second trajectory of 6 waypoints. Answer only with the list \
     [(x1,y1),(x2,y2),(x3,y3),(x4,y4),(x5,y5),(x6,y6)]."
}

/// The repair request after an invalid reply.
pub fn repair_prompt(error: &str) -> String {
    format!("Your answer was not valid: {error}. Answer again, exactly in the form asked for.")
}

/// Why a reasoning reply was rejected.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ReasoningReplyError {
    /// No `Driving Plan:` line.
    #[error("no 'Driving Plan:' line")]
    NoPlanLine,
    /// The thoughts do not open the reply.
    #[error("the reply must start with 'Thoughts:'")]
    NoThoughts,
    /// The plan line names no plan of the 31.
    #[error(transparent)]
    Plan(#[from] crate::plan::PlanParseError),
}

/// Splits a reasoning reply into its thoughts and the plan text after `Driving Plan:`.
pub fn split_reasoning(reply: &str) -> Result<(String, String), ReasoningReplyError> {
    let lower = reply.to_ascii_lowercase();
    let at = lower
        .rfind("driving plan:")
        .ok_or(ReasoningReplyError::NoPlanLine)?;
    let thoughts = reply[..at].trim().to_string();
    let plan = reply[at..].lines().next().unwrap_or_default().to_string();
    if !thoughts.starts_with("Thoughts:") {
        return Err(ReasoningReplyError::NoThoughts);
    }
    Ok((thoughts, plan))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reasoning_replies_split_into_thoughts_and_plan() {
        let (t, p) = split_reasoning(
            "Thoughts:\n - Notable Objects: car at (0.5,10.0)\n   Potential Effects: slow down\nDriving Plan: MOVE FORWARD WITH A DECELERATION",
        )
        .unwrap();
        assert!(t.ends_with("slow down"));
        assert_eq!(p, "Driving Plan: MOVE FORWARD WITH A DECELERATION");
        assert!(split_reasoning("MOVE FORWARD").is_err());
        assert!(split_reasoning("Driving Plan: STOP").is_err());
    }

    #[test]
    fn module_answers_and_protocol_names_parse() {
        assert!(is_yes("YES") && is_yes(" yes.") && is_yes("Yes!"));
        assert!(!is_yes("NO") && !is_yes("yes, the detections") && !is_yes(""));
        assert_eq!(
            ToolProtocol::parse("per_module"),
            Some(ToolProtocol::PerModule)
        );
        assert_eq!(
            ToolProtocol::parse("all_at_once"),
            Some(ToolProtocol::AllAtOnce)
        );
        assert_eq!(ToolProtocol::parse("both"), None);
    }
}
