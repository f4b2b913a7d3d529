//! The `openai` reasoner's chain against the scripted OpenAI-compatible server (a TEST
//! FIXTURE over real HTTP on 127.0.0.1; it only replays what each test scripts), with
//! the in-process tool library and memory. No DDS: the graph tests cover the services.

use std::time::Duration;

use agent_driver_interfaces::builtin_interfaces::msg::Time;
use agent_driver_llm::{LlmClient, LlmConfig};
use agent_driver_planner::access::{BuiltinRules, LocalTools};
use agent_driver_planner::chain::{
    plan_frame, ChainConfig, Degradation, EmbeddedReasoner, FrameInputs, FrameOutcome, LlmFailure,
    Reasoner, Role, Services, Source, Stage, StageDeadlines,
};
use agent_driver_planner::ego::EgoState;
use agent_driver_planner::motion::{check_plausible, comfortable_stop, MotionLimits};
use agent_driver_planner::openai::{OpenAiReasoner, OpenAiSettings, ToolProtocol};
use agent_driver_planner::output::plan_result;
use agent_driver_planner::reflect::{colliding_steps, reflect, ReflectionCost};
use agent_driver_planner::safety::{
    braking_profile, braking_steps, CandidateKind, ReflectionVerdict, SafetyFallback, SafetyOutcome,
};
use agent_driver_planner::DrivingPlan;
use agent_driver_scripted_llm::{
    Match, RecordedRequest, Reply, ReplyBody, Rule, Script, ScriptedServer,
};
use agent_driver_tools::frame::{Object, Vec2};
use agent_driver_tools::textframe::TextFrame;
use agent_driver_tools::{Frame, ToolParams, ToolRegistry};
use serde_json::{json, Value};

const TOOL_STAGE: &str = "Call the perception functions";
const REASONING_STAGE: &str = "Driving Plan: <BEHAVIOUR> WITH <SPEED>";
const MOTION_STAGE: &str = "Plan a safe 3-second trajectory";
const GOOD_REASONING: &str = "Thoughts:\n - Notable Objects: car at (0.20,40.00)\n   Potential Effects: none within 3 s\nDriving Plan: MOVE FORWARD WITH A CONSTANT SPEED";
/// Straight ahead at 10 m/s in the paper frame (x right, y forward).
const GOOD_MOTION: &str =
    "[(0.00,5.00),(0.00,10.00),(0.00,15.00),(0.00,20.00),(0.00,25.00),(0.00,30.00)]";

fn ego(v: f64) -> EgoState {
    EgoState::straight_ahead(v)
}

/// A parked car 40 m ahead (base_link), empty predictions.
fn frame() -> Frame {
    Frame {
        objects: Some(vec![Object {
            id: 7,
            category: "car".into(),
            position: Vec2::new(40.0, 0.2),
            yaw: 0.0,
            length: 4.5,
            width: 1.9,
            velocity: Vec2::default(),
        }]),
        predictions: Some(Vec::new()),
        ..Frame::default()
    }
}

fn reasoner(server: &ScriptedServer, protocol: ToolProtocol) -> OpenAiReasoner {
    let cfg = LlmConfig {
        base_url: server.base_url(),
        model: "scripted".into(),
        max_retries: 0,
        request_timeout_s: 5.0,
        deadline_s: 5.0,
        ..LlmConfig::default()
    };
    OpenAiReasoner {
        client: LlmClient::new(cfg).expect("client"),
        settings: OpenAiSettings {
            protocol,
            ..OpenAiSettings::default()
        },
    }
}

fn config() -> ChainConfig {
    ChainConfig {
        deadlines: StageDeadlines {
            tools: Duration::from_secs(3),
            memory: Duration::from_secs(1),
            reasoning: Duration::from_secs(3),
            motion: Duration::from_secs(3),
        },
        ..ChainConfig::default()
    }
}

async fn run(reasoner: &dyn Reasoner, cfg: &ChainConfig) -> FrameOutcome {
    run_on(&frame(), reasoner, cfg).await
}

async fn run_on(frame: &Frame, reasoner: &dyn Reasoner, cfg: &ChainConfig) -> FrameOutcome {
    let registry = ToolRegistry::new(ToolParams::default());
    let tools = LocalTools {
        registry: &registry,
        frame,
    };
    let ego = ego(10.0);
    let stamp = Time::default();
    let inputs = FrameInputs {
        stamp: &stamp,
        ego: &ego,
        frame,
        missing: &[],
    };
    let services = Services {
        tools: &tools,
        tools_fallback: None,
        memory: &BuiltinRules,
        memory_fallback: None,
    };
    plan_frame(&inputs, &services, reasoner, cfg).await
}

/// Whether a degradation of `out` matches.
fn degraded(out: &FrameOutcome, p: impl Fn(&Degradation) -> bool) -> bool {
    out.trace.degradations.iter().any(p)
}

fn stage(m: &str) -> Match {
    Match {
        last_user_contains: Some(m.into()),
        ..Match::default()
    }
}

/// Listed as a vLLM server, so the motion call carries the waypoint grammar.
fn vllm(rules: Vec<Rule>) -> Script {
    Script {
        owned_by: Some("vllm".into()),
        ..Script::new(rules)
    }
}

fn good_script() -> Script {
    vllm(vec![
        Rule::new(
            "tools",
            Reply::tool_call(Some("c1"), "get_leading_object_detection", json!({})),
        )
        .when(stage(TOOL_STAGE)),
        Rule::new("reasoning", Reply::text(GOOD_REASONING)).when(stage(REASONING_STAGE)),
        Rule::new("motion", Reply::text(GOOD_MOTION)).when(stage(MOTION_STAGE)),
    ])
}

fn offered_tools(r: &RecordedRequest) -> Vec<String> {
    r.body["tools"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|t| t["function"]["name"].as_str().map(str::to_string))
                .collect()
        })
        .unwrap_or_default()
}

#[tokio::test]
async fn a_correct_llm_run_plans_in_three_calls_with_the_tool_results_in_the_prompts() {
    let server = ScriptedServer::start(good_script()).await.unwrap();
    let out = run(&reasoner(&server, ToolProtocol::AllAtOnce), &config()).await;
    let reqs = server.requests();
    assert!(
        out.trace.degradations.is_empty(),
        "no fallback expected: {}",
        out.reason()
    );
    assert_eq!(out.source, Source::Llm);
    assert_eq!(out.reasoner, "openai");
    // counted by the server, and by the chain
    assert_eq!(reqs.len(), 3);
    assert_eq!(out.trace.llm.calls, 3);
    assert!(out.trace.llm.calls <= 4);
    assert_eq!(out.trace.llm.invalid, 0);
    // the first call offers all twenty functions
    let offered = offered_tools(&reqs[0]);
    assert_eq!(offered.len(), 20, "{offered:?}");
    assert!(offered.contains(&"check_collision_for_planned_trajectory".to_string()));
    // the tool ran, and its answer reached the later prompts
    assert_eq!(out.tool_calls, 1);
    let tool_step = out
        .steps()
        .iter()
        .find(|s| s.role == Role::Tool && s.tool_name == "get_leading_object_detection")
        .expect("tool step");
    assert!(tool_step.ok);
    let motion_prompt = reqs[2].last_user().unwrap();
    assert!(
        motion_prompt.contains("*****Perception Results:*****"),
        "{motion_prompt}"
    );
    let (answer, via) = tool_step.text.rsplit_once('\n').unwrap();
    assert_eq!(via, "(answered by in-process tool library)");
    assert!(motion_prompt.contains(answer), "{motion_prompt}");
    assert!(motion_prompt.contains("Traffic Rules"));
    assert!(motion_prompt.contains("MOVE FORWARD WITH A CONSTANT SPEED"));
    // ego prompt first, then perception, memory, reasoning (the reference's order)
    let at = |s: &str| {
        motion_prompt
            .find(s)
            .unwrap_or_else(|| panic!("{s} missing"))
    };
    assert!(at("Ego States") < at("Perception Results"));
    assert!(at("Perception Results") < at("Traffic Rules"));
    assert!(at("Traffic Rules") < at("Reasoning"));
    // the motion call carries the waypoint grammar (constrained decoding)
    let body = reqs[2].body.to_string();
    assert!(body.contains("guided_grammar"), "{body}");
    // the plan and waypoints are the LLM's (paper frame -> base_link: y forward = x)
    assert_eq!(
        out.plan,
        Some(DrivingPlan::parse("MOVE FORWARD WITH A CONSTANT SPEED").unwrap())
    );
    assert!((out.waypoints[5].x - 30.0).abs() < 1e-9 && out.waypoints[5].y.abs() < 1e-9);
    // the trace's assistant steps are what the LLM said, one per call; what the embedded
    // fallback computed aside is recorded as notes
    let said: Vec<Stage> = out
        .steps()
        .iter()
        .filter(|s| s.role == Role::Assistant)
        .map(|s| s.stage)
        .collect();
    assert_eq!(said, [Stage::Tools, Stage::Reasoning, Stage::MotionPlan]);
    assert!(out
        .steps()
        .iter()
        .any(|s| s.stage == Stage::ChainOfThought && s.role == Role::Note));
    // the trace has every exchange
    for st in [
        Stage::Ego,
        Stage::Tools,
        Stage::Memory,
        Stage::Reasoning,
        Stage::MotionPlan,
        Stage::Reflection,
    ] {
        assert!(
            out.steps().iter().any(|s| s.stage == st),
            "stage {st:?} missing"
        );
    }
    server.shutdown().await;
}

#[tokio::test]
async fn garbage_from_the_server_falls_back_to_the_embedded_plan_and_says_why() {
    let script = Script {
        default: Some(Reply::body(ReplyBody::Garbage { text: None })),
        ..Script::default()
    };
    let server = ScriptedServer::start(script).await.unwrap();
    let out = run(&reasoner(&server, ToolProtocol::AllAtOnce), &config()).await;
    let embedded = run(&EmbeddedReasoner, &config()).await;
    assert_eq!(out.source, Source::Fallback);
    assert!(
        degraded(&out, |d| matches!(
            d,
            Degradation::ToolSelectionFailed(LlmFailure::Call(_))
        )),
        "{}",
        out.reason()
    );
    assert!(
        out.reason().contains("tools: LLM call failed: ")
            && out.reason().contains("; embedded tool selection used"),
        "{}",
        out.reason()
    );
    assert!(
        degraded(&out, |d| matches!(
            d,
            Degradation::MotionPlanFailed(LlmFailure::Call(_))
        )),
        "{}",
        out.reason()
    );
    assert_eq!(out.waypoints, embedded.waypoints);
    // failed calls count too
    assert_eq!(server.requests().len(), 3);
    assert_eq!(out.trace.llm.calls, 3);
    server.shutdown().await;
}

#[tokio::test]
async fn invalid_replies_get_one_repair_and_are_counted() {
    let script = Script::new(vec![
        Rule::new("tools", Reply::text("DONE")).when(stage(TOOL_STAGE)),
        Rule::new("reasoning", Reply::text("Go straight I guess.")),
    ]);
    let server = ScriptedServer::start(script).await.unwrap();
    let out = run(&reasoner(&server, ToolProtocol::AllAtOnce), &config()).await;
    let reqs = server.requests();
    // tools, reasoning, its repair, motion: the frame's budget of 4
    assert_eq!(reqs.len(), 4);
    assert_eq!(out.trace.llm.calls, 4);
    // the reasoning reply, its repair, the motion reply
    assert_eq!(out.trace.llm.invalid, 3);
    assert!(reqs[2]
        .last_user()
        .unwrap()
        .contains("Your answer was not valid"));
    assert!(
        degraded(&out, |d| matches!(
            d,
            Degradation::ReasoningFailed(LlmFailure::Invalid(_))
        )),
        "{}",
        out.reason()
    );
    assert!(
        degraded(&out, |d| matches!(
            d,
            Degradation::MotionPlanFailed(LlmFailure::Invalid(_))
        )),
        "{}",
        out.reason()
    );
    assert_eq!(out.source, Source::Fallback);
    assert!(out.waypoints.iter().all(|p| p.is_finite()));
    server.shutdown().await;
}

#[tokio::test]
async fn an_unknown_tool_is_fed_back_as_a_tool_error_within_the_budget() {
    let script = Script::new(vec![
        Rule::new(
            "tools",
            Reply::tool_call(Some("c1"), "get_everything", json!({})),
        )
        .then(Reply::tool_call(
            Some("c2"),
            "get_front_object_detections",
            json!({}),
        ))
        .when(stage(TOOL_STAGE)),
        Rule::new(
            "retry",
            Reply::tool_call(Some("c2"), "get_front_object_detections", json!({})),
        )
        .when(Match {
            after_tool_result: Some(false),
            last_user_contains: Some("Some calls failed".into()),
            ..Match::default()
        }),
        Rule::new("reasoning", Reply::text(GOOD_REASONING)).when(stage(REASONING_STAGE)),
        Rule::new("motion", Reply::text(GOOD_MOTION)).when(stage(MOTION_STAGE)),
    ]);
    let server = ScriptedServer::start(script).await.unwrap();
    let out = run(&reasoner(&server, ToolProtocol::AllAtOnce), &config()).await;
    let reqs = server.requests();
    assert_eq!(
        reqs.len(),
        4,
        "{:?}",
        reqs.iter().map(|r| &r.rule).collect::<Vec<_>>()
    );
    assert_eq!(reqs[1].rule.as_deref(), Some("retry"));
    // the follow-up carries the error of the unknown function as its tool result
    let msgs = reqs[1].body["messages"].as_array().unwrap();
    let tool_msg = msgs
        .iter()
        .find(|m| m["role"] == "tool")
        .expect("tool result message");
    assert_eq!(tool_msg["tool_call_id"], "c1");
    let err = tool_msg["content"].as_str().unwrap();
    assert!(
        err.starts_with("error:") && err.contains("get_everything"),
        "{err}"
    );
    assert_eq!(out.tool_calls, 2);
    assert_eq!(out.source, Source::Llm, "{}", out.reason());
    server.shutdown().await;
}

#[tokio::test]
async fn a_server_slower_than_the_deadline_falls_back_without_stalling() {
    let script = Script {
        default: Some(Reply::text(GOOD_MOTION).after(Duration::from_secs(30))),
        ..Script::default()
    };
    let server = ScriptedServer::start(script).await.unwrap();
    let mut cfg = config();
    cfg.deadlines = StageDeadlines {
        tools: Duration::from_millis(300),
        memory: Duration::from_secs(1),
        reasoning: Duration::from_millis(300),
        motion: Duration::from_millis(300),
    };
    let out = tokio::time::timeout(
        Duration::from_secs(20),
        run(&reasoner(&server, ToolProtocol::AllAtOnce), &cfg),
    )
    .await
    .expect("the chain must respect its deadlines");
    assert_eq!(out.source, Source::Fallback);
    assert!(
        degraded(&out, |d| matches!(
            d,
            Degradation::ToolSelectionFailed(LlmFailure::Call(_))
        )),
        "{}",
        out.reason()
    );
    assert!(
        degraded(&out, |d| matches!(
            d,
            Degradation::MotionPlanFailed(LlmFailure::Call(_))
        )),
        "{}",
        out.reason()
    );
    server.shutdown().await;
}

#[tokio::test]
async fn the_per_module_protocol_asks_each_module_and_offers_only_its_functions() {
    let script = Script::new(vec![
        Rule::new("detection?", Reply::text("YES")).when(stage("object detections")),
        Rule::new("prediction?", Reply::text("NO")).when(stage("predicted future")),
        Rule::new("occupancy?", Reply::text("NO")).when(stage("occupancy forecast")),
        Rule::new("map?", Reply::text("Yes.")).when(stage("map information")),
        Rule::new(
            "detection functions",
            Reply::tool_call(Some("d1"), "get_leading_object_detection", json!({})),
        )
        .when(stage("Call the detection functions")),
        Rule::new(
            "map functions",
            Reply::tool_call(Some("m1"), "get_current_shoulder", json!({})),
        )
        .when(stage("Call the map functions")),
        Rule::new("reasoning", Reply::text(GOOD_REASONING)).when(stage(REASONING_STAGE)),
        Rule::new("motion", Reply::text(GOOD_MOTION)).when(stage(MOTION_STAGE)),
    ]);
    let server = ScriptedServer::start(script).await.unwrap();
    let out = run(&reasoner(&server, ToolProtocol::PerModule), &config()).await;
    let reqs = server.requests();
    let rules: Vec<&str> = reqs.iter().filter_map(|r| r.rule.as_deref()).collect();
    assert_eq!(
        rules,
        [
            "detection?",
            "detection functions",
            "prediction?",
            "occupancy?",
            "map?",
            "map functions",
            "reasoning",
            "motion"
        ]
    );
    assert_eq!(out.trace.llm.calls, 8);
    // module questions offer no tools; function rounds offer that module's only
    assert!(offered_tools(&reqs[0]).is_empty());
    let detection = offered_tools(&reqs[1]);
    assert!(detection.contains(&"get_leading_object_detection".to_string()));
    assert!(!detection
        .iter()
        .any(|n| n.contains("future") || n.contains("shoulder")));
    let map = offered_tools(&reqs[5]);
    assert!(map.contains(&"get_current_shoulder".to_string()));
    assert!(!map.contains(&"get_leading_object_detection".to_string()));
    // one growing conversation: the map question sees the detection result
    let msgs: &Vec<Value> = reqs[4].body["messages"].as_array().unwrap();
    assert!(msgs
        .iter()
        .any(|m| m["role"] == "tool" && m["tool_call_id"] == "d1"));
    assert_eq!(out.tool_calls, 2);
    assert_eq!(out.source, Source::Llm, "{}", out.reason());
    server.shutdown().await;
}

#[tokio::test]
async fn with_the_tool_library_off_the_whole_perception_goes_into_the_prompt() {
    let server = ScriptedServer::start(good_script()).await.unwrap();
    let mut cfg = config();
    cfg.switches.tools = false;
    let out = run(&reasoner(&server, ToolProtocol::AllAtOnce), &cfg).await;
    let reqs = server.requests();
    // no tool-use call: reasoning and motion only
    assert_eq!(reqs.len(), 2);
    assert_eq!(out.trace.llm.calls, 2);
    assert_eq!(out.tool_calls, 0);
    assert!(reqs.iter().all(|r| offered_tools(r).is_empty()));
    let prompt = reqs[1].last_user().unwrap();
    assert!(prompt.contains("*****Perception Results:*****"), "{prompt}");
    // the parked car (id 7) is described without being asked for
    assert!(prompt.contains("car") && prompt.contains('7'), "{prompt}");
    assert_eq!(out.source, Source::Llm, "{}", out.reason());
    server.shutdown().await;
}

/// The car of [`frame`] parked 20 m ahead: the scripted straight plan at 10 m/s (30 m in
/// 3 s) drives into it, the embedded plan stops behind it.
fn parked_car_ahead() -> Frame {
    let mut f = frame();
    if let Some(objects) = f.objects.as_mut() {
        objects[0].position = Vec2::new(20.0, 0.2);
    }
    f
}

/// The published plan is what the planner's own checks call clear, it is the safety
/// cascade's `kind` candidate (the braking profile of the LLM's path, or the embedded
/// reasoner's plan for the same frame), and the PlanResult says so.
async fn assert_replaced_by(f: &Frame, out: &FrameOutcome, cfg: &ChainConfig, kind: CandidateKind) {
    assert_eq!(out.source, Source::Fallback, "{}", out.reason());
    assert!(
        out.collided_before && !out.collided_after,
        "{}",
        out.reason()
    );
    assert!(
        colliding_steps(f, &out.waypoints, &cfg.reflection).is_empty(),
        "published plan flagged: {:?}",
        out.waypoints
    );
    let limits = if kind == CandidateKind::EmergencyStop {
        cfg.limits.emergency()
    } else {
        cfg.limits.clone()
    };
    assert!(check_plausible(&out.waypoints, 10.0, &limits).is_ok());
    // what the LLM proposed is what reflection flagged
    assert!(!colliding_steps(f, &out.before_reflection, &cfg.reflection).is_empty());
    assert_eq!((out.candidate, out.safety), (kind, SafetyOutcome::Replaced));
    let (name, text) = match kind {
        CandidateKind::Embedded => {
            let embedded = run_on(f, &EmbeddedReasoner, cfg).await;
            assert_eq!(out.waypoints, embedded.before_reflection);
            ("embedded plan", "the embedded plan")
        }
        CandidateKind::Braking => {
            // the LLM's path, braked: some deceleration of the cascade's steps
            assert!(
                braking_steps(cfg.limits.max_accel)
                    .into_iter()
                    .any(|b| braking_profile(&out.before_reflection, 10.0, b) == out.waypoints),
                "{:?}",
                out.waypoints
            );
            ("braking profile", "the braking profile")
        }
        CandidateKind::EmergencyStop => {
            assert_eq!(
                out.waypoints,
                comfortable_stop(10.0, cfg.limits.emergency_decel)
            );
            ("emergency stop", "an emergency stop")
        }
        other => panic!("not asserted here: {other:?}"),
    };
    assert!(
        degraded(out, |d| matches!(
            d,
            Degradation::Safety(SafetyFallback { published, all_flagged: None, .. })
                if published.kind == kind
        )),
        "{}",
        out.reason()
    );
    assert!(
        out.reason().ends_with(&format!("; published {text}")),
        "{}",
        out.reason()
    );
    // and the PlanResult says so
    let msg = plan_result(&Time::default(), out, TextFrame::Paper);
    assert_eq!(msg.source, "fallback");
    assert_eq!(msg.safety_candidate, kind.as_str());
    assert_eq!(msg.safety_outcome, 1);
    assert!(msg.collision_before_reflection && !msg.collision_after_reflection);
    assert_eq!(msg.reason, out.reason());
    assert!(msg
        .waypoints
        .iter()
        .zip(&out.waypoints)
        .all(|(m, w)| m.x == w.x && m.y == w.y));
    let note = out
        .steps()
        .iter()
        .find(|s| {
            s.stage == Stage::Fallback && s.text.starts_with(&format!("published {text} (clear)"))
        })
        .unwrap_or_else(|| panic!("a note naming the {name}"));
    assert!(note.text.contains("LLM plan: collides at"), "{}", note.text);
}

#[tokio::test]
async fn an_llm_plan_into_a_parked_car_that_reflection_cannot_clear_gives_an_emergency_stop() {
    let server = ScriptedServer::start(good_script()).await.unwrap();
    let f = parked_car_ahead();
    let mut cfg = config();
    // one Newton step: the optimised plan moves, but not out of the car
    cfg.reflection.max_iterations = 1;
    let r = reflect(
        &f,
        &std::array::from_fn(|i| Vec2::new(5.0 * (i + 1) as f64, 0.0)),
        &cfg.reflection,
    );
    assert!(r.optimised && r.collided_after, "{}", r.detail);
    let out = run_on(&f, &reasoner(&server, ToolProtocol::AllAtOnce), &cfg).await;
    assert!(
        degraded(&out, |d| matches!(
            d,
            Degradation::Safety(SafetyFallback {
                why: ReflectionVerdict::StillCollides(_),
                ..
            })
        )),
        "{}",
        out.reason()
    );
    assert!(
        out.reason()
            .starts_with("reflection result still collides at "),
        "{}",
        out.reason()
    );
    assert!((out.before_reflection[5].x - 30.0).abs() < 1e-9);
    // 10 m/s, the car's rear 17.75 m ahead: no braking within the comfort band keeps the
    // gap ahead, so the emergency stop goes first
    assert_replaced_by(&f, &out, &cfg, CandidateKind::EmergencyStop).await;
    server.shutdown().await;
}

#[tokio::test]
async fn an_implausible_reflection_of_an_llm_plan_gives_an_emergency_stop() {
    let server = ScriptedServer::start(good_script()).await.unwrap();
    let f = parked_car_ahead();
    let mut cfg = config();
    // straight plans stay plausible; the reference optimiser's sideways move does not
    cfg.reflection.cost = ReflectionCost::Reference;
    cfg.limits = MotionLimits {
        max_lateral_jump: 0.05,
        ..MotionLimits::default()
    };
    let out = run_on(&f, &reasoner(&server, ToolProtocol::AllAtOnce), &cfg).await;
    let rejected = out.trace.degradations.iter().find_map(|d| match d {
        Degradation::Safety(SafetyFallback {
            why: ReflectionVerdict::Rejected(e),
            ..
        }) => Some(e.to_string()),
        _ => None,
    });
    let rejected = rejected.unwrap_or_else(|| panic!("{}", out.reason()));
    // the reference optimiser's plan breaks a limit (sideways, or the comfort band)
    assert!(rejected.starts_with("step "), "{rejected}");
    assert!(
        out.reason()
            .starts_with("reflection result rejected (step "),
        "{}",
        out.reason()
    );
    assert!((out.before_reflection[5].x - 30.0).abs() < 1e-9);
    // 10 m/s, the car's rear 17.75 m ahead: no braking within the comfort band keeps the
    // gap ahead, so the emergency stop goes first
    assert_replaced_by(&f, &out, &cfg, CandidateKind::EmergencyStop).await;
    server.shutdown().await;
}

#[tokio::test]
async fn an_llm_plan_veering_into_a_parked_car_gives_the_embedded_plan() {
    // the LLM veers left towards a car parked beside the lane, 9 m ahead; braking along
    // that path still reaches the car, the embedded reasoner keeps its lane
    let mut f = frame();
    if let Some(objects) = f.objects.as_mut() {
        objects[0].position = Vec2::new(9.0, 3.0);
    }
    let veer =
        "[(-0.50,5.00),(-1.50,10.00),(-2.50,15.00),(-3.00,20.00),(-3.00,25.00),(-3.00,30.00)]";
    let script = vllm(vec![
        Rule::new(
            "tools",
            Reply::tool_call(Some("c1"), "get_leading_object_detection", json!({})),
        )
        .when(stage(TOOL_STAGE)),
        Rule::new("reasoning", Reply::text(GOOD_REASONING)).when(stage(REASONING_STAGE)),
        Rule::new("motion", Reply::text(veer)).when(stage(MOTION_STAGE)),
    ]);
    let server = ScriptedServer::start(script).await.unwrap();
    let mut cfg = config();
    // no repulsion: self-reflection cannot move the plan off the car
    cfg.reflection.alpha = 0.0;
    let out = run_on(&f, &reasoner(&server, ToolProtocol::AllAtOnce), &cfg).await;
    assert!(
        (out.before_reflection[5].y - 3.0).abs() < 1e-9,
        "{}",
        out.reason()
    );
    let braked = out
        .trace
        .degradations
        .iter()
        .find_map(|d| match d {
            Degradation::Safety(SafetyFallback { .. }) => Some(out.reason()),
            _ => None,
        })
        .expect("the cascade replaced the LLM plan");
    assert!(braked.contains("; published the embedded plan"), "{braked}");
    let note = out
        .steps()
        .iter()
        .find(|s| s.stage == Stage::Fallback && s.text.starts_with("published"))
        .expect("fallback note");
    assert!(
        note.text.contains("braking profile: ") && note.text.contains("collides at 1.0, 1.5"),
        "{}",
        note.text
    );
    assert_replaced_by(&f, &out, &cfg, CandidateKind::Embedded).await;
    server.shutdown().await;
}
