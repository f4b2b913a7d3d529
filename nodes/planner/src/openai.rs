//! The `openai` reasoner: any OpenAI-compatible chat-completions server through
//! `agent_driver_llm`. The default protocol makes at most 4 calls per frame:
//!
//! 1. tool use: the tool server's schemas offered at once, the calls the model makes
//!    executed through `CallTool`;
//! 2. chain of thought and driving plan in one reply (`Thoughts: ...` then
//!    `Driving Plan: ...`, the plan parsed strictly);
//! 3. motion plan: six waypoints, with the waypoint grammar as a constraint where the
//!    server supports one, parsed strictly;
//! 4. one repair prompt for the first invalid reply of 2 or 3.
//!
//! Whatever is still invalid after that, or fails (timeout, HTTP error), is answered by
//! the embedded reasoner for that stage, and `reason` says so.

use std::time::Duration;

use agent_driver_llm::{
    ChatRequest, Constraint, LlmClient, LlmError, Message, Tool, ToolChoice, WAYPOINTS_GBNF,
};
use agent_driver_tools::textframe::TextFrame;

/// Settings of the openai reasoner.
#[derive(Clone, Debug)]
pub struct OpenAiSettings {
    /// At most this many tool calls are executed per frame.
    pub max_tool_calls: usize,
    /// Send the waypoint grammar as a constraint.
    pub constrained_motion: bool,
    /// Temperature (the reference uses 0).
    pub temperature: f64,
}

impl Default for OpenAiSettings {
    fn default() -> Self {
        OpenAiSettings {
            max_tool_calls: 6,
            constrained_motion: true,
            temperature: 0.0,
        }
    }
}

/// An LLM client with the prompts of the chain.
#[derive(Clone)]
pub struct OpenAiReasoner {
    /// The client.
    pub client: LlmClient,
    /// Settings.
    pub settings: OpenAiSettings,
}

impl std::fmt::Debug for OpenAiReasoner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OpenAiReasoner")
            .field("settings", &self.settings)
            .finish_non_exhaustive()
    }
}

/// One LLM exchange, for the trace and the counters.
#[derive(Clone, Debug, Default)]
pub struct Exchange {
    /// Reply text (empty when the reply was only tool calls, or on error).
    pub text: String,
    /// Tool calls asked for: (id, name, arguments).
    pub calls: Vec<(String, String, String)>,
    /// Prompt tokens.
    pub prompt_tokens: u32,
    /// Completion tokens.
    pub completion_tokens: u32,
    /// Seconds.
    pub duration: f64,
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

impl OpenAiReasoner {
    /// One chat call within `deadline`.
    pub async fn call(
        &self,
        messages: Vec<Message>,
        tools: Vec<Tool>,
        motion: bool,
        deadline: Duration,
    ) -> Result<Exchange, LlmError> {
        let mut req = ChatRequest::new(messages);
        req.temperature = Some(self.settings.temperature);
        req.deadline = Some(deadline);
        if !tools.is_empty() {
            req.tools = tools;
            req.tool_choice = ToolChoice::Auto;
        }
        if motion && self.settings.constrained_motion {
            req.constraint = Constraint::Grammar(WAYPOINTS_GBNF.into());
        }
        let t0 = std::time::Instant::now();
        let r = self.client.chat(&req).await?;
        let usage = r.usage.unwrap_or_default();
        Ok(Exchange {
            text: r.content.clone().unwrap_or_default(),
            calls: r
                .tool_calls
                .iter()
                .map(|c| (c.id.clone(), c.name.clone(), c.arguments.clone()))
                .collect(),
            prompt_tokens: usage.prompt_tokens.min(u64::from(u32::MAX)) as u32,
            completion_tokens: usage.completion_tokens.min(u64::from(u32::MAX)) as u32,
            duration: t0.elapsed().as_secs_f64(),
        })
    }
}

/// Splits a reasoning reply into its thoughts and the plan text after `Driving Plan:`.
pub fn split_reasoning(reply: &str) -> Result<(String, String), String> {
    let lower = reply.to_ascii_lowercase();
    let at = lower
        .rfind("driving plan:")
        .ok_or_else(|| "no 'Driving Plan:' line".to_string())?;
    let thoughts = reply[..at].trim().to_string();
    let plan = reply[at..].lines().next().unwrap_or_default().to_string();
    if !thoughts.starts_with("Thoughts:") {
        return Err("the reply must start with 'Thoughts:'".into());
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
}
