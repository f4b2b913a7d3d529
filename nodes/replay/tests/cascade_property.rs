//! The safety cascade's rule as a property: random proposals (constant-velocity plans
//! at random speeds and drifts, and garbage within the parser's bounds) on random
//! keyframes of `bags/val` and `bags/val_extra`, planned by the whole chain (in-process
//! tools and memory) -> the published plan is plausible (the comfort band; the emergency
//! stop its own limit) and clear, unless every candidate is flagged; then it is one a
//! vehicle can follow (the emergency limits) and collision-free when any candidate is.

use std::sync::OnceLock;

use agent_driver_planner::access::{BuiltinRules, LocalTools};
use agent_driver_planner::chain::{
    plan_frame, CandidateKind, ChainConfig, Degradation, FrameInputs, FrameOutcome,
    ProposalRequest, SafetyOutcome, Services,
};
use agent_driver_planner::motion::{check_plausible, comfortable_stop, Waypoints};
use agent_driver_planner::reflect::colliding_steps;
use agent_driver_planner::safety::SafetyFallback;
use agent_driver_replay::proposing::ProposingReasoner;
use agent_driver_replay::ScenarioKeyframe;
use agent_driver_tools::frame::Vec2;
use agent_driver_tools::{ToolParams, ToolRegistry};
use proptest::prelude::*;

fn keyframes() -> &'static [ScenarioKeyframe] {
    static FRAMES: OnceLock<Vec<ScenarioKeyframe>> = OnceLock::new();
    FRAMES.get_or_init(|| {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../bags");
        ["val", "val_extra"]
            .iter()
            .flat_map(|b| {
                agent_driver_replay::read_bag(&root.join(b))
                    .expect("read bag")
                    .frames
            })
            .collect()
    })
}

/// A proposal: straight-ish at a random speed, or six points anywhere within 60 m.
fn proposal() -> impl Strategy<Value = Waypoints> {
    let cruise = (0.0..20.0f64, -1.5..1.5f64, -0.3..0.3f64).prop_map(|(v, drift, curve)| {
        std::array::from_fn(|i| {
            let t = 0.5 * (i + 1) as f64;
            Vec2::new(v * t, drift * t + curve * t * t)
        })
    });
    let garbage = proptest::array::uniform6((-10.0..60.0f64, -30.0..30.0f64))
        .prop_map(|pts| pts.map(|(x, y)| Vec2::new(x, y)));
    prop_oneof![3 => cruise, 1 => garbage]
}

/// Plans `proposed` on `f` with the whole chain.
fn plan(f: &ScenarioKeyframe, proposed: Waypoints, cfg: &ChainConfig) -> FrameOutcome {
    let registry = ToolRegistry::new(ToolParams::default());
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
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .build()
        .unwrap();
    rt.block_on(plan_frame(
        &inputs,
        &services,
        &ProposingReasoner(move |_: &ProposalRequest<'_>| proposed),
        cfg,
    ))
}

/// The property is not vacuous: over the bags, constant-velocity proposals are kept where
/// clear, and replaced (by reflection and by later candidates) where flagged.
#[test]
fn the_cascade_keeps_and_replaces_proposals_on_the_bags() {
    let cfg = ChainConfig::default();
    let mut seen = std::collections::BTreeMap::new();
    for f in keyframes().iter().step_by(3) {
        let v = f.ego.speed();
        let naive: Waypoints = std::array::from_fn(|i| Vec2::new(v * 0.5 * (i + 1) as f64, 0.0));
        let out = plan(f, naive, &cfg);
        if out.safety == SafetyOutcome::AllFlagged {
            println!("all flagged at {:?}, {v:.2} m/s: {}", f.stamp, out.reason());
        }
        *seen.entry((out.safety, out.candidate)).or_insert(0) += 1;
    }
    println!("{seen:?}");
    let count = |o: SafetyOutcome, k: CandidateKind| seen.get(&(o, k)).copied().unwrap_or(0);
    assert!(
        count(SafetyOutcome::ProposalClear, CandidateKind::Proposal) > 20,
        "{seen:?}"
    );
    assert!(
        count(SafetyOutcome::Replaced, CandidateKind::Reflected) > 10,
        "{seen:?}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 160, ..ProptestConfig::default() })]

    #[test]
    fn the_published_plan_is_plausible_and_flagged_only_when_every_candidate_is(
        pick in any::<proptest::sample::Index>(),
        proposed in proposal(),
    ) {
        let frames = keyframes();
        let f = &frames[pick.index(frames.len())];
        let cfg = ChainConfig::default();
        let out = plan(f, proposed, &cfg);
        prop_assert_eq!(out.before_reflection, proposed);
        prop_assert!(out.waypoints.iter().all(|p| p.is_finite()));
        let limits = if out.candidate == CandidateKind::EmergencyStop {
            cfg.limits.emergency()
        } else {
            cfg.limits.clone()
        };
        let speed = f.ego.speed();
        let plausible = check_plausible(&out.waypoints, speed, &limits);
        let flagged = !colliding_steps(&f.frame, &out.waypoints, &cfg.reflection).is_empty();
        prop_assert_eq!(flagged, out.collided_after);
        match out.safety {
            SafetyOutcome::AllFlagged => {
                let all = out.trace.degradations.iter().find_map(|d| match d {
                    Degradation::Safety(SafetyFallback { all_flagged: Some(all), .. }) => Some(all),
                    _ => None,
                });
                let all = all.expect("every candidate listed");
                prop_assert!(all.iter().all(|c| !c.is_clear()), "{}", out.reason());
                // the emergency stop was checked (as itself, or as an earlier candidate
                // with the same waypoints, e.g. standing still)
                let emergency = comfortable_stop(speed, cfg.limits.emergency_decel);
                prop_assert!(all.iter().any(|c| c.waypoints == emergency), "{}", out.reason());
                // one a vehicle can follow is preferred to one it cannot
                let feasible = check_plausible(&out.waypoints, speed, &cfg.limits.emergency());
                if all.iter().any(|c| c.infeasible.is_none()) {
                    prop_assert!(feasible.is_ok(), "{:?}: {}", feasible, out.reason());
                }
                // and a collision-free one to any that collides
                if all.iter().any(|c| c.infeasible.is_none() && c.colliding.is_empty()) {
                    prop_assert!(!flagged, "{}", out.reason());
                }
            }
            SafetyOutcome::ProposalClear | SafetyOutcome::Replaced => {
                prop_assert!(!flagged, "{}", out.reason());
                prop_assert!(plausible.is_ok(), "{:?}: {}", plausible, out.reason());
                if out.safety == SafetyOutcome::ProposalClear {
                    prop_assert_eq!(out.waypoints, proposed);
                }
            }
            SafetyOutcome::Unchecked => prop_assert!(false, "reflection is on"),
        }
    }
}
