//! The embedded reasoner on the sample validation bag, scored with `agent_driver_eval`
//! against the bag's ground truth: it must beat the constant-velocity plan on L2 and not
//! collide more often. Prints both metric rows (`--nocapture`) for tuning.

use agent_driver_eval::scenario::{load_scenario, Plan, PlanSet};
use agent_driver_eval::{aggregate, score_baseline, score_plans, Baseline, Metrics};
use agent_driver_planner::access::{BuiltinRules, LocalTools};
use agent_driver_planner::chain::{
    plan_frame, ChainConfig, Degradation, EmbeddedReasoner, FrameInputs, Services,
};
use agent_driver_planner::motion::check_plausible;
use agent_driver_planner::reflect::{colliding_steps, reflect};
use agent_driver_planner::safety::{ReflectionVerdict, SafetyFallback};
use agent_driver_planner::DrivingPlan;
use agent_driver_tools::{ToolParams, ToolRegistry};

fn row(name: &str, m: &Metrics) -> String {
    let s = &m.stp3;
    format!(
        "{name:<18} L2 1/2/3/avg {:.3} {:.3} {:.3} {:.3}  coll% {:.2} {:.2} {:.2} {:.2}  uniad coll% avg {:.2}",
        s.l2[0], s.l2[1], s.l2[2], s.l2[3],
        s.collision_percent[0], s.collision_percent[1], s.collision_percent[2], s.collision_percent[3],
        m.uniad.collision_percent[3]
    )
}

#[test]
fn embedded_reasoner_beats_constant_velocity_on_the_val_bag() {
    let bag = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../bags/val");
    let frames = agent_driver_replay::read_bag(&bag)
        .expect("read bags/val")
        .frames;
    assert!(frames.len() > 50, "only {} keyframes", frames.len());
    let registry = ToolRegistry::new(ToolParams::default());
    // tuning knob: PLANNER_EMBEDDED_JSON='{"anticipation": 2.0}' overrides EmbeddedParams
    let mut cfg = ChainConfig::default();
    if let Ok(j) = std::env::var("PLANNER_EMBEDDED_JSON") {
        cfg.embedded = serde_json::from_str(&j).expect("PLANNER_EMBEDDED_JSON is EmbeddedParams");
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .build()
        .unwrap();
    let mut plans = PlanSet::default();
    let (mut plan_agree, mut labelled, mut notes, mut reflected) = (0, 0, 0, 0);
    let (mut changed, mut all_flagged) = (0, 0);
    for f in &frames {
        let tools = LocalTools {
            registry: &registry,
            frame: &f.frame,
        };
        let inputs = FrameInputs {
            stamp: &f.stamp,
            ego: &f.ego,
            frame: &f.frame,
            missing: &[],
        };
        let services = Services {
            tools: &tools,
            tools_fallback: None,
            memory: &BuiltinRules,
            memory_fallback: None,
        };
        let out = rt.block_on(plan_frame(&inputs, &services, &EmbeddedReasoner, &cfg));
        // the chain itself ran (tools in-process); only reflection may add a note
        assert!(
            out.trace.degradations.iter().all(|d| matches!(
                d,
                Degradation::Safety(SafetyFallback {
                    why: ReflectionVerdict::Rejected(_)
                        | ReflectionVerdict::StillCollides(_)
                        | ReflectionVerdict::Clear
                        | ReflectionVerdict::NotCleared(_),
                    ..
                })
            )),
            "{}: {}",
            f.stamp_ns,
            out.reason()
        );
        if !out.trace.degradations.is_empty() {
            notes += 1;
        }
        if out.source == agent_driver_planner::Source::Reflected {
            reflected += 1;
        }
        // the published plan is flagged only when every candidate was
        // (the emergency stop is held to the emergency limits)
        let limits = if out.candidate == agent_driver_planner::chain::CandidateKind::EmergencyStop {
            cfg.limits.emergency()
        } else {
            cfg.limits.clone()
        };
        let flagged = !colliding_steps(&f.frame, &out.waypoints, &cfg.reflection).is_empty()
            || check_plausible(&out.waypoints, f.ego.speed(), &limits).is_err();
        assert_eq!(
            flagged,
            out.collided_after,
            "{}: {}",
            f.stamp_ns,
            out.reason()
        );
        if flagged {
            all_flagged += 1;
            println!("{} every candidate flagged: {}", f.stamp_ns, out.reason());
            assert!(
                matches!(
                    &out.trace.degradations[..],
                    [Degradation::Safety(SafetyFallback {
                        all_flagged: Some(_),
                        ..
                    })]
                ),
                "{}: {}",
                f.stamp_ns,
                out.reason()
            );
        }
        // what the chain published before the rule: the reflected plan when plausible,
        // else the plan as it came to reflection, flagged or not
        let r = reflect(&f.frame, &out.before_reflection, &cfg.reflection);
        let old =
            if r.optimised && check_plausible(&r.waypoints, f.ego.speed(), &cfg.limits).is_ok() {
                r.waypoints
            } else {
                out.before_reflection
            };
        if old != out.waypoints {
            changed += 1;
        }
        if let (Some(p), Some(gt)) = (out.plan, f.future) {
            labelled += 1;
            if p == DrivingPlan::label_future(f.ego.last_step(), &gt) {
                plan_agree += 1;
            }
        }
        plans.plans.insert(
            f.stamp_ns,
            Plan {
                waypoints: out.waypoints.iter().map(|p| [p.x, p.y]).collect(),
                before_reflection: out.before_reflection.iter().map(|p| [p.x, p.y]).collect(),
                source: out.source.as_str().into(),
                safety_candidate: out.candidate.as_str().into(),
            },
        );
    }
    let scenario = load_scenario(&bag).unwrap();
    let ours = aggregate(
        &score_plans(&scenario.frames, "embedded", &plans, false)
            .unwrap()
            .frames,
    )
    .unwrap();
    let cv = aggregate(
        &score_baseline(&scenario.frames, Baseline::ConstantVelocity)
            .unwrap()
            .frames,
    )
    .unwrap();
    println!("{}", row("constant_velocity", &cv));
    println!("{}", row("embedded", &ours));
    println!("driving plan = ground-truth label on {plan_agree}/{labelled} frames; {reflected} reflected, {notes} with a reflection note");
    println!("the safety rule changed the published plan on {changed}/{} frames; every candidate flagged on {all_flagged}", frames.len());
    assert!(
        ours.stp3.l2[3] < cv.stp3.l2[3],
        "L2 {} not below constant velocity {}",
        ours.stp3.l2[3],
        cv.stp3.l2[3]
    );
    let colls = |m: &Metrics| m.stp3.collisions_per_step.iter().sum::<u64>();
    assert!(
        colls(&ours) <= colls(&cv),
        "{} collisions vs {}",
        colls(&ours),
        colls(&cv)
    );
}
