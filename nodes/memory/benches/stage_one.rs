//! Stage-one search and store loading on synthetic records.
//!
//! `cargo bench -p agent_driver_memory --bench stage_one`; figures go in docs/memory.md.

use std::hint::black_box;
use std::time::Duration;

use agent_driver_memory::{
    build_store, BuildOptions, ExperienceKey, ExperienceRecord, ExperienceStore, KeyIndex,
    OpenOptions, SearchConfig, Waypoint,
};
use criterion::{criterion_group, criterion_main, BatchSize, Criterion};

/// xorshift64*: deterministic and dependency-free.
struct Rng(u64);

impl Rng {
    fn next_f64(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }
}

fn key(rng: &mut Rng) -> ExperienceKey {
    let v = rng.range(0.0, 14.0);
    let ego = vec![
        rng.range(-0.2, 0.2),
        v * 0.5,
        rng.range(-0.3, 0.3),
        rng.range(-0.5, 0.5),
        rng.range(-2.0, 2.0),
        rng.range(-0.5, 0.5),
        rng.range(-1.0, 1.0),
        v * 0.5,
        rng.range(-0.05, 0.05),
    ];
    let mut goal = vec![0.0; 3];
    goal[(rng.next_f64() * 3.0) as usize % 3] = 1.0;
    let mut history = Vec::with_capacity(10);
    for i in (1..=4).rev() {
        history.push(rng.range(-0.3, 0.3));
        history.push(-(i as f64) * 0.5 * v);
    }
    history.extend([0.0, 0.0]);
    ExperienceKey { ego, goal, history }
}

fn record(rng: &mut Rng, i: usize) -> ExperienceRecord {
    ExperienceRecord {
        key: key(rng),
        // About the size of an ego + perception summary as the planner sees it.
        description: format!(
            "Ego States:\n - Velocity (vx,vy): ({:.2},{:.2})\n - Heading Angular Velocity: {:.2}\n \
             Perception: {} objects nearby; leading vehicle {:.1} m ahead in the ego lane. {}",
            rng.range(-0.2, 0.2),
            rng.range(0.0, 7.0),
            rng.range(-0.3, 0.3),
            i % 17,
            rng.range(5.0, 40.0),
            "Object summary text. ".repeat(20)
        ),
        driving_plan: "MOVE FORWARD WITH A CONSTANT SPEED".into(),
        trajectory: (1..=6)
            .map(|t| Waypoint {
                x: rng.range(-0.5, 0.5),
                y: t as f64 * 2.0,
                z: 0.0,
            })
            .collect(),
        source_bag: "synthetic.mcap".into(),
        source_stamp_ns: i as i64 * 500_000_000,
    }
}

fn index(n: usize) -> KeyIndex {
    let mut rng = Rng(20240322);
    let mut ix = KeyIndex::new(10);
    ix.reserve(n);
    for i in 0..n {
        ix.push(i as i64, &key(&mut rng)).unwrap();
    }
    ix
}

fn stage_one(c: &mut Criterion) {
    let mut group = c.benchmark_group("stage_one_top3");
    let mut qrng = Rng(7);
    let queries: Vec<ExperienceKey> = (0..64).map(|_| key(&mut qrng)).collect();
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
    let mut rng = Rng(20240322);
    let records: Vec<ExperienceRecord> = (0..25_000).map(|i| record(&mut rng, i)).collect();
    build_store(records, &path, BuildOptions::default()).unwrap();
    let store = ExperienceStore::open(&path, OpenOptions::default()).unwrap();
    let q = key(&mut Rng(7));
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
