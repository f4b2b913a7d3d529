//! The LLM's tool use: all at once (one call offering every schema, and one follow-up
//! from the frame's repair budget when a call failed, its error fed back), or per module
//! (the reference's YES/NO question and function round per module).

use std::time::Instant;

use agent_driver_interfaces::builtin_interfaces::msg::Time;
use agent_driver_llm::{Message, Tool};
use agent_driver_tools::textframe::TextFrame;
use agent_driver_tools::Module;
use serde_json::Value;

use super::reasoner::{record, trace_prompts, trace_reply};
use super::{
    is_yes, module_function_prompt, module_question, system_prompt, tool_prompt, tool_retry_prompt,
    Exchange, OpenAiReasoner, ToolProtocol,
};
use crate::chain::tools::with_deadline;
use crate::chain::{LlmFailure, Perception, Services, Stage, ToolCaller, Trace};
use crate::embedded::{attach_predictions, objects_from_json};

/// The tool conversation of one frame.
struct ToolTalk<'r, 'c, 'd> {
    r: &'r OpenAiReasoner,
    stamp: &'r Time,
    caller: &'c mut ToolCaller<'d>,
    messages: Vec<Message>,
    recorded: usize,
    /// Tool calls still allowed this frame.
    budget: usize,
    /// JSON results of the calls that worked.
    results: Vec<Value>,
    texts: Vec<String>,
}

impl ToolTalk<'_, '_, '_> {
    /// One LLM call offering `tools`; its tool calls are executed and their results (or
    /// errors) appended to the conversation. Returns the reply and whether a call failed.
    async fn round(
        &mut self,
        tools: Vec<Tool>,
        trace: &mut Trace,
    ) -> Result<(Exchange, bool), LlmFailure> {
        self.recorded = trace_prompts(Stage::Tools, &self.messages, self.recorded, trace);
        let left = self
            .caller
            .deadline
            .saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(LlmFailure::ToolDeadlinePassed);
        }
        let x = self.r.call(self.messages.clone(), tools, false, left).await;
        let x = record(&mut trace.llm, x)?;
        trace_reply(Stage::Tools, &x, trace);
        let calls: Vec<agent_driver_llm::ToolCall> = x
            .calls
            .iter()
            .map(|(id, name, arguments)| agent_driver_llm::ToolCall {
                id: id.clone(),
                name: name.clone(),
                arguments: arguments.clone(),
            })
            .collect();
        if calls.is_empty() {
            self.messages.push(Message::assistant(x.text.clone()));
            self.recorded = self.messages.len();
            return Ok((x, false));
        }
        let content = (!x.text.is_empty()).then(|| x.text.clone());
        self.messages
            .push(Message::assistant_tool_calls(content, calls.clone()));
        let mut failed = false;
        for c in &calls {
            let result = if self.budget == 0 {
                failed = true;
                format!(
                    "error: not executed: at most {} tool calls per frame",
                    self.r.settings.max_tool_calls
                )
            } else {
                self.budget -= 1;
                match self
                    .caller
                    .call_any(self.stamp, &c.name, &c.arguments, trace)
                    .await
                {
                    Some(reply) if reply.ok => {
                        self.texts.push(reply.text.clone());
                        let text = reply.text.clone();
                        self.results.push(reply.json);
                        text
                    }
                    Some(reply) => {
                        failed = true;
                        format!("error: {}", reply.error)
                    }
                    None => {
                        failed = true;
                        "error: the tool library is unreachable".to_string()
                    }
                }
            };
            self.messages
                .push(Message::tool_result(c.id.clone(), result));
        }
        self.recorded = self.messages.len();
        Ok((x, failed))
    }
}

/// Tool schemas of `module` (all when `None`), from the service or its fallback.
async fn schemas_of(
    services: &Services<'_>,
    module: Option<Module>,
    deadline: Instant,
) -> Result<Vec<Tool>, LlmFailure> {
    let left = deadline.saturating_duration_since(Instant::now());
    let schemas = match with_deadline(left, services.tools.list_tools(module)).await {
        Ok(s) => s,
        Err(e) => match services.tools_fallback {
            Some(fb) => fb
                .list_tools(module)
                .await
                .map_err(|e2| LlmFailure::NoToolSchemas(format!("{e}; {e2}")))?,
            None => return Err(LlmFailure::NoToolSchemas(e.to_string())),
        },
    };
    Ok(schemas
        .iter()
        .filter_map(|v| Tool::from_openai_json(v).ok())
        .collect())
}

/// The LLM tool stage: the conversation, then the objects and texts of what it called.
pub(super) async fn llm_tools(
    r: &OpenAiReasoner,
    (stamp, tf, ego_prompt): (&Time, TextFrame, &str),
    services: &Services<'_>,
    caller: &mut ToolCaller<'_>,
    trace: &mut Trace,
) -> Result<Perception, LlmFailure> {
    let deadline = caller.deadline;
    let mut talk = ToolTalk {
        r,
        stamp,
        caller,
        messages: vec![Message::system(format!(
            "{}\n{ego_prompt}",
            system_prompt(tf)
        ))],
        recorded: 0,
        budget: r.settings.max_tool_calls,
        results: Vec::new(),
        texts: Vec::new(),
    };
    match r.settings.protocol {
        ToolProtocol::AllAtOnce => {
            let tools = schemas_of(services, None, deadline).await?;
            talk.messages
                .push(Message::user(tool_prompt(r.settings.max_tool_calls)));
            let (_, failed) = talk.round(tools.clone(), trace).await?;
            if failed && talk.budget > 0 && trace.llm.repairs_left > 0 {
                trace.llm.repairs_left -= 1;
                talk.messages.push(Message::user(tool_retry_prompt()));
                // a failing follow-up keeps what the first round gathered
                if let Err(e) = talk.round(tools, trace).await {
                    trace.note(Stage::Tools, format!("follow-up failed: {e}"));
                }
            }
        }
        ToolProtocol::PerModule => {
            for module in Module::ALL {
                talk.messages.push(Message::user(module_question(module)));
                let (x, _) = talk.round(Vec::new(), trace).await?;
                if !is_yes(&x.text) {
                    continue;
                }
                let tools = schemas_of(services, Some(module), deadline).await?;
                let names: Vec<String> = tools.iter().map(|t| t.name.clone()).collect();
                talk.messages
                    .push(Message::user(module_function_prompt(module, &names)));
                talk.round(tools, trace).await?;
            }
        }
    }
    let mut objects = Vec::new();
    for j in &talk.results {
        for o in objects_from_json(j, tf) {
            if !objects
                .iter()
                .any(|e: &crate::embedded::SeenObject| e.id == o.id)
            {
                objects.push(o);
            }
        }
    }
    for j in &talk.results {
        attach_predictions(&mut objects, j, tf);
    }
    Ok(Perception::from_texts(&talk.texts, objects))
}
