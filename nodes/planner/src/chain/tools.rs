//! Stage 2, tool use: the reasoner chooses the functions, [`ToolCaller`] calls them
//! (the tool service, or its in-process fallback once the service failed) within the
//! stage's deadline, and the answers become the perception of the prompt and the objects
//! the embedded reasoner reacts to.

use std::future::Future;
use std::time::{Duration, Instant};

use agent_driver_interfaces::builtin_interfaces::msg::Time;
use agent_driver_tools::textframe::TextFrame;
use agent_driver_tools::{Frame, ToolParams, ToolRegistry};

use super::reason::Degradation;
use super::reasoner::{PerceptionRequest, Reasoner};
use super::trace::{Role, Stage, Trace, TraceStep};
use super::{FrameInputs, Services};
use crate::access::{AccessError, ToolAccess, ToolReply};
use crate::config::ChainConfig;
use crate::embedded::{
    attach_predictions, detection_call, objects_from_json, prediction_call, EmbeddedParams,
    SeenObject,
};

/// What the tool stage gathered.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Perception {
    /// The tool answers as prompt text (empty when there were none).
    pub text: String,
    /// The objects found, with their predictions.
    pub objects: Vec<SeenObject>,
}

impl Perception {
    /// The prompt block of the tool answers `texts`.
    pub fn from_texts(texts: &[String], objects: Vec<SeenObject>) -> Perception {
        let text = if texts.is_empty() {
            String::new()
        } else {
            format!("*****Perception Results:*****\n{}\n", texts.join("\n"))
        };
        Perception { text, objects }
    }
}

/// Calls with a fallback: once the primary fails, the rest of the frame uses the fallback.
pub struct ToolCaller<'a> {
    primary: &'a dyn ToolAccess,
    fallback: Option<&'a dyn ToolAccess>,
    /// Why the primary failed, once it did.
    pub failed: Option<String>,
    /// When the stage's time is up.
    pub deadline: Instant,
}

impl<'a> ToolCaller<'a> {
    /// A caller of `primary` (then `fallback`) until `deadline`.
    pub fn new(
        primary: &'a dyn ToolAccess,
        fallback: Option<&'a dyn ToolAccess>,
        deadline: Instant,
    ) -> ToolCaller<'a> {
        ToolCaller {
            primary,
            fallback,
            failed: None,
            deadline,
        }
    }

    /// A call whose reply worked.
    pub async fn call(
        &mut self,
        stamp: &Time,
        name: &str,
        args: &str,
        trace: &mut Trace,
    ) -> Option<ToolReply> {
        self.call_any(stamp, name, args, trace)
            .await
            .filter(|r| r.ok)
    }

    /// A call, its reply whether it worked or not (`None`: nothing could answer).
    pub async fn call_any(
        &mut self,
        stamp: &Time,
        name: &str,
        args: &str,
        trace: &mut Trace,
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
        let text = match &reply {
            Some(r) if r.ok => format!("{}\n(answered by {via})", r.text),
            Some(r) => format!("error: {}\n(answered by {via})", r.error),
            None => format!(
                "not called: {}",
                self.failed.as_deref().unwrap_or("no tool access")
            ),
        };
        trace.push(TraceStep {
            tool_name: name.into(),
            arguments: args.into(),
            duration: t0.elapsed().as_secs_f64(),
            ..TraceStep::new(Stage::Tools, Role::Tool, text)
                .ok(reply.as_ref().is_some_and(|r| r.ok))
        });
        reply
    }
}

/// `f`, or an error when it takes longer than `left`.
pub async fn with_deadline<T>(
    left: Duration,
    f: impl Future<Output = Result<T, AccessError>>,
) -> Result<T, AccessError> {
    if left.is_zero() {
        return Err(AccessError::DeadlinePassed);
    }
    // outside a runtime (the memory builder's in-process tools) nothing can wait
    if tokio::runtime::Handle::try_current().is_err() {
        return f.await;
    }
    match tokio::time::timeout(left, f).await {
        Ok(r) => r,
        Err(_) => Err(AccessError::Timeout(left)),
    }
}

/// The embedded tool selection: the rule-chosen calls and what they returned.
pub async fn embedded_tools(
    stamp: &Time,
    ego: &crate::ego::EgoState,
    tf: TextFrame,
    p: &EmbeddedParams,
    caller: &mut ToolCaller<'_>,
    trace: &mut Trace,
) -> Perception {
    let mut objects = Vec::new();
    let mut texts = Vec::new();
    let (name, args) = detection_call(ego, tf, p);
    if let Some(r) = caller.call(stamp, &name, &args, trace).await {
        objects = objects_from_json(&r.json, tf);
        texts.push(r.text);
    }
    if let Some((name, args)) = prediction_call(&objects, p) {
        if let Some(r) = caller.call(stamp, &name, &args, trace).await {
            attach_predictions(&mut objects, &r.json, tf);
            texts.push(r.text);
        }
    }
    if p.ask_map {
        if let Some(r) = caller
            .call(stamp, "get_current_shoulder", "{}", trace)
            .await
        {
            texts.push(r.text);
        }
    }
    Perception::from_texts(&texts, objects)
}

/// The stage: the reasoner's tool use (or, switched off, what it does without), with the
/// tool service's failure recorded once. Returns the perception and the calls made.
pub async fn stage(
    inputs: &FrameInputs<'_>,
    services: &Services<'_>,
    reasoner: &dyn Reasoner,
    (cfg, ego_prompt): (&ChainConfig, &str),
    trace: &mut Trace,
) -> (Perception, u32) {
    let t = Instant::now();
    if !cfg.switches.tools {
        let p = reasoner.perceive_without_tools(inputs.frame, cfg.text_frame, trace);
        trace.timed(Stage::Tools, t);
        return (p, 0);
    }
    let mut caller = ToolCaller::new(
        services.tools,
        services.tools_fallback,
        t + cfg.deadlines.tools,
    );
    let before = trace.steps.len();
    let request = PerceptionRequest {
        stamp: inputs.stamp,
        ego: inputs.ego,
        ego_prompt,
        services,
        cfg,
    };
    let perception = reasoner.perceive(request, &mut caller, trace).await;
    let calls = trace.count_since(before, Role::Tool) as u32;
    if let Some(why) = caller.failed {
        trace.degrade(Degradation::ToolServiceFailed {
            why,
            fallback: services.tools_fallback.map(|fb| fb.name().to_string()),
        });
    }
    trace.timed(Stage::Tools, t);
    (perception, calls)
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
    Perception::from_texts(&texts, Vec::new()).text
}

/// The embedded tool selection on `frame` with the tool library in this process: the
/// perception text of the prompt and the objects it found.
pub fn local_embedded_perception(
    ego: &crate::ego::EgoState,
    frame: &Frame,
    tools: &ToolParams,
    p: &EmbeddedParams,
) -> Perception {
    let registry = ToolRegistry::new(tools.clone());
    let local = crate::access::LocalTools {
        registry: &registry,
        frame,
    };
    // in-process: nothing waits, so no deadline binds
    let mut caller = ToolCaller::new(&local, None, Instant::now() + Duration::from_secs(3600));
    let mut trace = Trace::default();
    crate::access::poll_ready(embedded_tools(
        &Time::default(),
        ego,
        tools.text_frame,
        p,
        &mut caller,
        &mut trace,
    ))
}
