//! The per-frame chain (DESIGN section 7): ego prompt, tool use, memory, chain of
//! thought, task plan, motion plan, self-reflection, and the fallback. Every stage has a
//! deadline, records a trace step and its latency, and can be switched off; whatever
//! fails, the chain returns six plausible waypoints and says why in `reason`.

use std::future::Future;
use std::time::{Duration, Instant};

use agent_driver_interfaces::agent_driver_msgs::srv::{QueryMemoryRequest, QueryMemoryResponse};
use agent_driver_interfaces::builtin_interfaces::msg::Time;
use agent_driver_memory::ExperienceKey;
use agent_driver_tools::frame::Vec2;
use agent_driver_tools::textframe::{num, TextFrame};
use agent_driver_tools::{Frame, ToolParams, ToolRegistry};
use serde::Serialize;
use serde_json::Value;

use crate::access::{poll_ready, AccessError, LocalTools, MemoryAccess, ToolAccess, ToolReply};
pub use crate::config::{ChainConfig, StageDeadlines, StageSwitches};
use crate::ego::EgoState;
use crate::embedded::{
    attach_predictions, blend, cot_text, detection_call, kinematic_plan, motion_plan,
    notable_objects, objects_from_json, prediction_call, EmbeddedParams, NotableObject, SeenObject,
};
use crate::finetune::{experience_text, motion_user_message};
use crate::motion::{
    check_plausible, comfortable_stop, parse_motion_plan, waypoints_text, Waypoints, WAYPOINTS,
};
use crate::openai::{
    is_yes, module_function_prompt, module_question, reasoning_prompt, repair_prompt,
    split_reasoning, system_prompt, tool_prompt, tool_retry_prompt, Exchange, OpenAiReasoner,
    ToolProtocol,
};
use crate::plan::DrivingPlan;
use crate::reflect::reflect;
use crate::safety::{publish_safe_plan, CandidateKind, Checks, FlaggedPlan};
use agent_driver_llm::{Message, Tool};

/// Which reasoner answers the reasoning stages.
#[derive(Clone, Debug, Default)]
pub enum Reasoner {
    /// Rules, offline, deterministic.
    #[default]
    Embedded,
    /// An OpenAI-compatible LLM, with the embedded reasoner as its fallback.
    OpenAi(Box<OpenAiReasoner>),
}

impl Reasoner {
    /// Name for the trace.
    pub fn name(&self) -> &'static str {
        match self {
            Reasoner::Embedded => "embedded",
            Reasoner::OpenAi(_) => "openai",
        }
    }
}

/// LLM counters of one frame.
#[derive(Clone, Copy, Debug, Default)]
struct LlmCount {
    calls: u32,
    prompt: u32,
    completion: u32,
    invalid: u32,
    repairs_left: u32,
}

impl LlmCount {
    /// Counts a call, failed ones too (they reached, or tried to reach, the server).
    fn record(
        &mut self,
        x: Result<Exchange, agent_driver_llm::LlmError>,
    ) -> Result<Exchange, String> {
        self.calls += 1;
        let x = x.map_err(|e| format!("LLM call failed: {e}"))?;
        self.prompt += x.prompt_tokens;
        self.completion += x.completion_tokens;
        Ok(x)
    }
}

/// Asks, parses, and repairs once (if the frame's repair budget allows).
#[allow(clippy::too_many_arguments)]
async fn ask_valid<T>(
    r: &OpenAiReasoner,
    stage: &str,
    mut messages: Vec<Message>,
    motion: bool,
    deadline: Instant,
    count: &mut LlmCount,
    steps: &mut Vec<TraceStep>,
    parse: impl Fn(&str) -> Result<T, String>,
) -> Result<(T, String), String> {
    let mut recorded = 0;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err("stage deadline passed".into());
        }
        let x = r.call(messages.clone(), Vec::new(), motion, left).await;
        let x = count.record(x)?;
        recorded = trace_prompts(stage, &messages, recorded, steps);
        trace_reply(stage, &x, steps);
        match parse(&x.text) {
            Ok(v) => return Ok((v, x.text)),
            Err(e) => {
                count.invalid += 1;
                if let Some(last) = steps.last_mut() {
                    last.ok = false;
                }
                if count.repairs_left == 0 {
                    return Err(format!("invalid reply ({e})"));
                }
                count.repairs_left -= 1;
                messages.push(Message::assistant(x.text.clone()));
                messages.push(Message::user(repair_prompt(&e)));
            }
        }
    }
}

/// Records the system and user messages from `from` on (replies and tool results are
/// recorded where they happen) and returns the new mark.
fn trace_prompts(
    stage: &str,
    messages: &[Message],
    from: usize,
    steps: &mut Vec<TraceStep>,
) -> usize {
    for m in &messages[from.min(messages.len())..] {
        let role = match m.role {
            agent_driver_llm::Role::System => "system",
            agent_driver_llm::Role::User => "user",
            _ => continue,
        };
        steps.push(TraceStep {
            stage: stage.into(),
            role: role.into(),
            text: m.content.clone().unwrap_or_default(),
            ok: true,
            ..TraceStep::default()
        });
    }
    messages.len()
}

/// Records an LLM reply (its tool calls appended as `call name(args)` lines).
fn trace_reply(stage: &str, x: &Exchange, steps: &mut Vec<TraceStep>) {
    let mut text = x.text.clone();
    for (_, name, args) in &x.calls {
        text.push_str(&format!("\ncall {name}({args})"));
    }
    steps.push(TraceStep {
        stage: stage.into(),
        role: "assistant".into(),
        text,
        ok: true,
        duration: x.duration,
        prompt_tokens: x.prompt_tokens,
        completion_tokens: x.completion_tokens,
        ..TraceStep::default()
    });
}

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
        count: &mut LlmCount,
        steps: &mut Vec<TraceStep>,
    ) -> Result<(Exchange, bool), String> {
        self.recorded = trace_prompts("tools", &self.messages, self.recorded, steps);
        let left = self
            .caller
            .deadline
            .saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err("tool stage deadline passed".into());
        }
        let x = self.r.call(self.messages.clone(), tools, false, left).await;
        let x = count.record(x)?;
        trace_reply("tools", &x, steps);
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
                    .call_any(self.stamp, &c.name, &c.arguments, steps)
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
    module: Option<agent_driver_tools::Module>,
    deadline: Instant,
) -> Result<Vec<Tool>, String> {
    let left = deadline.saturating_duration_since(Instant::now());
    let schemas = match with_deadline(left, services.tools.list_tools(module)).await {
        Ok(s) => s,
        Err(e) => match services.tools_fallback {
            Some(fb) => fb
                .list_tools(module)
                .await
                .map_err(|e2| format!("no tool schemas: {e}; {e2}"))?,
            None => return Err(format!("no tool schemas: {e}")),
        },
    };
    Ok(schemas
        .iter()
        .filter_map(|v| Tool::from_openai_json(v).ok())
        .collect())
}

/// The LLM tool stage. All at once: one call offering every schema, and one follow-up
/// (from the frame's repair budget) when a call failed, its error fed back. Per module:
/// the reference's YES/NO question and function round per module.
#[allow(clippy::too_many_arguments)]
async fn llm_tools(
    r: &OpenAiReasoner,
    stamp: &Time,
    tf: TextFrame,
    ego_prompt: &str,
    services: &Services<'_>,
    caller: &mut ToolCaller<'_>,
    count: &mut LlmCount,
    steps: &mut Vec<TraceStep>,
) -> Result<Perception, String> {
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
            let (_, failed) = talk.round(tools.clone(), count, steps).await?;
            if failed && talk.budget > 0 && count.repairs_left > 0 {
                count.repairs_left -= 1;
                talk.messages.push(Message::user(tool_retry_prompt()));
                // a failing follow-up keeps what the first round gathered
                if let Err(e) = talk.round(tools, count, steps).await {
                    steps.push(TraceStep::note("tools", format!("follow-up failed: {e}")));
                }
            }
        }
        ToolProtocol::PerModule => {
            for module in agent_driver_tools::Module::ALL {
                talk.messages.push(Message::user(module_question(module)));
                let (x, _) = talk.round(Vec::new(), count, steps).await?;
                if !is_yes(&x.text) {
                    continue;
                }
                let tools = schemas_of(services, Some(module), deadline).await?;
                let names: Vec<String> = tools.iter().map(|t| t.name.clone()).collect();
                talk.messages
                    .push(Message::user(module_function_prompt(module, &names)));
                talk.round(tools, count, steps).await?;
            }
        }
    }
    let mut out = Perception::default();
    for j in &talk.results {
        for o in objects_from_json(j, tf) {
            if !out.objects.iter().any(|e| e.id == o.id) {
                out.objects.push(o);
            }
        }
    }
    for j in &talk.results {
        attach_predictions(&mut out.objects, j, tf);
    }
    out.text = if talk.texts.is_empty() {
        String::new()
    } else {
        format!("*****Perception Results:*****\n{}\n", talk.texts.join("\n"))
    };
    Ok(out)
}

/// The services a chain uses, each with an optional in-process fallback.
#[derive(Clone, Copy)]
pub struct Services<'a> {
    /// Tool calls.
    pub tools: &'a dyn ToolAccess,
    /// Used when `tools` fails (the planner's own frame).
    pub tools_fallback: Option<&'a dyn ToolAccess>,
    /// Memory queries.
    pub memory: &'a dyn MemoryAccess,
    /// Used when `memory` fails.
    pub memory_fallback: Option<&'a dyn MemoryAccess>,
}

/// One keyframe's inputs.
#[derive(Clone, Copy, Debug)]
pub struct FrameInputs<'a> {
    /// The keyframe stamp (tool calls name it).
    pub stamp: &'a Time,
    /// Ego state.
    pub ego: &'a EgoState,
    /// The perception frame (for self-reflection and the in-process tools).
    pub frame: &'a Frame,
    /// Parts of the keyframe that did not arrive.
    pub missing: &'a [&'static str],
}

/// Where the published waypoints came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Source {
    /// The LLM's motion plan.
    Llm,
    /// The embedded reasoner's motion plan.
    Embedded,
    /// The fallback (the embedded plan after an LLM failure, or the comfortable stop).
    Fallback,
    /// Self-reflection changed the plan.
    Reflected,
}

impl Source {
    /// As `PlanResult.source`.
    pub fn as_str(self) -> &'static str {
        match self {
            Source::Llm => "llm",
            Source::Embedded => "embedded",
            Source::Fallback => "fallback",
            Source::Reflected => "reflected",
        }
    }
}

/// One step of the reasoning trace (as `agent_driver_msgs/ReasoningStep`).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TraceStep {
    /// ego | tools | memory | chain_of_thought | task_plan | motion_plan | reflection | fallback
    pub stage: String,
    /// system | user | assistant | tool | note
    pub role: String,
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
    fn note(stage: &str, text: impl Into<String>) -> TraceStep {
        TraceStep {
            stage: stage.into(),
            role: "note".into(),
            text: text.into(),
            ok: true,
            ..TraceStep::default()
        }
    }
}

/// The chain's answer for one frame.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrameOutcome {
    /// The waypoints to publish (base_link).
    pub waypoints: Waypoints,
    /// The motion plan before self-reflection.
    pub before_reflection: Waypoints,
    /// The driving plan, when task planning ran.
    pub plan: Option<DrivingPlan>,
    /// Where the waypoints came from.
    pub source: Source,
    /// Why (empty for a normal plan; otherwise every fallback taken, `; `-separated).
    pub reason: String,
    /// Self-reflection flagged the plan.
    pub collided_before: bool,
    /// The published plan still collides (as far as the check knows).
    pub collided_after: bool,
    /// Wall time per stage, seconds.
    pub latencies: Vec<(String, f64)>,
    /// The trace.
    pub steps: Vec<TraceStep>,
    /// Notable objects of the chain of thought.
    pub notable: Vec<NotableObject>,
    /// LLM calls made.
    pub llm_calls: u32,
    /// LLM prompt tokens.
    pub prompt_tokens: u32,
    /// LLM completion tokens.
    pub completion_tokens: u32,
    /// LLM replies that failed validation.
    pub invalid_outputs: u32,
    /// Tool calls made (answered by either the service or the fallback).
    pub tool_calls: u32,
    /// Reasoner name.
    pub reasoner: &'static str,
}

/// What the tool stage gathered.
#[derive(Clone, Debug, Default)]
struct Perception {
    text: String,
    objects: Vec<SeenObject>,
}

/// What the memory stage gathered.
#[derive(Clone, Debug, Default)]
struct Recall {
    text: String,
    commonsense: String,
    experience: Option<(Waypoints, f64, String)>,
}

/// Calls with a fallback: once the primary fails, the rest of the frame uses the fallback.
struct ToolCaller<'a> {
    primary: &'a dyn ToolAccess,
    fallback: Option<&'a dyn ToolAccess>,
    failed: Option<String>,
    deadline: Instant,
}

impl ToolCaller<'_> {
    /// A call whose reply worked.
    async fn call(
        &mut self,
        stamp: &Time,
        name: &str,
        args: &str,
        steps: &mut Vec<TraceStep>,
    ) -> Option<ToolReply> {
        self.call_any(stamp, name, args, steps)
            .await
            .filter(|r| r.ok)
    }

    /// A call, its reply whether it worked or not (`None`: nothing could answer).
    async fn call_any(
        &mut self,
        stamp: &Time,
        name: &str,
        args: &str,
        steps: &mut Vec<TraceStep>,
    ) -> Option<ToolReply> {
        let t0 = Instant::now();
        let mut reply = None;
        let mut via = self.primary.name().to_string();
        if self.failed.is_none() {
            let left = self.deadline.saturating_duration_since(t0);
            match with_deadline(left, self.primary.call_tool(stamp, name, args)).await {
                Ok(r) => reply = Some(r),
                Err(e) => self.failed = Some(format!("{}: {e}", self.primary.name())),
            }
        }
        if reply.is_none() {
            if let Some(fb) = self.fallback {
                via = fb.name().to_string();
                // the fallback is in-process: no deadline of its own
                reply = fb.call_tool(stamp, name, args).await.ok();
            }
        }
        let duration = t0.elapsed().as_secs_f64();
        let step = match &reply {
            Some(r) => TraceStep {
                stage: "tools".into(),
                role: "tool".into(),
                text: format!(
                    "{}\n(answered by {via})",
                    if r.ok {
                        r.text.clone()
                    } else {
                        format!("error: {}", r.error)
                    }
                ),
                tool_name: name.into(),
                arguments: args.into(),
                ok: r.ok,
                duration,
                ..TraceStep::default()
            },
            None => TraceStep {
                stage: "tools".into(),
                role: "tool".into(),
                text: format!(
                    "not called: {}",
                    self.failed.as_deref().unwrap_or("no tool access")
                ),
                tool_name: name.into(),
                arguments: args.into(),
                ok: false,
                duration,
                ..TraceStep::default()
            },
        };
        steps.push(step);
        reply
    }
}

async fn with_deadline<T>(
    left: Duration,
    f: impl Future<Output = Result<T, AccessError>>,
) -> Result<T, AccessError> {
    if left.is_zero() {
        return Err(AccessError("stage deadline passed".into()));
    }
    // outside a runtime (the memory builder's in-process tools) nothing can wait
    if tokio::runtime::Handle::try_current().is_err() {
        return f.await;
    }
    match tokio::time::timeout(left, f).await {
        Ok(r) => r,
        Err(_) => Err(AccessError(format!("no answer within {left:?}"))),
    }
}

/// The embedded tool stage: the rule-chosen calls and what they returned.
async fn embedded_tools(
    stamp: &Time,
    ego: &EgoState,
    tf: TextFrame,
    p: &EmbeddedParams,
    caller: &mut ToolCaller<'_>,
    steps: &mut Vec<TraceStep>,
) -> Perception {
    let mut out = Perception::default();
    let mut texts = Vec::new();
    let (name, args) = detection_call(ego, tf, p);
    if let Some(r) = caller.call(stamp, &name, &args, steps).await {
        out.objects = objects_from_json(&r.json, tf);
        texts.push(r.text);
    }
    if let Some((name, args)) = prediction_call(&out.objects, p) {
        if let Some(r) = caller.call(stamp, &name, &args, steps).await {
            attach_predictions(&mut out.objects, &r.json, tf);
            texts.push(r.text);
        }
    }
    if p.ask_map {
        if let Some(r) = caller
            .call(stamp, "get_current_shoulder", "{}", steps)
            .await
        {
            texts.push(r.text);
        }
    }
    out.text = if texts.is_empty() {
        String::new()
    } else {
        format!("*****Perception Results:*****\n{}\n", texts.join("\n"))
    };
    out
}

/// The functions whose answers, together, are the whole perception of a frame.
const PERCEPTION_DUMP: [&str; 5] = [
    "get_all_object_detections",
    "get_all_future_trajectories",
    "get_current_lane_divider",
    "get_current_shoulder",
    "get_nearest_pedestrian_crossing",
];

/// The whole perception of `frame` as prompt text (for an LLM without tool use).
pub fn perception_dump(frame: &Frame, tf: TextFrame) -> String {
    let registry = ToolRegistry::new(ToolParams {
        text_frame: tf,
        ..ToolParams::default()
    });
    let texts: Vec<String> = PERCEPTION_DUMP
        .iter()
        .filter_map(|f| registry.call(frame, f, "{}").ok())
        .map(|out| out.text)
        .filter(|t| !t.is_empty())
        .collect();
    if texts.is_empty() {
        String::new()
    } else {
        format!("*****Perception Results:*****\n{}\n", texts.join("\n"))
    }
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

/// For the memory builder: a keyframe's experience key and its scenario description
/// exactly as the planner would see them with the embedded tool stage on `frame`.
pub fn describe_keyframe(
    ego: &EgoState,
    frame: &Frame,
    tools: &ToolParams,
    p: &EmbeddedParams,
) -> (ExperienceKey, String) {
    let (text, _) = local_embedded_perception(ego, frame, tools, p);
    (
        experience_key(ego),
        scenario_text(&ego.prompt(tools.text_frame), &text),
    )
}

/// The embedded tool stage on `frame` with the tool library in this process: the
/// perception text of the prompt and the objects it found.
pub(crate) fn local_embedded_perception(
    ego: &EgoState,
    frame: &Frame,
    tools: &ToolParams,
    p: &EmbeddedParams,
) -> (String, Vec<SeenObject>) {
    let registry = ToolRegistry::new(tools.clone());
    let local = LocalTools {
        registry: &registry,
        frame,
    };
    let mut caller = ToolCaller {
        primary: &local,
        fallback: None,
        failed: None,
        deadline: Instant::now() + Duration::from_secs(3600),
    };
    let mut steps = Vec::new();
    let stamp = Time::default();
    let perception = poll_ready(embedded_tools(
        &stamp,
        ego,
        tools.text_frame,
        p,
        &mut caller,
        &mut steps,
    ));
    (perception.text, perception.objects)
}

/// The embedded reasoner's own plan for a frame the LLM planned: its tool selection on
/// the in-process tool library over the planner's frame (with the tool library or the
/// chain of thought switched off it sees no objects, as the embedded reasoner then does).
fn own_embedded_plan(
    ego: &EgoState,
    frame: &Frame,
    base: &Waypoints,
    cfg: &ChainConfig,
) -> Waypoints {
    let objects = if cfg.switches.tools && cfg.switches.chain_of_thought {
        let tools = ToolParams {
            text_frame: cfg.text_frame,
            ..ToolParams::default()
        };
        local_embedded_perception(ego, frame, &tools, &cfg.embedded).1
    } else {
        Vec::new()
    };
    motion_plan(ego, base, &objects, &cfg.embedded).0
}

async fn memory_stage(
    inputs: &FrameInputs<'_>,
    services: &Services<'_>,
    cfg: &ChainConfig,
    context: String,
    steps: &mut Vec<TraceStep>,
    reasons: &mut Vec<String>,
) -> Recall {
    let tf = cfg.text_frame;
    let key = experience_key(inputs.ego);
    let req = QueryMemoryRequest {
        stamp: inputs.stamp.clone(),
        context,
        ego_state: key.ego.clone(),
        mission_goal: key.goal.clone(),
        history: key.history.clone(),
        top_k: cfg.top_k,
        rerank: cfg.rerank,
        commonsense_sets: Vec::new(),
    };
    let args = serde_json::json!({"ego_state": key.ego, "mission_goal": key.goal,
        "history": key.history, "top_k": cfg.top_k, "rerank": cfg.rerank})
    .to_string();
    let t0 = Instant::now();
    let mut resp: Option<QueryMemoryResponse> = None;
    let mut via = services.memory.name().to_string();
    match with_deadline(cfg.deadlines.memory, services.memory.query(req.clone())).await {
        Ok(r) if r.ok => resp = Some(r),
        Ok(r) => reasons.push(format!(
            "memory: {} refused: {}",
            services.memory.name(),
            r.error
        )),
        Err(e) => reasons.push(format!("memory: {}: {e}", services.memory.name())),
    }
    if resp.is_none() {
        if let Some(fb) = services.memory_fallback {
            via = fb.name().to_string();
            if let Ok(r) = fb.query(req).await {
                if r.ok {
                    if let Some(last) = reasons.last_mut() {
                        last.push_str(&format!("; used {}", fb.name()));
                    }
                    resp = Some(r);
                }
            }
        }
    }
    let mut recall = Recall::default();
    let mut text = String::new();
    if let Some(r) = &resp {
        if cfg.switches.commonsense {
            recall.commonsense = r.commonsense.clone();
            text.push_str(&r.commonsense);
        }
        if cfg.switches.experience && r.has_experience && r.chosen.trajectory.len() == WAYPOINTS {
            let w: Waypoints = std::array::from_fn(|i| {
                Vec2::new(r.chosen.trajectory[i].x, r.chosen.trajectory[i].y)
            });
            if w.iter().all(|p| p.is_finite()) {
                text.push_str(&experience_text(&w, r.chosen.score, tf));
                recall.experience = Some((w, r.chosen.score, r.chosen.driving_plan.clone()));
            }
        }
        if !r.error.is_empty() {
            text.push_str(&format!("(memory note: {} via {})\n", r.error, r.path));
        }
    }
    recall.text = text.clone();
    steps.push(TraceStep {
        stage: "memory".into(),
        role: "tool".into(),
        text: if resp.is_some() {
            text
        } else {
            "no memory: the query failed and no fallback answered".into()
        },
        tool_name: format!("query_memory via {via}"),
        arguments: args,
        ok: resp.is_some(),
        duration: t0.elapsed().as_secs_f64(),
        ..TraceStep::default()
    });
    recall
}

/// A motion plan with its source and driving plan.
#[derive(Clone, Copy, Debug)]
struct Proposal {
    waypoints: Waypoints,
    source: Source,
    plan: Option<DrivingPlan>,
}

/// Self-reflection of the motion plan, then the safety rule (`safety.rs`): a flagged plan
/// is replaced by the first clear candidate, or the least bad. `embedded` is the chain's
/// embedded plan and the path it was timed on. Returns what to publish and whether the
/// plan collided before and the published one after.
fn reflection_stage(
    inputs: &FrameInputs<'_>,
    reasoner: &Reasoner,
    cfg: &ChainConfig,
    motion: Proposal,
    (planned, base): (&Waypoints, &Waypoints),
    steps: &mut Vec<TraceStep>,
    reasons: &mut Vec<String>,
) -> (Proposal, bool, bool) {
    let tf = cfg.text_frame;
    if !cfg.switches.reflection {
        steps.push(TraceStep::note(
            "reflection",
            "self-reflection switched off",
        ));
        return (motion, false, false);
    }
    let r = reflect(inputs.frame, &motion.waypoints, &cfg.reflection);
    let mut detail = r.detail.clone();
    let reflected = (r.optimised && r.waypoints != motion.waypoints).then_some(r.waypoints);
    if let Some(w) = reflected {
        detail.push_str(&format!(
            "\nReflected Trajectory:\n{}",
            waypoints_text(&w, tf)
        ));
    }
    steps.push(TraceStep {
        stage: "reflection".into(),
        role: "note".into(),
        text: detail,
        ok: !r.collided_after,
        ..TraceStep::default()
    });
    if !r.collided_before {
        return (motion, false, false);
    }
    let ego = inputs.ego;
    let flagged = FlaggedPlan {
        waypoints: motion.waypoints,
        name: if motion.source == Source::Llm {
            "LLM plan"
        } else if motion.waypoints == *planned {
            "embedded plan"
        } else {
            "comfortable stop"
        },
        source: motion.source,
        reflected,
        // the LLM planned: the embedded reasoner's own plan is a candidate
        embedded: match reasoner {
            Reasoner::OpenAi(_) if motion.source == Source::Llm => {
                Some(own_embedded_plan(ego, inputs.frame, base, cfg))
            }
            _ => None,
        },
        stop: comfortable_stop(ego.speed(), cfg.stop_decel),
    };
    let checks = Checks {
        frame: inputs.frame,
        speed: ego.speed(),
        limits: &cfg.limits,
        reflection: &cfg.reflection,
    };
    let safe = publish_safe_plan(&flagged, &checks);
    let published = &safe.published;
    let plan = match published.kind {
        CandidateKind::Embedded | CandidateKind::ComfortableStop => cfg
            .switches
            .task_plan
            .then(|| DrivingPlan::label_future(ego.last_step(), &published.waypoints)),
        _ => motion.plan,
    };
    let collided_after = !published.colliding.is_empty();
    steps.push(TraceStep {
        stage: if published.kind == CandidateKind::Reflected {
            "reflection".into()
        } else {
            "fallback".into()
        },
        role: "note".into(),
        text: format!(
            "{}\n{}",
            safe.note,
            waypoints_text(&published.waypoints, tf)
        ),
        ok: !collided_after,
        ..TraceStep::default()
    });
    reasons.extend(safe.reason.clone());
    let out = Proposal {
        waypoints: published.waypoints,
        source: published.source,
        plan,
    };
    (out, true, collided_after)
}

/// Plans one frame.
///
/// ```
/// # #[tokio::main(flavor = "current_thread")] async fn main() {
/// use agent_driver_planner::{chain::*, access::*, ego::*};
/// use agent_driver_tools::{Frame, ToolParams, ToolRegistry, frame::Vec2};
/// let frame = Frame::default();
/// let registry = ToolRegistry::new(ToolParams::default());
/// let tools = LocalTools { registry: &registry, frame: &frame };
/// let ego = EgoState::from_sample(&OdomSample { stamp_ns: 0, position: Vec2::default(), yaw: 0.0,
///     velocity: Vec2::new(5.0, 0.0), yaw_rate: 0.0 }, Goal::Forward);
/// let stamp = Default::default();
/// let inputs = FrameInputs { stamp: &stamp, ego: &ego, frame: &frame, missing: &[] };
/// let services = Services { tools: &tools, tools_fallback: None, memory: &BuiltinRules, memory_fallback: None };
/// let out = plan_frame(&inputs, &services, &Reasoner::Embedded, &ChainConfig::default()).await;
/// assert_eq!(out.source, Source::Embedded);
/// assert!((out.waypoints[5].x - 15.0).abs() < 1e-6);
/// # }
/// ```
pub async fn plan_frame(
    inputs: &FrameInputs<'_>,
    services: &Services<'_>,
    reasoner: &Reasoner,
    cfg: &ChainConfig,
) -> FrameOutcome {
    let tf = cfg.text_frame;
    let sw = &cfg.switches;
    let ego = inputs.ego;
    let mut steps = Vec::new();
    let mut latencies = Vec::new();
    let mut reasons: Vec<String> = Vec::new();
    let mut count = LlmCount {
        repairs_left: 1,
        ..LlmCount::default()
    };
    if !inputs.missing.is_empty() {
        steps.push(TraceStep::note(
            "ego",
            format!(
                "keyframe incomplete, missing: {}",
                inputs.missing.join(", ")
            ),
        ));
    }

    // 1. ego prompt
    let t = Instant::now();
    let ego_prompt = ego.prompt(tf);
    steps.push(TraceStep {
        stage: "ego".into(),
        role: "user".into(),
        text: ego_prompt.clone(),
        ok: true,
        ..TraceStep::default()
    });
    latencies.push(("ego".to_string(), t.elapsed().as_secs_f64()));

    // 2. tools
    let t = Instant::now();
    let mut tool_calls = 0;
    let perception = if sw.tools {
        let mut caller = ToolCaller {
            primary: services.tools,
            fallback: services.tools_fallback,
            failed: None,
            deadline: t + cfg.deadlines.tools,
        };
        let before = steps.len();
        let p = match reasoner {
            Reasoner::Embedded => {
                embedded_tools(
                    inputs.stamp,
                    ego,
                    tf,
                    &cfg.embedded,
                    &mut caller,
                    &mut steps,
                )
                .await
            }
            Reasoner::OpenAi(r) => {
                let asked = llm_tools(
                    r,
                    inputs.stamp,
                    tf,
                    &ego_prompt,
                    services,
                    &mut caller,
                    &mut count,
                    &mut steps,
                )
                .await;
                match asked {
                    Ok(p) => p,
                    Err(e) => {
                        reasons.push(format!("tools: {e}; embedded tool selection used"));
                        embedded_tools(
                            inputs.stamp,
                            ego,
                            tf,
                            &cfg.embedded,
                            &mut caller,
                            &mut steps,
                        )
                        .await
                    }
                }
            }
        };
        tool_calls = steps[before..].iter().filter(|s| s.role == "tool").count() as u32;
        if let Some(why) = caller.failed {
            reasons.push(match services.tools_fallback {
                Some(fb) => format!("tools: {why}; used {}", fb.name()),
                None => format!("tools: {why}; no fallback, perception incomplete"),
            });
        }
        p
    } else if let Reasoner::OpenAi(_) = reasoner {
        // the "all perception in the prompt" variant: no function choice, everything
        let text = perception_dump(inputs.frame, tf);
        steps.push(TraceStep::note(
            "tools",
            format!("tool use switched off: the whole perception goes into the prompt\n{text}"),
        ));
        Perception {
            text,
            objects: Vec::new(),
        }
    } else {
        steps.push(TraceStep::note("tools", "tool use switched off"));
        Perception::default()
    };
    latencies.push(("tools".to_string(), t.elapsed().as_secs_f64()));

    // 3. memory
    let t = Instant::now();
    let recall = if sw.commonsense || sw.experience {
        memory_stage(
            inputs,
            services,
            cfg,
            scenario_text(&ego_prompt, &perception.text),
            &mut steps,
            &mut reasons,
        )
        .await
    } else {
        steps.push(TraceStep::note("memory", "memory switched off"));
        Recall::default()
    };
    latencies.push(("memory".to_string(), t.elapsed().as_secs_f64()));

    // 4. chain of thought
    let t = Instant::now();
    let notable = if sw.chain_of_thought {
        let n = notable_objects(ego, &perception.objects, &cfg.embedded);
        steps.push(TraceStep {
            stage: "chain_of_thought".into(),
            role: "assistant".into(),
            text: cot_text(&n, tf),
            ok: true,
            ..TraceStep::default()
        });
        n
    } else {
        steps.push(TraceStep::note(
            "chain_of_thought",
            "chain of thought switched off",
        ));
        Vec::new()
    };
    latencies.push(("chain_of_thought".to_string(), t.elapsed().as_secs_f64()));

    // 5. + 6. task plan and motion plan (the embedded plan labels its own motion)
    let t = Instant::now();
    let kin = kinematic_plan(ego, &cfg.embedded);
    let base = match &recall.experience {
        Some((w, score, _)) => blend(&kin, Some(w), cfg.embedded.experience_weight * score),
        None => kin,
    };
    let reacting_to: &[SeenObject] = if sw.chain_of_thought {
        &perception.objects
    } else {
        &[]
    };
    let (planned, leader) = motion_plan(ego, &base, reacting_to, &cfg.embedded);
    let t_motion = t.elapsed().as_secs_f64();
    let plan = if sw.task_plan {
        let p = DrivingPlan::label_future(ego.last_step(), &planned);
        let mut text = format!("Driving Plan: {}", p.reference_label());
        if let Some(id) = leader.object {
            text.push_str(&format!(
                "\n(slowing for {} (id {id}): {} m shorter over 3 s)",
                leader.category,
                num(leader.shortened_by)
            ));
        }
        steps.push(TraceStep {
            stage: "task_plan".into(),
            role: "assistant".into(),
            text,
            ok: true,
            ..TraceStep::default()
        });
        Some(p)
    } else {
        steps.push(TraceStep::note("task_plan", "task planning switched off"));
        None
    };
    latencies.push(("task_plan".to_string(), 0.0));
    let t = Instant::now();
    let speed = ego.speed();
    let stop = || comfortable_stop(speed, cfg.stop_decel);
    let (mut waypoints, mut source, mut plan) = (planned, Source::Embedded, plan);
    let motion_ok = match check_plausible(&planned, speed, &cfg.limits) {
        Ok(()) => true,
        Err(e) => {
            reasons.push(format!(
                "motion plan rejected ({e}); fallback: comfortable stop"
            ));
            false
        }
    };
    steps.push(TraceStep {
        stage: "motion_plan".into(),
        role: "assistant".into(),
        text: format!("Planned Trajectory:\n{}", waypoints_text(&planned, tf)),
        ok: motion_ok,
        ..TraceStep::default()
    });
    if !motion_ok {
        waypoints = stop();
        source = Source::Fallback;
        plan = sw
            .task_plan
            .then(|| DrivingPlan::label_future(ego.last_step(), &waypoints));
        steps.push(TraceStep::note(
            "fallback",
            format!("comfortable stop: {}", waypoints_text(&waypoints, tf)),
        ));
    }
    if let Reasoner::OpenAi(r) = reasoner {
        // chain of thought and driving plan in one reply
        let mut llm_plan: Option<DrivingPlan> = None;
        let mut thoughts = String::new();
        if sw.chain_of_thought || sw.task_plan {
            let user = format!(
                "{ego_prompt}{}{}\n{}",
                perception.text,
                recall.text,
                reasoning_prompt()
            );
            let msgs = vec![Message::system(system_prompt(tf)), Message::user(user)];
            let parsed = ask_valid(
                r,
                "reasoning",
                msgs,
                false,
                Instant::now() + cfg.deadlines.reasoning,
                &mut count,
                &mut steps,
                |t| {
                    let (th, p) = split_reasoning(t)?;
                    let plan = DrivingPlan::parse(&p).map_err(|e| e.to_string())?;
                    Ok((th, plan))
                },
            )
            .await;
            match parsed {
                Ok(((th, p), _)) => {
                    thoughts = th;
                    llm_plan = Some(p);
                }
                Err(e) => reasons.push(format!(
                    "reasoning: {e}; embedded chain of thought and plan used"
                )),
            }
        }
        let reasoning = match llm_plan {
            Some(p) if sw.chain_of_thought => {
                format!("{thoughts}\nDriving Plan: {}\n", p.reference_label())
            }
            Some(p) => format!("Driving Plan: {}\n", p.reference_label()),
            None => {
                let mut t = if sw.chain_of_thought {
                    cot_text(&notable, tf)
                } else {
                    String::new()
                };
                if let Some(p) = plan {
                    t.push_str(&format!("Driving Plan: {}\n", p.reference_label()));
                }
                t
            }
        };
        let user = motion_user_message(&ego_prompt, &perception.text, &recall.text, &reasoning);
        let msgs = vec![Message::system(system_prompt(tf)), Message::user(user)];
        let limits = &cfg.limits;
        let parsed = ask_valid(
            r,
            "motion_plan",
            msgs,
            true,
            Instant::now() + cfg.deadlines.motion,
            &mut count,
            &mut steps,
            |t| parse_motion_plan(t, tf, speed, limits).map_err(|e| e.to_string()),
        )
        .await;
        match parsed {
            Ok((w, _)) => {
                waypoints = w;
                source = Source::Llm;
                if sw.task_plan {
                    plan = Some(
                        llm_plan.unwrap_or_else(|| DrivingPlan::label_future(ego.last_step(), &w)),
                    );
                }
            }
            Err(e) => {
                reasons.push(format!("motion plan: {e}; embedded plan used"));
                source = Source::Fallback;
            }
        }
    }
    latencies.push((
        "motion_plan".to_string(),
        t_motion + t.elapsed().as_secs_f64(),
    ));

    // 7. self-reflection, then never a flagged plan while a clear one is at hand
    let t = Instant::now();
    let before_reflection = waypoints;
    let motion = Proposal {
        waypoints,
        source,
        plan,
    };
    let (
        Proposal {
            waypoints,
            source,
            plan,
        },
        collided_before,
        collided_after,
    ) = reflection_stage(
        inputs,
        reasoner,
        cfg,
        motion,
        (&planned, &base),
        &mut steps,
        &mut reasons,
    );
    latencies.push(("reflection".to_string(), t.elapsed().as_secs_f64()));

    FrameOutcome {
        waypoints,
        before_reflection,
        plan,
        source,
        reason: reasons.join("; "),
        collided_before,
        collided_after,
        latencies,
        steps,
        notable,
        llm_calls: count.calls,
        prompt_tokens: count.prompt,
        completion_tokens: count.completion,
        invalid_outputs: count.invalid,
        tool_calls,
        reasoner: reasoner.name(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::access::{BoxFuture, BuiltinRules};
    use crate::ego::{Goal, OdomSample};
    use agent_driver_tools::frame::Object;
    use agent_driver_tools::Module;

    fn ego(v: f64) -> EgoState {
        EgoState::from_sample(
            &OdomSample {
                stamp_ns: 0,
                position: Vec2::default(),
                yaw: 0.0,
                velocity: Vec2::new(v, 0.0),
                yaw_rate: 0.0,
            },
            Goal::Forward,
        )
    }

    fn frame_with_stopped_car(x: f64) -> Frame {
        Frame {
            objects: Some(vec![Object {
                id: 7,
                category: "car".into(),
                position: Vec2::new(x, 0.2),
                yaw: 0.0,
                length: 4.5,
                width: 1.9,
                velocity: Vec2::default(),
            }]),
            predictions: Some(Vec::new()),
            ..Frame::default()
        }
    }

    /// A tool service that is down.
    struct Dead;
    impl ToolAccess for Dead {
        fn name(&self) -> &str {
            "/agent_driver/call_tool"
        }
        fn list_tools(&self, _m: Option<Module>) -> BoxFuture<'_, Result<Vec<Value>, AccessError>> {
            Box::pin(async { Err(AccessError("no server".into())) })
        }
        fn call_tool<'a>(
            &'a self,
            _s: &'a Time,
            _f: &'a str,
            _a: &'a str,
        ) -> BoxFuture<'a, Result<ToolReply, AccessError>> {
            Box::pin(async { Err(AccessError("no server available".into())) })
        }
    }

    async fn run(
        frame: &Frame,
        tools: &dyn ToolAccess,
        fb: Option<&dyn ToolAccess>,
        cfg: &ChainConfig,
        v: f64,
    ) -> FrameOutcome {
        let e = ego(v);
        let stamp = Time::default();
        let inputs = FrameInputs {
            stamp: &stamp,
            ego: &e,
            frame,
            missing: &[],
        };
        let services = Services {
            tools,
            tools_fallback: fb,
            memory: &BuiltinRules,
            memory_fallback: None,
        };
        plan_frame(&inputs, &services, &Reasoner::Embedded, cfg).await
    }

    /// [`run`] with the in-process tool library over `frame` and no fallback.
    async fn run_local(frame: &Frame, cfg: &ChainConfig, v: f64) -> FrameOutcome {
        let registry = ToolRegistry::new(ToolParams::default());
        let tools = LocalTools {
            registry: &registry,
            frame,
        };
        run(frame, &tools, None, cfg, v).await
    }

    #[tokio::test]
    async fn the_chain_slows_for_a_stopped_car_and_records_every_stage() {
        let frame = frame_with_stopped_car(22.0);
        let out = run_local(&frame, &ChainConfig::default(), 10.0).await;
        assert!(out.reason.is_empty(), "{}", out.reason);
        assert!(
            out.waypoints[5].x < 22.0 - 2.25 - 2.04,
            "{:?}",
            out.waypoints
        );
        let plan = out.plan.unwrap();
        assert!(plan.reference_label().contains("DECELERATION"), "{plan}");
        let stages: Vec<&str> = out.steps.iter().map(|s| s.stage.as_str()).collect();
        for s in [
            "ego",
            "tools",
            "memory",
            "chain_of_thought",
            "task_plan",
            "motion_plan",
            "reflection",
        ] {
            assert!(stages.contains(&s), "{s} missing in {stages:?}");
        }
        assert_eq!(out.tool_calls, 3);
        assert_eq!(out.notable.len(), 1);
        assert_eq!(out.notable[0].id, 7);
        assert!(out
            .steps
            .iter()
            .any(|s| s.tool_name == "get_object_detections_in_range"
                && s.text.contains("car (id 7)")));
    }

    #[tokio::test]
    async fn a_dead_tool_service_falls_back_in_process_and_says_so() {
        let frame = frame_with_stopped_car(22.0);
        let registry = ToolRegistry::new(ToolParams::default());
        let local = LocalTools {
            registry: &registry,
            frame: &frame,
        };
        let out = run(&frame, &Dead, Some(&local), &ChainConfig::default(), 10.0).await;
        assert!(
            out.reason.contains(
                "tools: /agent_driver/call_tool: no server available; used in-process tool library"
            ),
            "{}",
            out.reason
        );
        assert_eq!(out.notable.len(), 1);
        // without a fallback the perception is empty and the plan runs on
        let out = run(&frame, &Dead, None, &ChainConfig::default(), 10.0).await;
        assert!(out.reason.contains("no fallback"), "{}", out.reason);
        assert!(out.notable.is_empty());
    }

    #[tokio::test]
    async fn switching_stages_off_is_recorded_and_changes_the_plan() {
        let frame = frame_with_stopped_car(22.0);
        let cfg = ChainConfig {
            switches: StageSwitches {
                tools: false,
                commonsense: false,
                experience: false,
                chain_of_thought: false,
                task_plan: false,
                reflection: true,
            },
            ..ChainConfig::default()
        };
        let out = run_local(&frame, &cfg, 10.0).await;
        assert_eq!(out.tool_calls, 0);
        assert!(out.plan.is_none());
        // constant velocity into the car: reflection flags it
        assert!((out.before_reflection[5].x - 30.0).abs() < 1e-6);
        assert!(out.collided_before);
        // and it is not published while flagged, unless every candidate is
        assert_eq!(out.collided_after, published_collides(&out, &frame, &cfg));
        assert_ne!(out.waypoints, out.before_reflection);
        if out.collided_after {
            assert!(
                out.reason.contains("every candidate is flagged"),
                "{}",
                out.reason
            );
        }
        assert!(out.steps.iter().any(|s| s.text == "tool use switched off"));
    }

    #[tokio::test]
    async fn an_implausible_plan_becomes_a_comfortable_stop() {
        let frame = Frame::default();
        let mut cfg = ChainConfig::default();
        cfg.limits.max_speed = 5.0; // the ego's 10 m/s is now implausible
        let out = run_local(&frame, &cfg, 10.0).await;
        assert_eq!(out.source, Source::Fallback);
        assert!(out.reason.contains("comfortable stop"), "{}", out.reason);
        assert!(out.waypoints[5].x < 30.0 && out.waypoints[0].x > 0.0);
    }

    /// The plan published, re-checked with self-reflection's collision check.
    fn published_collides(out: &FrameOutcome, frame: &Frame, cfg: &ChainConfig) -> bool {
        !crate::reflect::colliding_steps(frame, &out.waypoints, &cfg.reflection).is_empty()
    }

    #[tokio::test]
    async fn a_flagged_plan_with_an_implausible_reflection_becomes_a_clear_stop() {
        // no chain of thought: constant velocity, 10 m/s into a car stopped 30 m ahead
        let frame = frame_with_stopped_car(30.0);
        let mut cfg = ChainConfig::default();
        cfg.switches.chain_of_thought = false;
        // any sideways move of the optimisation is now implausible
        cfg.limits.max_lateral_jump = 0.05;
        let out = run_local(&frame, &cfg, 10.0).await;
        assert!(out.collided_before);
        assert!((out.before_reflection[5].x - 30.0).abs() < 1e-6);
        assert!(
            out.reason.starts_with("reflection result rejected (step")
                && out.reason.ends_with("; published a comfortable stop"),
            "{}",
            out.reason
        );
        assert_eq!(out.source, Source::Fallback);
        assert_eq!(out.waypoints, comfortable_stop(10.0, cfg.stop_decel));
        assert!(!out.collided_after);
        assert!(!published_collides(&out, &frame, &cfg));
        assert!(check_plausible(&out.waypoints, 10.0, &cfg.limits).is_ok());
        let plan = out.plan.expect("relabelled");
        assert_eq!(
            plan,
            DrivingPlan::label_future(ego(10.0).last_step(), &out.waypoints)
        );
        let note = out
            .steps
            .iter()
            .find(|s| s.stage == "fallback" && s.text.starts_with("published"))
            .expect("fallback note");
        assert!(
            note.text
                .starts_with("published a comfortable stop (clear)"),
            "{}",
            note.text
        );
        assert!(
            note.text.contains("reflected plan: implausible"),
            "{}",
            note.text
        );
        assert!(note.ok);
    }

    #[tokio::test]
    async fn a_clear_reflected_plan_is_published_as_before() {
        // the car stands partly in the lane: the last waypoint clips it
        let mut frame = frame_with_stopped_car(30.0);
        if let Some(objects) = frame.objects.as_mut() {
            objects[0].position.y = 1.7;
        }
        let mut cfg = ChainConfig::default();
        cfg.switches.chain_of_thought = false;
        let out = run_local(&frame, &cfg, 10.0).await;
        assert!(out.collided_before);
        let r = reflect(&frame, &out.before_reflection, &cfg.reflection);
        assert!(r.optimised && !r.collided_after, "{}", r.detail);
        assert!(out.reason.is_empty(), "{}", out.reason);
        assert_eq!(out.source, Source::Reflected);
        assert_eq!(out.waypoints, r.waypoints);
        assert!(!out.collided_after && !published_collides(&out, &frame, &cfg));
    }

    #[tokio::test]
    async fn when_every_candidate_is_flagged_the_least_bad_is_still_published() {
        // the ego sits inside a long obstacle: whatever it does, every waypoint collides
        let mut frame = frame_with_stopped_car(10.0);
        if let Some(objects) = frame.objects.as_mut() {
            objects[0].length = 80.0;
            objects[0].width = 30.0;
        }
        let cfg = ChainConfig::default();
        let out = run_local(&frame, &cfg, 10.0).await;
        assert!(out.collided_before && out.collided_after);
        assert!(published_collides(&out, &frame, &cfg));
        assert!(
            out.reason.contains("; every candidate is flagged (")
                && out.reason.contains("embedded plan: ")
                && out.reason.contains("comfortable stop: ")
                && out.reason.contains("; published the least bad: "),
            "{}",
            out.reason
        );
        // the least bad is one of the candidates, plausible, and named in the reason
        let stop = comfortable_stop(10.0, cfg.stop_decel);
        let named = if out.waypoints == stop {
            "a comfortable stop ("
        } else if out.waypoints == out.before_reflection {
            "the embedded plan ("
        } else {
            "the reflected plan ("
        };
        assert!(
            out.reason
                .contains(&format!("published the least bad: {named}")),
            "{named}: {}",
            out.reason
        );
        assert!(check_plausible(&out.waypoints, 10.0, &cfg.limits).is_ok());
        assert!(out.waypoints.iter().all(|p| p.is_finite()));
        assert!(out
            .steps
            .iter()
            .any(|s| s.role == "note" && !s.ok && s.text.starts_with("published ")));
    }

    #[test]
    fn describe_keyframe_gives_the_key_and_the_scenario_text() {
        let frame = frame_with_stopped_car(15.0);
        let (key, text) = describe_keyframe(
            &ego(4.0),
            &frame,
            &ToolParams::default(),
            &EmbeddedParams::default(),
        );
        assert_eq!(key.ego.len(), 9);
        assert_eq!(key.goal, vec![0.0, 0.0, 1.0]);
        assert_eq!(key.history.len(), 10);
        assert!(text.starts_with("*****Ego States:*****"));
        assert!(text.contains("car (id 7)"), "{text}");
    }
}
