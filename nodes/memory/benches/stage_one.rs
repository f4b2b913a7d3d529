//! Stage-one search and store loading on synthetic records.
//!
//! `cargo bench -p agent_driver_memory --bench stage_one`; figures go in docs/memory.md.

// criterion_group! defines an undocumented `pub fn` (the workspace warns on missing docs)
#![allow(missing_docs)]

use std::hint::black_box;
use std::time::Duration;

use agent_driver_memory::synthetic::{synthetic_key, synthetic_record, SyntheticRng};
use agent_driver_memory::{
    build_store, BuildOptions, ExperienceKey, ExperienceRecord, ExperienceStore, KeyIndex,
    OpenOptions, SearchConfig,
};
use criterion::{criterion_group, criterion_main, BatchSize, Criterion};

fn index(n: usize) -> KeyIndex {
    let mut rng = SyntheticRng(20240322);
    let mut ix = KeyIndex::new(10);
    ix.reserve(n);
    for i in 0..n {
        ix.push(i as i64, &synthetic_key(&mut rng)).unwrap();
    }
    ix
}

fn stage_one(c: &mut Criterion) {
    let mut group = c.benchmark_group("stage_one_top3");
    let mut qrng = SyntheticRng(7);
    let queries: Vec<ExperienceKey> = (0..64).map(|_| synthetic_key(&mut qrng)).collect();
    for (name, n) in [("1k", 1_000), ("25k", 25_000), ("1m", 1_000_000)] {
        let ix = index(n);
        for (label, cfg) in [
            ("raw", SearchConfig::default()),
            (
                "standardized",
                SearchConfig {
                    standardize: true,
                    ..SearchConfig::default()
                },
            ),
        ] {
            let mut qi = 0;
            group.bench_function(format!("{name}/{label}"), |b| {
                b.iter(|| {
                    qi = (qi + 1) % queries.len();
                    black_box(ix.top_k(&queries[qi], 3, &cfg).unwrap())
                })
            });
        }
    }
    group.finish();
}

fn load(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bench.sqlite");
    let mut rng = SyntheticRng(20240322);
    let records: Vec<ExperienceRecord> =
        (0..25_000).map(|i| synthetic_record(&mut rng, i)).collect();
    build_store(records, &path, BuildOptions::default()).unwrap();
    let store = ExperienceStore::open(&path, OpenOptions::default()).unwrap();
    let q = synthetic_key(&mut SyntheticRng(7));
    c.bench_function("store_search_top3_25k_with_payloads", |b| {
        b.iter(|| black_box(store.search(&q, 3, &SearchConfig::default()).unwrap()))
    });
    drop(store);
    let mut group = c.benchmark_group("load");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(10));
    group.bench_function("open_25k", |b| {
        b.iter_batched(
            || (),
            |_| black_box(ExperienceStore::open(&path, OpenOptions::default()).unwrap()),
            BatchSize::PerIteration,
        )
    });
    group.finish();
}

criterion_group!(benches, stage_one, load);
criterion_main!(benches);
