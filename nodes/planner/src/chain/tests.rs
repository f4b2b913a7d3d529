//! Unit tests of the chain.

use agent_driver_tools::frame::{Object, Vec2};
use agent_driver_tools::{Module, ToolParams, ToolRegistry};
use serde_json::Value;

use super::*;
use crate::access::{AccessError, BoxFuture, BuiltinRules, LocalTools, ToolReply};
use crate::embedded::EmbeddedParams;
use crate::motion::check_plausible;
use crate::reflect::reflect;
use crate::safety::{
    braking_profile, braking_steps, CandidateKind, ReflectionVerdict, SafetyFallback, SafetyOutcome,
};

fn ego(v: f64) -> EgoState {
    EgoState::straight_ahead(v)
}

/// A car (id 7) stopped `x` m ahead, 0.2 m left of the ego's path.
pub(crate) fn frame_with_stopped_car(x: f64) -> Frame {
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
        Box::pin(async { Err(AccessError::Failed("no server".into())) })
    }
    fn call_tool<'a>(
        &'a self,
        _s: &'a Time,
        _f: &'a str,
        _a: &'a str,
    ) -> BoxFuture<'a, Result<ToolReply, AccessError>> {
        Box::pin(async { Err(AccessError::Failed("no server available".into())) })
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
    plan_frame(&inputs, &services, &EmbeddedReasoner, cfg).await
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
    let cfg = ChainConfig::default();
    let out = run_local(&frame, &cfg, 10.0).await;
    // the IDM brakes harder than the comfort band here; the cascade brakes its path
    // within it and that is clear
    assert!(
        out.trace
            .degradations
            .iter()
            .all(|d| matches!(d, Degradation::Safety(_))),
        "{}",
        out.reason()
    );
    assert!(!out.collided_after && !published_collides(&out, &frame, &cfg));
    assert!(check_plausible(&out.waypoints, 10.0, &cfg.limits).is_ok());
    assert!(
        out.waypoints[5].x < 22.0 - 2.25 - 2.04,
        "{:?}",
        out.waypoints
    );
    let plan = out.plan.unwrap();
    assert!(plan.reference_label().contains("DECELERATION"), "{plan}");
    let stages: Vec<Stage> = out.steps().iter().map(|s| s.stage).collect();
    for s in [
        Stage::Ego,
        Stage::Tools,
        Stage::Memory,
        Stage::ChainOfThought,
        Stage::TaskPlan,
        Stage::MotionPlan,
        Stage::Reflection,
    ] {
        assert!(stages.contains(&s), "{s:?} missing in {stages:?}");
    }
    assert_eq!(out.tool_calls, 3);
    assert_eq!(out.notable.len(), 1);
    assert_eq!(out.notable[0].id, 7);
    assert!(out
        .steps()
        .iter()
        .any(|s| s.tool_name == "get_object_detections_in_range" && s.text.contains("car (id 7)")));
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
    assert_eq!(
        out.trace.degradations[..1],
        [Degradation::ToolServiceFailed {
            why: "/agent_driver/call_tool: no server available".into(),
            fallback: Some("in-process tool library".into()),
        }]
    );
    // besides, at most the safety cascade's replacement of the hard-braking plan
    assert!(out.trace.degradations[1..]
        .iter()
        .all(|d| matches!(d, Degradation::Safety(_))));
    assert!(
        out.reason().starts_with(
            "tools: /agent_driver/call_tool: no server available; used in-process tool library"
        ),
        "{}",
        out.reason()
    );
    assert_eq!(out.notable.len(), 1);
    // without a fallback the perception is empty and the plan runs on
    let out = run(&frame, &Dead, None, &ChainConfig::default(), 10.0).await;
    assert!(
        matches!(
            out.trace.degradations.first(),
            Some(Degradation::ToolServiceFailed { fallback: None, .. })
        ),
        "{}",
        out.reason()
    );
    assert!(out.reason().contains("no fallback"), "{}", out.reason());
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
            matches!(
                &out.trace.degradations[..],
                [Degradation::Safety(SafetyFallback {
                    all_flagged: Some(_),
                    ..
                })]
            ),
            "{}",
            out.reason()
        );
    }
    assert!(out
        .steps()
        .iter()
        .any(|s| s.text == "tool use switched off"));
}

#[tokio::test]
async fn an_implausible_embedded_plan_goes_to_the_cascade_and_without_reflection_stops() {
    let frame = Frame::default();
    let mut cfg = ChainConfig::default();
    cfg.limits.max_speed = 5.0; // the ego's 10 m/s is now implausible
    let out = run_local(&frame, &cfg, 10.0).await;
    // nothing at 10 m/s is plausible under a 5 m/s limit: the cascade checked every
    // candidate and says so; the least bad is the embedded plan itself
    assert!(
        matches!(
            &out.trace.degradations[..],
            [Degradation::Safety(SafetyFallback {
                all_flagged: Some(_),
                ..
            })]
        ),
        "{}",
        out.reason()
    );
    assert_eq!(out.safety, SafetyOutcome::AllFlagged);
    let reason = out.reason();
    for name in [
        "embedded plan: implausible",
        "braking profile: implausible",
        "comfortable stop: implausible",
        "emergency stop: implausible",
    ] {
        assert!(reason.contains(name), "{name}: {reason}");
    }
    assert!(out.steps().iter().any(|s| s
        .text
        .starts_with("the embedded plan is implausible (step 1 implies")));
    // with self-reflection off nothing else is checked: the draft itself becomes the
    // comfortable stop, as before the cascade
    cfg.switches.reflection = false;
    let out = run_local(&frame, &cfg, 10.0).await;
    assert_eq!(out.source, Source::Fallback);
    assert!(
        matches!(
            &out.trace.degradations[..],
            [Degradation::EmbeddedPlanImplausible(_)]
        ),
        "{}",
        out.reason()
    );
    assert_eq!(out.safety, SafetyOutcome::Unchecked);
    assert!(
        out.reason().contains("comfortable stop"),
        "{}",
        out.reason()
    );
    assert!(out.waypoints[5].x < 30.0 && out.waypoints[0].x > 0.0);
}

/// The plan published, re-checked with self-reflection's collision check.
fn published_collides(out: &FrameOutcome, frame: &Frame, cfg: &ChainConfig) -> bool {
    !crate::reflect::colliding_steps(frame, &out.waypoints, &cfg.reflection).is_empty()
}

#[tokio::test]
async fn a_flagged_plan_with_an_implausible_reflection_is_braked_along_its_path() {
    // no chain of thought: constant velocity, 10 m/s into a car stopped 30 m ahead
    let frame = frame_with_stopped_car(30.0);
    let mut cfg = ChainConfig::default();
    cfg.switches.chain_of_thought = false;
    // the reference's optimiser moves waypoints sideways, and any sideways move is now
    // implausible
    cfg.reflection.cost = crate::reflect::ReflectionCost::Reference;
    cfg.limits.max_lateral_jump = 0.05;
    let out = run_local(&frame, &cfg, 10.0).await;
    assert!(out.collided_before);
    assert!((out.before_reflection[5].x - 30.0).abs() < 1e-6);
    match &out.trace.degradations[..] {
        [Degradation::Safety(SafetyFallback {
            why: ReflectionVerdict::Rejected(e),
            published,
            all_flagged: None,
        })] => {
            assert!(e.to_string().starts_with("step"), "{e}");
            assert_eq!(published.kind, CandidateKind::Braking);
        }
        other => panic!("{other:?}"),
    }
    assert!(
        out.reason().starts_with("reflection result rejected (step")
            && out.reason().ends_with("; published the braking profile"),
        "{}",
        out.reason()
    );
    assert_eq!(out.source, Source::Fallback);
    assert_eq!(
        (out.candidate, out.safety),
        (CandidateKind::Braking, SafetyOutcome::Replaced)
    );
    // the least deceleration of the cascade's steps that clears the path
    let steps = braking_steps(cfg.limits.max_accel);
    let k = steps
        .iter()
        .position(|b| braking_profile(&out.before_reflection, 10.0, *b) == out.waypoints)
        .expect("a braking profile of the proposal's path");
    if k > 0 {
        // a softer one would not keep the gap ahead the cascade aims for
        let softer = braking_profile(&out.before_reflection, 10.0, steps[k - 1]);
        let aim = cfg.reflection.with_gap_ahead();
        assert!(!crate::reflect::colliding_steps(&frame, &softer, &aim).is_empty());
    }
    assert!(!out.collided_after);
    assert!(!published_collides(&out, &frame, &cfg));
    assert!(check_plausible(&out.waypoints, 10.0, &cfg.limits).is_ok());
    let plan = out.plan.expect("relabelled");
    assert_eq!(
        plan,
        DrivingPlan::label_future(ego(10.0).last_step(), &out.waypoints)
    );
    let note = out
        .steps()
        .iter()
        .find(|s| s.stage == Stage::Fallback && s.text.starts_with("published"))
        .expect("fallback note");
    assert!(
        note.text
            .starts_with("published the braking profile (clear)"),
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
    assert!(out.trace.degradations.is_empty(), "{}", out.reason());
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
    let (published, all) = match &out.trace.degradations[..] {
        [Degradation::Safety(SafetyFallback {
            published,
            all_flagged: Some(all),
            ..
        })] => (published, all),
        other => panic!("{other:?}"),
    };
    let kinds: Vec<CandidateKind> = all.iter().map(|c| c.kind).collect();
    assert!(kinds.contains(&CandidateKind::Proposal), "{kinds:?}");
    assert!(kinds.contains(&CandidateKind::ComfortableStop), "{kinds:?}");
    assert!(all.iter().all(|c| !c.is_clear()));
    assert_eq!(published.waypoints, out.waypoints);
    let reason = out.reason();
    assert!(
        reason.contains("; every candidate is flagged (")
            && reason.contains("embedded plan: ")
            && reason.contains("comfortable stop: ")
            && reason.contains("; published the least bad: "),
        "{reason}"
    );
    // the least bad is one of the candidates, plausible, and named in the reason
    let article = match published.kind {
        CandidateKind::ComfortableStop => "a",
        CandidateKind::EmergencyStop => "an",
        _ => "the",
    };
    let named = format!("published the least bad: {article} {} (", published.name);
    assert!(reason.contains(&named), "{named}: {reason}");
    // every candidate collides from the first waypoint: a plausible one goes out
    assert!(
        check_plausible(&out.waypoints, 10.0, &cfg.limits).is_ok(),
        "{reason}"
    );
    assert!(out.waypoints.iter().all(|p| p.is_finite()));
    assert!(out
        .steps()
        .iter()
        .any(|s| s.role == Role::Note && !s.ok && s.text.starts_with("published ")));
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
