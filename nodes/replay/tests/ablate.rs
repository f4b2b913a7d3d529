//! The ablation study on the repository's sample bags (memory from `bags/train`, scored
//! on `bags/val`): every configuration plans and scores every keyframe, the full row is
//! what planning the same keyframes directly with the default chain gives, and the
//! switched-off stages change what they should.

use std::path::{Path, PathBuf};

use agent_driver_eval::scenario::{load_scenario, Plan, PlanSet};
use agent_driver_eval::{aggregate, score_plans};
use agent_driver_planner::access::{LocalMemory, LocalTools};
use agent_driver_planner::chain::{
    plan_frame, ChainConfig, EmbeddedReasoner, FrameInputs, Services,
};
use agent_driver_replay::ablate::{setup, study, AblationRow};
use agent_driver_replay::read_bag;

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(p)
}

#[test]
fn ablation_on_the_val_bag() {
    let val = repo("bags/val");
    let setup = setup(&[repo("bags/train")], &repo("params/commonsense")).unwrap();
    assert!(setup.experiences > 100, "{} experiences", setup.experiences);
    let report = study(&setup, &val).unwrap();
    println!("{}", report.table());
    let scenario = load_scenario(&val).unwrap();
    let n = scenario.frames.len();
    assert!(n > 100, "{n} keyframes");
    assert_eq!(report.keyframes, n);
    let names: Vec<&str> = report.rows.iter().map(|r| r.config.name).collect();
    assert_eq!(
        names,
        [
            "full",
            "no_tool_library",
            "no_commonsense",
            "no_experience",
            "no_chain_of_thought",
            "no_task_plan",
            "no_self_reflection"
        ]
    );
    // every configuration planned and scored every keyframe with its own plan
    for r in &report.rows {
        assert_eq!(r.planned, n, "{}", r.config.name);
        assert_eq!(r.metrics.frames, n, "{}", r.config.name);
        assert_eq!(
            (r.metrics.missing, r.metrics.invalid),
            (0, 0),
            "{}",
            r.config.name
        );
    }

    // the full row is the default chain planning the same keyframes directly
    let frames = read_bag(&val).unwrap().frames;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .build()
        .unwrap();
    let memory = LocalMemory(&setup.memory);
    let mut plans = PlanSet::default();
    for f in &frames {
        let tools = LocalTools {
            registry: &setup.registry,
            frame: &f.frame,
        };
        let services = Services {
            tools: &tools,
            tools_fallback: None,
            memory: &memory,
            memory_fallback: None,
        };
        let inputs = FrameInputs {
            stamp: &f.stamp,
            ego: &f.ego,
            frame: &f.frame,
            missing: &[],
        };
        let out = rt.block_on(plan_frame(
            &inputs,
            &services,
            &EmbeddedReasoner,
            &ChainConfig::default(),
        ));
        plans.plans.insert(
            f.stamp_ns,
            Plan {
                waypoints: out.waypoints.iter().map(|p| [p.x, p.y]).collect(),
                before_reflection: vec![],
                source: out.source.as_str().into(),
                safety_candidate: out.candidate.as_str().into(),
            },
        );
    }
    let direct = aggregate(
        &score_plans(&scenario.frames, "direct", &plans, false)
            .unwrap()
            .frames,
    )
    .unwrap();
    let row = |name: &str| -> &AblationRow {
        report.rows.iter().find(|r| r.config.name == name).unwrap()
    };
    let full = row("full");
    assert_eq!(full.metrics, direct);

    // the switched-off stage really is off
    assert!(full.tool_calls > 0);
    assert_eq!(row("no_tool_library").tool_calls, 0);
    assert!(full.reflected > 0);
    assert_eq!(row("no_self_reflection").reflected, 0);
    let coll = |r: &AblationRow| r.metrics.stp3.collisions_per_step.iter().sum::<u64>();
    let uniad_coll = |r: &AblationRow| r.metrics.uniad.collisions_per_step.iter().sum::<u64>();
    // without the objects (no tools to see them, or no chain of thought to react to
    // them) the embedded plan collides more often
    for name in ["no_tool_library", "no_chain_of_thought"] {
        assert!(
            coll(row(name)) > coll(full),
            "{name}: {} vs {}",
            coll(row(name)),
            coll(full)
        );
        assert!(uniad_coll(row(name)) > uniad_coll(full), "{name}");
    }
    // the retrieved experiences bring the plans closer to the ground truth
    assert!(row("no_experience").metrics.stp3.l2[3] > full.metrics.stp3.l2[3]);
    // self-reflection changes plans (against the predicted occupancy; whether that
    // means fewer ground-truth collisions depends on the bag, so no direction here)
    assert_ne!(
        row("no_self_reflection").metrics.stp3.l2,
        full.metrics.stp3.l2
    );
    // the embedded reasoner reads neither the commonsense text nor its own driving plan
    // back, so those two switches change nothing it scores
    for name in ["no_commonsense", "no_task_plan"] {
        assert_eq!(row(name).metrics, full.metrics, "{name}");
    }

    // deterministic: the report again, byte for byte
    let again = study(&setup, &val).unwrap();
    assert_eq!(
        serde_json::to_string(&again).unwrap(),
        serde_json::to_string(&report).unwrap()
    );
}
