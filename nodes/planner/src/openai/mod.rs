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

mod reasoner;
mod tools;

use std::time::Duration;

pub use crate::prompts::*;
use agent_driver_llm::{
    ChatRequest, Constraint, LlmClient, LlmError, Message, ServerFlavor, Tool, ToolChoice,
    WAYPOINTS_GBNF,
};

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
        // a grammar only where the server takes one; elsewhere the strict parser decides
        if motion
            && self.settings.constrained_motion
            && matches!(
                // detection asks `GET /models` once; a hung server must not cost more
                tokio::time::timeout(deadline, self.client.flavor()).await,
                Ok(ServerFlavor::Llamacpp | ServerFlavor::Vllm)
            )
        {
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
