//! One whole frame of the embedded reasoner in-process: tool calls through the tool
//! library, a memory query on an in-process store (commonsense rules and stage-one top-3
//! over experiences made from the sample bag), chain of thought, task and motion plan,
//! self-reflection. The busiest keyframe of `bags/val` (most objects) and a plain one.
//!
//! `cargo bench -p agent_driver_replay --bench frame`; the figure goes in docs/planner.md.

// criterion_group! defines an undocumented `pub fn` (the workspace warns on missing docs)
#![allow(missing_docs)]

use std::hint::black_box;
use std::path::Path;

use agent_driver_memory::{Commonsense, ExperienceStore, Memory, MemoryConfig, OpenOptions};
use agent_driver_planner::access::{LocalMemory, LocalTools};
use agent_driver_planner::chain::{
    plan_frame, ChainConfig, EmbeddedReasoner, FrameInputs, Services,
};
use agent_driver_tools::{ToolParams, ToolRegistry};
use criterion::{criterion_group, criterion_main, Criterion};

fn bench(c: &mut Criterion) {
    let bag = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../bags/val");
    let keyframes = agent_driver_replay::read_bag(&bag).expect("read bags/val");
    let records =
        agent_driver_replay::experience_records(&bag, &keyframes, &mut Default::default());
    let frames = keyframes.frames;
    // an experience store from the bag's own keyframes (the memory builder's recipe)
    let dir = tempfile::tempdir().unwrap();
    let store = ExperienceStore::open(
        &dir.path().join("m.sqlite"),
        OpenOptions {
            create_if_missing: true,
            ..OpenOptions::default()
        },
    )
    .unwrap();
    store.insert_many(&records).unwrap();
    let rules = Commonsense::load_dir(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../params/commonsense"),
    )
    .unwrap();
    let memory = Memory::new(
        rules,
        store,
        None,
        MemoryConfig {
            rerank_enabled: false,
            ..MemoryConfig::default()
        },
    )
    .unwrap();
    let registry = ToolRegistry::new(ToolParams::default());
    let cfg = ChainConfig::default();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .build()
        .unwrap();
    let busiest = frames
        .iter()
        .max_by_key(|f| f.frame.objects.as_ref().map_or(0, Vec::len))
        .unwrap();
    let plain = &frames[frames.len() / 2];
    let mut g = c.benchmark_group("planner_frame");
    for (name, f) in [("busiest", busiest), ("middle", plain)] {
        let local = LocalTools {
            registry: &registry,
            frame: &f.frame,
        };
        let mem = LocalMemory(&memory);
        let services = Services {
            tools: &local,
            tools_fallback: None,
            memory: &mem,
            memory_fallback: None,
        };
        let inputs = FrameInputs {
            stamp: &f.stamp,
            ego: &f.ego,
            frame: &f.frame,
            missing: &[],
        };
        g.bench_function(name, |b| {
            b.iter(|| {
                black_box(rt.block_on(plan_frame(&inputs, &services, &EmbeddedReasoner, &cfg)))
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
