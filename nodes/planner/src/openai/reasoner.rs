//! The OpenAI-compatible LLM behind the chain's [`Reasoner`] trait: it chooses the tool
//! calls, writes the chain of thought and driving plan in one reply, then the six
//! waypoints; each reply is parsed strictly and repaired once per frame. Whatever it
//! cannot answer, the embedded reasoner's draft answers.

use std::time::Instant;

use agent_driver_llm::Message;
use agent_driver_tools::textframe::TextFrame;
use agent_driver_tools::Frame;

use super::tools::llm_tools;
use super::OpenAiReasoner;
use super::{
    reasoning_prompt, repair_prompt, split_reasoning, system_prompt, Exchange, ReasoningReplyError,
};
use crate::access::BoxFuture;
use crate::chain::tools::{embedded_tools, perception_dump};
use crate::chain::{
    Degradation, LlmFailure, LlmUsage, Perception, PerceptionRequest, Proposal, ProposalRequest,
    Reasoner, Role, Source, Stage, ToolCaller, Trace, TraceStep,
};
use crate::embedded::cot_text;
use crate::finetune::motion_user_message;
use crate::motion::parse_motion_plan;
use crate::plan::DrivingPlan;

/// Counts a call, failed ones too (they reached, or tried to reach, the server).
pub(super) fn record(
    usage: &mut LlmUsage,
    x: Result<Exchange, agent_driver_llm::LlmError>,
) -> Result<Exchange, LlmFailure> {
    usage.calls += 1;
    let x = x.map_err(|e| LlmFailure::Call(e.to_string()))?;
    usage.prompt_tokens += x.prompt_tokens;
    usage.completion_tokens += x.completion_tokens;
    Ok(x)
}

/// Records the system and user messages from `from` on (replies and tool results are
/// recorded where they happen) and returns the new mark.
pub(super) fn trace_prompts(
    stage: Stage,
    messages: &[Message],
    from: usize,
    trace: &mut Trace,
) -> usize {
    for m in &messages[from.min(messages.len())..] {
        let role = match m.role {
            agent_driver_llm::Role::System => Role::System,
            agent_driver_llm::Role::User => Role::User,
            _ => continue,
        };
        trace.push(TraceStep::new(
            stage,
            role,
            m.content.clone().unwrap_or_default(),
        ));
    }
    messages.len()
}

/// Records an LLM reply (its tool calls appended as `call name(args)` lines).
pub(super) fn trace_reply(stage: Stage, x: &Exchange, trace: &mut Trace) {
    let mut text = x.text.clone();
    for (_, name, args) in &x.calls {
        text.push_str(&format!("\ncall {name}({args})"));
    }
    trace.push(TraceStep {
        duration: x.duration,
        prompt_tokens: x.prompt_tokens,
        completion_tokens: x.completion_tokens,
        ..TraceStep::new(stage, Role::Assistant, text)
    });
}

/// Asks, parses, and repairs once (if the frame's repair budget allows).
async fn ask_valid<T, E: std::fmt::Display>(
    r: &OpenAiReasoner,
    (stage, motion): (Stage, bool),
    mut messages: Vec<Message>,
    deadline: Instant,
    trace: &mut Trace,
    parse: impl Fn(&str) -> Result<T, E>,
) -> Result<T, LlmFailure> {
    let mut recorded = 0;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(LlmFailure::DeadlinePassed);
        }
        let x = r.call(messages.clone(), Vec::new(), motion, left).await;
        let x = record(&mut trace.llm, x)?;
        recorded = trace_prompts(stage, &messages, recorded, trace);
        trace_reply(stage, &x, trace);
        match parse(&x.text) {
            Ok(v) => return Ok(v),
            Err(e) => {
                trace.llm.invalid += 1;
                trace.mark_last_failed();
                if trace.llm.repairs_left == 0 {
                    return Err(LlmFailure::Invalid(e.to_string()));
                }
                trace.llm.repairs_left -= 1;
                messages.push(Message::assistant(x.text.clone()));
                messages.push(Message::user(repair_prompt(&e.to_string())));
            }
        }
    }
}

impl OpenAiReasoner {
    /// The chain of thought and driving plan in one reply (when either stage is on), and
    /// the reasoning text the motion prompt carries.
    async fn reasoning(
        &self,
        q: &ProposalRequest<'_>,
        trace: &mut Trace,
    ) -> (Option<DrivingPlan>, String) {
        let (sw, tf) = (&q.cfg.switches, q.cfg.text_frame);
        let mut llm_plan = None;
        let mut thoughts = String::new();
        if sw.chain_of_thought || sw.task_plan {
            let user = format!(
                "{}{}{}\n{}",
                q.ego_prompt,
                q.perception.text,
                q.recall.text,
                reasoning_prompt()
            );
            let msgs = vec![Message::system(system_prompt(tf)), Message::user(user)];
            let deadline = Instant::now() + q.cfg.deadlines.reasoning;
            let parsed = ask_valid(
                self,
                (Stage::Reasoning, false),
                msgs,
                deadline,
                trace,
                |t| {
                    let (th, p) = split_reasoning(t)?;
                    let plan = DrivingPlan::parse(&p)?;
                    Ok::<_, ReasoningReplyError>((th, plan))
                },
            )
            .await;
            match parsed {
                Ok((th, p)) => {
                    thoughts = th;
                    llm_plan = Some(p);
                }
                Err(e) => trace.degrade(Degradation::ReasoningFailed(e)),
            }
        }
        let text = match llm_plan {
            Some(p) if sw.chain_of_thought => {
                format!("{thoughts}\nDriving Plan: {}\n", p.reference_label())
            }
            Some(p) => format!("Driving Plan: {}\n", p.reference_label()),
            // the embedded chain of thought and plan instead
            None => {
                let mut t = if sw.chain_of_thought {
                    cot_text(q.notable, tf)
                } else {
                    String::new()
                };
                if let Some(p) = q.draft.plan {
                    t.push_str(&format!("Driving Plan: {}\n", p.reference_label()));
                }
                t
            }
        };
        (llm_plan, text)
    }

    /// The reasoning, then the six waypoints; the draft where the LLM fails.
    async fn proposal(&self, q: ProposalRequest<'_>, trace: &mut Trace) -> Proposal {
        let (cfg, tf) = (q.cfg, q.cfg.text_frame);
        let (llm_plan, reasoning) = self.reasoning(&q, trace).await;
        let user =
            motion_user_message(q.ego_prompt, &q.perception.text, &q.recall.text, &reasoning);
        let msgs = vec![Message::system(system_prompt(tf)), Message::user(user)];
        let (speed, limits) = (q.ego.speed(), &cfg.limits);
        let deadline = Instant::now() + cfg.deadlines.motion;
        let parsed = ask_valid(
            self,
            (Stage::MotionPlan, true),
            msgs,
            deadline,
            trace,
            |t| parse_motion_plan(t, tf, speed, limits),
        )
        .await;
        match parsed {
            Ok(w) => Proposal {
                waypoints: w,
                source: Source::Llm,
                plan: if cfg.switches.task_plan {
                    Some(
                        llm_plan
                            .unwrap_or_else(|| DrivingPlan::label_future(q.ego.last_step(), &w)),
                    )
                } else {
                    q.draft.plan
                },
            },
            Err(e) => {
                trace.degrade(Degradation::MotionPlanFailed(e));
                Proposal {
                    source: Source::Fallback,
                    ..*q.draft
                }
            }
        }
    }
}

impl Reasoner for OpenAiReasoner {
    fn name(&self) -> &'static str {
        "openai"
    }

    fn perceive<'a, 'c: 'a>(
        &'a self,
        q: PerceptionRequest<'a>,
        caller: &'a mut ToolCaller<'c>,
        trace: &'a mut Trace,
    ) -> BoxFuture<'a, Perception> {
        Box::pin(async move {
            let tf = q.cfg.text_frame;
            let asked =
                llm_tools(self, (q.stamp, tf, q.ego_prompt), q.services, caller, trace).await;
            match asked {
                Ok(p) => p,
                Err(e) => {
                    trace.degrade(Degradation::ToolSelectionFailed(e));
                    embedded_tools(q.stamp, q.ego, tf, &q.cfg.embedded, caller, trace).await
                }
            }
        })
    }

    fn perceive_without_tools(
        &self,
        frame: &Frame,
        tf: TextFrame,
        trace: &mut Trace,
    ) -> Perception {
        // the "all perception in the prompt" variant: no function choice, everything
        let text = perception_dump(frame, tf);
        trace.note(
            Stage::Tools,
            format!("tool use switched off: the whole perception goes into the prompt\n{text}"),
        );
        Perception {
            text,
            objects: Vec::new(),
        }
    }

    fn propose<'a>(
        &'a self,
        q: ProposalRequest<'a>,
        trace: &'a mut Trace,
    ) -> BoxFuture<'a, Proposal> {
        Box::pin(self.proposal(q, trace))
    }
}
