//! `planner` executable: assembles keyframes from odometry, mission goal and the world
//! topics, runs the chain of `agent_driver_planner` with the tool server and the memory
//! service over DDS (in-process fallbacks when they fail), and publishes one trajectory,
//! path, plan result and reasoning trace per keyframe. Parameters: `docs/planner.md`,
//! `params/planner.yaml`.

mod dds;

use agent_driver_interfaces::sync::LockExt;
use agent_driver_interfaces::topics;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use agent_driver_interfaces::agent_driver_msgs::msg::{
    MissionGoal, PlanResult, ReasoningTrace, SceneFrame, WorldDetections, WorldMap, WorldOccupancy,
    WorldPredictions,
};
use agent_driver_interfaces::agent_driver_msgs::srv::{CallTool, ListTools, QueryMemory};
use agent_driver_interfaces::autoware_planning_msgs::msg::Trajectory;
use agent_driver_interfaces::geometry_msgs::msg::AccelWithCovarianceStamped;
use agent_driver_interfaces::nav_msgs::msg::{Odometry, Path};
use agent_driver_llm_params as llm_params;
use agent_driver_planner::access::{BuiltinRules, LocalTools};
use agent_driver_planner::chain::{
    plan_frame, CandidateKind, ChainConfig, Degradation, EmbeddedReasoner, FrameInputs, Reasoner,
    SafetyOutcome, Services, Stage,
};
use agent_driver_planner::config::PlannerParams;
use agent_driver_planner::ego::{EgoTracker, OdomSample};
use agent_driver_planner::frames::{
    ego_or_standstill, GoalCarry, KeyframeQueue, Pushed, QueuePolicy,
};
use agent_driver_planner::openai::OpenAiReasoner;
use agent_driver_planner::output;
use agent_driver_planner::sync::{stamp_ns, Assembler, Part};
use agent_driver_runtime::diagnostics::{Counter, Diagnostics, Level};
use agent_driver_runtime::params::{self, ParamError};
use agent_driver_runtime::{qos, ParamSchema, RosNode};
use agent_driver_tools::frame::Vec2;
use agent_driver_tools::{ToolParams, ToolRegistry};
use anyhow::Context as _;

/// The node's parameters: [`PlannerParams`] (the one source of their names, defaults,
/// ranges and descriptions) and the shared `llm.*` section.
fn schema() -> Result<ParamSchema, ParamError> {
    Ok(llm_params::declare(
        ParamSchema::of::<PlannerParams>()?,
        "llm",
    ))
}

/// The reasoner the `reasoner` parameter names; `openai` needs usable `llm.*` parameters.
fn reasoner(node: &RosNode, p: &PlannerParams) -> anyhow::Result<Box<dyn Reasoner>> {
    if p.reasoner != "openai" {
        return Ok(Box::new(EmbeddedReasoner));
    }
    let client = llm_params::client(node, "llm")
        .context("reasoner is openai but the llm.* parameters are not usable")?;
    Ok(Box::new(OpenAiReasoner {
        client,
        settings: p.openai_settings(),
    }))
}

/// Counts what the queue did with a keyframe on `/diagnostics`.
fn count_push(pushed: Pushed, dropped: &Counter, skipped: &Counter) {
    match pushed {
        Pushed::Queued { dropped: d } => dropped.add(d.len() as u64),
        Pushed::Skipped => skipped.inc(),
    }
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let node = RosNode::builder("planner")
        .schema(schema()?)
        .build()
        .context("cannot start planner")?;
    let params: PlannerParams = params::config(node.params()).context("bad planner parameters")?;
    let cfg: ChainConfig = params.chain_config();
    let reasoner = reasoner(&node, &params)?;
    let tool_params = ToolParams {
        text_frame: cfg.text_frame,
        ..ToolParams::default()
    };
    tool_params
        .validate()
        .map_err(anyhow::Error::msg)
        .context("bad tool parameters")?;
    let registry = ToolRegistry::new(tool_params);

    let diagnostics = Diagnostics::new(&node, "planning")?;
    let planned = diagnostics.counter("frames_planned");
    let fallbacks = diagnostics.counter("fallback_plans");
    let degraded = diagnostics.counter("frames_with_fallback_reason");
    let late = diagnostics.counter("late_parts");
    let partial = diagnostics.counter("partial_keyframes");
    let llm_calls = diagnostics.counter("llm_calls");
    let llm_invalid = diagnostics.counter("llm_invalid_outputs");
    let dropped = diagnostics.counter("dropped_queue_full");
    let skipped = diagnostics.counter("skipped_busy");
    // the safety cascade: which candidate went out, and how often none was clear
    let safety_published: Vec<(CandidateKind, Counter)> = CandidateKind::ALL
        .iter()
        .map(|k| {
            (
                *k,
                diagnostics.counter(&format!("safety_published_{}", k.as_str())),
            )
        })
        .collect();
    let safety_all_flagged = diagnostics.counter("safety_all_flagged");
    let queue = Arc::new(KeyframeQueue::new(
        QueuePolicy::parse(&params.queue.policy).unwrap_or(QueuePolicy::Queue),
        params.queue.size,
    ));

    let tracker = Arc::new(Mutex::new(EgoTracker::new()));
    let assembler = Arc::new(Mutex::new(Assembler::new(
        Duration::from_millis(params.sync.wait_ms),
        params.sync.max_pending,
    )));
    // every part: into the assembler; complete keyframes go to the queue at once
    let insert = {
        let assembler = assembler.clone();
        let queue = queue.clone();
        let (dropped, skipped) = (dropped.clone(), skipped.clone());
        let late = late.clone();
        let partial = partial.clone();
        move |part: Part| {
            let ready = {
                let mut a = assembler.lock_or_recover();
                if !a.insert(part, Instant::now()) {
                    late.inc();
                }
                a.poll(Instant::now())
            };
            for k in ready {
                if !k.missing.is_empty() {
                    partial.inc();
                }
                count_push(queue.push(k), &dropped, &skipped);
            }
        }
    };
    {
        let tracker = tracker.clone();
        let insert = insert.clone();
        node.spawn_subscriber::<Odometry>(topics::ODOMETRY, qos::default(), move |m| {
            match OdomSample::from_msg(&m) {
                Some(s) => tracker.lock_or_recover().observe(s),
                None => {
                    tracing::warn!("odometry with non-finite values ignored for the history")
                }
            }
            insert(Part::Odometry(Box::new(m)));
        })?;
    }
    {
        let insert = insert.clone();
        node.spawn_subscriber::<MissionGoal>(topics::MISSION_GOAL, qos::default(), move |m| {
            insert(Part::Goal(m))
        })?;
    }
    {
        let insert = insert.clone();
        node.spawn_subscriber::<WorldDetections>(
            topics::WORLD_DETECTIONS,
            qos::default(),
            move |m| insert(Part::Detections(Box::new(m))),
        )?;
    }
    {
        let insert = insert.clone();
        node.spawn_subscriber::<WorldPredictions>(
            topics::WORLD_PREDICTIONS,
            qos::default(),
            move |m| insert(Part::Predictions(Box::new(m))),
        )?;
    }
    {
        let insert = insert.clone();
        node.spawn_subscriber::<WorldOccupancy>(
            topics::WORLD_OCCUPANCY,
            qos::default(),
            move |m| insert(Part::Occupancy(Box::new(m))),
        )?;
    }
    {
        let insert = insert.clone();
        node.spawn_subscriber::<WorldMap>(topics::WORLD_MAP, qos::default(), move |m| {
            insert(Part::Map(Box::new(m)))
        })?;
    }
    {
        let tracker = tracker.clone();
        let insert = insert.clone();
        node.spawn_subscriber::<AccelWithCovarianceStamped>(
            topics::ACCELERATION,
            qos::default(),
            move |m| {
                let l = &m.accel.accel.linear;
                let a = Vec2::new(l.x, l.y);
                // noted before the keyframe can be released by it
                tracker
                    .lock_or_recover()
                    .note_acceleration(stamp_ns(&m.header.stamp), a);
                insert(Part::Acceleration(m.header.stamp.clone(), a));
            },
        )?;
    }
    {
        let tracker = tracker.clone();
        node.spawn_subscriber::<SceneFrame>(topics::SCENE, qos::default(), move |m| {
            tracker
                .lock_or_recover()
                .note_scene(stamp_ns(&m.header.stamp), &m.scene_token);
        })?;
    }
    // timeouts of partial keyframes
    {
        let assembler = assembler.clone();
        let queue = queue.clone();
        let (dropped, skipped) = (dropped.clone(), skipped.clone());
        let partial = partial.clone();
        let node = node.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_millis(10));
            while node.until_shutdown(tick.tick()).await.is_some() {
                let ready = assembler.lock_or_recover().poll(Instant::now());
                for k in ready {
                    if !k.missing.is_empty() {
                        partial.inc();
                    }
                    count_push(queue.push(k), &dropped, &skipped);
                }
            }
        });
    }

    let traj_pub = node.publisher::<Trajectory>(topics::TRAJECTORY, qos::default())?;
    let path_pub = node.publisher::<Path>(topics::PATH, qos::default())?;
    let plan_pub = node.publisher::<PlanResult>(topics::PLAN, qos::default())?;
    let trace_pub = node.publisher::<ReasoningTrace>(topics::TRACE, qos::default())?;
    let ms = Duration::from_millis;
    let retry = ms(params.services.retry_after_ms);
    let tools = dds::DdsTools::new(
        node.service_client::<CallTool>(topics::CALL_TOOL)?,
        node.service_client::<ListTools>(topics::LIST_TOOLS)?,
        ms(params.services.call_timeout_ms),
        retry,
    );
    let memory = dds::DdsMemory::new(
        node.service_client::<QueryMemory>(topics::MEMORY_QUERY)?,
        ms(params.services.memory_timeout_ms),
        retry,
    );
    {
        let planned = planned.clone();
        let fallbacks = fallbacks.clone();
        diagnostics.spawn_periodic(Duration::from_secs(1), move || {
            let level = if fallbacks.get() > 0 {
                Level::Warn
            } else {
                Level::Ok
            };
            (level, format!("{} frames planned", planned.get()))
        });
    }
    tracing::info!("planner ready (reasoner {})", reasoner.name());

    let mut goals = GoalCarry::new();
    loop {
        let Some((k, released)) = node.until_shutdown(queue.next()).await else {
            break;
        };
        queue.set_busy(true);
        let goal = goals.goal_for(k.goal);
        let mut notes: Vec<Degradation> = Vec::new();
        if !k.missing.is_empty() {
            notes.push(Degradation::KeyframeIncomplete(
                k.missing.iter().map(|m| m.to_string()).collect(),
            ));
        }
        for p in &k.problems {
            notes.push(Degradation::InputProblem(p.to_string()));
        }
        let tracked = tracker.lock_or_recover().ego_at(k.stamp_ns, goal);
        let (ego, standstill) = ego_or_standstill(tracked, k.stamp_ns, goal);
        if standstill {
            notes.push(Degradation::NoOdometry);
        }
        let local = LocalTools {
            registry: &registry,
            frame: &k.frame,
        };
        let services = Services {
            tools: &tools,
            tools_fallback: Some(&local),
            memory: &memory,
            memory_fallback: Some(&BuiltinRules),
        };
        let inputs = FrameInputs {
            stamp: &k.stamp,
            ego: &ego,
            frame: &k.frame,
            missing: &k.missing,
        };
        let queued = released.elapsed().as_secs_f64();
        let mut out = plan_frame(&inputs, &services, reasoner.as_ref(), &cfg).await;
        // the graph's share before the chain: waiting for the keyframe's parts, queueing
        out.trace.latencies.splice(
            0..0,
            [
                (Stage::Sync, k.waited.as_secs_f64()),
                (Stage::Queue, queued),
            ],
        );
        out.trace.degradations.splice(0..0, notes);
        planned.inc();
        llm_calls.add(u64::from(out.trace.llm.calls));
        llm_invalid.add(u64::from(out.trace.llm.invalid));
        if out.source == agent_driver_planner::Source::Fallback {
            fallbacks.inc();
        }
        if out.safety != SafetyOutcome::Unchecked {
            if let Some((_, c)) = safety_published.iter().find(|(k, _)| *k == out.candidate) {
                c.inc();
            }
        }
        if out.safety == SafetyOutcome::AllFlagged {
            safety_all_flagged.inc();
        }
        if !out.trace.degradations.is_empty() {
            degraded.inc();
            tracing::warn!(
                "keyframe {}.{:09}: {}",
                k.stamp.sec,
                k.stamp.nanosec,
                out.reason()
            );
        }
        let speed = ego.speed();
        let results = [
            traj_pub
                .publish(output::trajectory(&k.stamp, &out.waypoints, speed))
                .await,
            path_pub
                .publish(output::path(&k.stamp, &out.waypoints))
                .await,
            trace_pub
                .publish(output::reasoning_trace(&k.stamp, &out))
                .await,
            plan_pub
                .publish(output::plan_result(&k.stamp, &out, cfg.text_frame))
                .await,
        ];
        for r in results {
            if let Err(e) = r {
                tracing::warn!("{e}");
            }
        }
        queue.set_busy(false);
    }
    Ok(())
}
