//! The metric on hand-made frames; every expected value is worked out in the comments.
//!
//! Reference arithmetic used below (docs/eval.md): the ego box covers reference rows
//! 97..=104 (forward centres -1.25 .. 2.25 m) and columns 98..=101 (lateral centres
//! -0.75 .. 0.75 m) with the ego at the origin; a waypoint shifts them by
//! int(waypoint / 0.5 + index), clipped into [0, 199].

mod common;

use agent_driver_eval::geometry::{box_collisions, Convention, STEPS};
use agent_driver_eval::metric::{aggregate, score_frame, FrameStatus};
use agent_driver_eval::scenario::{Plan, PlanSet};
use agent_driver_eval::{
    merge_shards, score_baseline, score_plans, Baseline, EvalError, Report, RunResult,
};
use common::*;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-12
}

fn assert_row(got: [f64; 4], want: [f64; 4]) {
    assert!(
        got.iter().zip(want).all(|(g, w)| close(*g, w)),
        "got {got:?}, want {want:?}"
    );
}

/// Two frames, GT straight ahead at 10 m/s (x = 5, 10, .. 30 m).
/// Frame A: plan 3 m to the left of GT  -> L2 = 3 at every step.
///   step 1 (1.0 s, plan at (10, 3)): box rows 20+97..20+104 = 117..124 (x 8.75..12.25),
///   cols 6+98..6+101 = 104..107 (y 2.25..3.75); a vehicle at (10.25, 3.25) -> collision in
///   both conventions; the GT box (y -0.75..0.75) misses it.
///   step 3 (2.0 s, plan at (20, 3)): a pedestrian at (20.25, 3.25) -> ST-P3 only.
/// Frame B: plan = GT + (t+1, 0), i.e. at x = 6, 12, .. 36 -> L2 = 1, 2, .. 6.
///   step 2 (1.5 s, plan at (18, 0), GT at (15, 0)): vehicle at (18.25, 0.25) -> counted;
///   the GT box covers x 13.75..17.25 and misses it.
///   step 5 (3.0 s, plan at (36, 0), GT at (30, 0)): vehicles at (36.25, 0.25) (under the
///   plan) and (30.25, 0.25) (under the GT box) -> excluded: the GT itself collides.
fn two_frames() -> Vec<agent_driver_eval::FrameResult> {
    let mut a = straight_gt(10.0);
    put(&mut a.vehicles[1], 10.25, 3.25);
    put(&mut a.pedestrians[3], 20.25, 3.25);
    let plan_a = shifted(&a.future, |_| [0.0, 3.0]);

    let mut b = straight_gt(10.0);
    put(&mut b.vehicles[2], 18.25, 0.25);
    put(&mut b.vehicles[5], 36.25, 0.25);
    put(&mut b.vehicles[5], 30.25, 0.25);
    let plan_b = shifted(&b.future, |t| [(t + 1) as f64, 0.0]);

    let frames = [keyframe(1, "s", 0, 10.0, a), keyframe(2, "s", 1, 10.0, b)];
    let mut set = PlanSet::default();
    for (f, w) in frames.iter().zip([plan_a, plan_b]) {
        set.plans.insert(
            f.stamp_ns,
            Plan {
                waypoints: w.to_vec(),
                before_reflection: w.to_vec(),
                source: "embedded".into(),
                ..Plan::default()
            },
        );
    }
    score_plans(&frames, "run", &set, false).unwrap().frames
}

#[test]
fn l2_and_collision_in_both_conventions_by_hand() {
    let frames = two_frames();
    assert_eq!(frames[0].l2, [3.0; 6]);
    assert_eq!(frames[1].l2, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    // exclusion: frame B's plan collides at 3.0 s but so does its GT -> not counted
    assert!(frames[1].stp3.plan[5] && frames[1].stp3.ground_truth[5]);
    assert!(!frames[1].stp3.counted()[5] && !frames[1].uniad.counted()[5]);
    // the pedestrian is ST-P3 only
    assert!(frames[0].stp3.counted()[3] && !frames[0].uniad.plan[3]);

    let m = aggregate(&frames).unwrap();
    assert_eq!(m.frames, 2);
    // per-step mean L2: (3 + 1)/2, (3 + 2)/2, .. = 2, 2.5, 3, 3.5, 4, 4.5
    // ST-P3: 1 s = mean(2, 2.5) = 2.25; 2 s = mean(2..3.5) = 2.75; 3 s = mean(all) = 3.25;
    //        avg = 2.75.  UniAD: steps 1, 3, 5 = 2.5, 3.5, 4.5; avg = 3.5
    assert_row(m.stp3.l2, [2.25, 2.75, 3.25, 2.75]);
    assert_row(m.uniad.l2, [2.5, 3.5, 4.5, 3.5]);
    // ST-P3 counts per step: [0, 1 (A veh), 1 (B), 1 (A ped), 0, 0 (excluded)] / 2 frames
    //   -> rates 0, .5, .5, .5, 0, 0: 1 s = .25, 2 s = 1.5/4 = .375, 3 s = 1.5/6 = .25,
    //   avg = .875/3 -> percent 25, 37.5, 25, 29.1666..
    assert_eq!(m.stp3.collisions_per_step, [0, 1, 1, 1, 0, 0]);
    assert_row(m.stp3.collision_percent, [25.0, 37.5, 25.0, 87.5 / 3.0]);
    // UniAD counts: [0, 1, 1, 0, 0, 0] -> at steps 1, 3, 5: .5, 0, 0 -> 50, 0, 0, avg 16.66..
    assert_eq!(m.uniad.collisions_per_step, [0, 1, 1, 0, 0, 0]);
    assert_row(m.uniad.collision_percent, [50.0, 0.0, 0.0, 50.0 / 3.0]);
}

#[test]
fn boxes_off_the_grid_are_clipped_onto_the_border() {
    // GT parked at the origin; its box covers x -1.25..2.25, y -0.75..0.75.
    let mut gt = straight_gt(0.0);
    // step 0: plan 60 m ahead -> forward indices int(120 + 97..104) all clip to 199
    //   (x centre 49.75), lateral 98..101 unchanged -> a vehicle in our column 199,
    //   y 0.25 is hit.
    put(&mut gt.vehicles[0], 49.75, 0.25);
    // step 1: plan at (60, -70) -> forward 199; lateral: ST-P3 int(-140 + 98..101) -> 0,
    //   centre y = -49.75; UniAD int(140 + 98..101) -> 199, right centre 49.75, y = -49.75:
    //   both land on our corner cell (row 0, col 199).
    put(&mut gt.vehicles[1], 49.75, -49.75);
    // step 2: same plan; an obstacle in the opposite corner (y = +49.75) is not hit.
    put(&mut gt.vehicles[2], 49.75, 49.75);
    // step 3: plan 60 m behind -> forward index clips to 0 (x -49.75).
    put(&mut gt.vehicles[3], -49.75, 0.25);
    let plan = [
        [60.0, 0.0],
        [60.0, -70.0],
        [60.0, -70.0],
        [-60.0, 0.0],
        [0.0, 0.0],
        [0.0, 0.0],
    ];
    for c in Convention::ALL {
        assert_eq!(
            box_collisions(&plan, &gt, c),
            [true, true, false, true, false, false],
            "{c:?}"
        );
    }
    // what the GT's own box sees: nothing (all obstacles are far away)
    assert_eq!(
        box_collisions(&gt.future, &gt, Convention::Stp3),
        [false; STEPS]
    );
}

#[test]
fn lateral_truncation_follows_each_conventions_sign() {
    // Plan at (10, 0.3); GT far to the right so it never collides.
    // ST-P3: int(0.6 + 98..101) = 98..101 -> y centres -0.75 .. 0.75
    // UniAD: int(-0.6 + 98..101) = 97..100 -> right centres -1.25 .. 0.25 -> y -0.25 .. 1.25
    // So an obstacle at y = -0.75 is ST-P3 only and one at y = 1.25 UniAD only, though the
    // true box spans y -0.625 .. 1.225 and touches neither: the reference's own rounding.
    let mut gt = straight_gt(10.0);
    gt.future = std::array::from_fn(|t| [5.0 * (t + 1) as f64, -20.0]);
    put(&mut gt.vehicles[0], 10.25, -0.75);
    put(&mut gt.vehicles[1], 10.25, 1.25);
    let plan = [[10.0, 0.3]; 6];
    assert_eq!(
        box_collisions(&plan, &gt, Convention::Stp3),
        [true, false, false, false, false, false]
    );
    assert_eq!(
        box_collisions(&plan, &gt, Convention::Uniad),
        [false, true, false, false, false, false]
    );
    // forward: the box reaches x centre 12.25 (row 20 + 104 = 124) but not 12.75
    let mut g2 = straight_gt(10.0);
    g2.future = gt.future;
    put(&mut g2.vehicles[0], 12.25, 0.25);
    put(&mut g2.vehicles[1], 12.75, 0.25);
    assert_eq!(
        box_collisions(&plan, &g2, Convention::Stp3)[..2],
        [true, false]
    );
}

#[test]
fn the_expert_scores_zero_and_zero() {
    let mut gt = straight_gt(8.0);
    put(&mut gt.vehicles[2], 12.25, 0.25); // under the GT box at 1.5 s: excluded
    put(&mut gt.pedestrians[4], 20.25, 3.25);
    let frames = vec![
        keyframe(5, "s", 0, 8.0, gt.clone()),
        keyframe(6, "s", 1, 8.0, gt),
    ];
    let run = score_baseline(&frames, Baseline::Expert).unwrap();
    let m = aggregate(&run.frames).unwrap();
    assert!(run.frames[0].stp3.ground_truth[2]);
    for c in Convention::ALL {
        assert_eq!(m.of(c).l2, [0.0; 4]);
        assert_eq!(m.of(c).collision_percent, [0.0; 4]);
    }
    // constant velocity at 8 m/s is the GT here: 0 L2 too
    let cv = aggregate(
        &score_baseline(&frames, Baseline::ConstantVelocity)
            .unwrap()
            .frames,
    )
    .unwrap();
    assert_eq!(cv.stp3.l2, [0.0; 4]);
}

#[test]
fn missing_and_invalid_plans() {
    // 3 frames at 10 m/s; plan for frame 1 only (exact GT), frame 2 has 5 waypoints.
    let frames: Vec<_> = (0..3)
        .map(|i| keyframe(i, "s", i as u32, 4.0, straight_gt(10.0)))
        .collect();
    let mut set = PlanSet::default();
    let gt = frames[0].gt.future.to_vec();
    set.plans.insert(
        1,
        Plan {
            waypoints: gt.clone(),
            before_reflection: gt.clone(),
            source: "llm".into(),
            ..Plan::default()
        },
    );
    set.plans.insert(
        2,
        Plan {
            waypoints: gt[..5].to_vec(),
            before_reflection: vec![],
            source: "llm".into(),
            ..Plan::default()
        },
    );
    set.plans.insert(
        99,
        Plan {
            waypoints: gt.clone(),
            before_reflection: vec![],
            source: "llm".into(),
            ..Plan::default()
        },
    );
    match score_plans(&frames, "run", &set, false) {
        Err(EvalError::MissingPlans {
            count,
            frames,
            first_ns,
            ..
        }) => {
            assert_eq!((count, frames, first_ns), (2, 3, 0));
        }
        other => panic!("expected MissingPlans, got {other:?}"),
    }
    let run = score_plans(&frames, "run", &set, true).unwrap();
    assert_eq!(run.unmatched_plans, 1);
    let status: Vec<_> = run.frames.iter().map(|f| f.status).collect();
    assert_eq!(
        status,
        [
            FrameStatus::Missing,
            FrameStatus::Planned,
            FrameStatus::Invalid
        ]
    );
    // the fallback is constant velocity from the twist (4 m/s): x = 2, 4, .. 12
    assert_eq!(run.frames[0].waypoints[5], [12.0, 0.0]);
    // L2 of the fallback: GT at 5k, CV at 2k -> 3k (k = 1..6) -> 3, 6, .. 18
    assert_eq!(run.frames[0].l2, [3.0, 6.0, 9.0, 12.0, 15.0, 18.0]);
    let m = aggregate(&run.frames).unwrap();
    assert_eq!((m.missing, m.invalid), (1, 1));
    // per-step mean L2 over 3 frames (two fallbacks, one exact): 2, 4, .. 12
    // UniAD: 4, 8, 12, avg 8
    assert_row(m.uniad.l2, [4.0, 8.0, 12.0, 8.0]);
}

fn synthetic_frames(n: usize) -> Vec<agent_driver_eval::scenario::KeyFrame> {
    let mut rng = Lcg(7);
    (0..n)
        .map(|i| {
            let v = 2.0 + 10.0 * rng.next();
            let mut gt = straight_gt(v);
            for t in 0..STEPS {
                for _ in 0..40 {
                    let (x, y) = (-20.0 + 60.0 * rng.next(), -8.0 + 16.0 * rng.next());
                    put(&mut gt.vehicles[t], x, y);
                    if rng.next() < 0.3 {
                        put(&mut gt.pedestrians[t], y * 2.0, x / 2.0);
                    }
                }
            }
            let vx = v * (0.7 + 0.6 * rng.next());
            keyframe(
                1_000 + i as i64 * 500,
                &format!("scene-{}", i / 7),
                (i % 7) as u32,
                vx,
                gt,
            )
        })
        .collect()
}

#[test]
fn merged_shards_give_exactly_the_single_run_table() {
    let frames = synthetic_frames(40);
    let runs = |fs: &[agent_driver_eval::scenario::KeyFrame]| -> Vec<RunResult> {
        Baseline::ALL
            .iter()
            .map(|&b| score_baseline(fs, b).unwrap())
            .collect()
    };
    let single = Report::from_runs("bag".into(), frames.len(), vec![], runs(&frames)).unwrap();
    // sanity: the synthetic frames do produce collisions, so the test can fail
    assert!(single.runs[0].metrics.stp3.collision_percent[3] > 0.0);

    // three shards: interleaved frames, given in reverse order, one shard frames reversed
    let mut shards: Vec<Vec<agent_driver_eval::scenario::KeyFrame>> = vec![vec![]; 3];
    for (i, f) in frames.iter().enumerate() {
        shards[(i * 7 + 3) % 3].push(f.clone());
    }
    shards[1].reverse();
    let mut per_shard: Vec<Vec<RunResult>> = shards.iter().map(|s| runs(s)).collect();
    per_shard.reverse();
    let merged = merge_shards(per_shard).unwrap();
    let report = Report::from_runs("bag".into(), frames.len(), vec![], merged).unwrap();
    assert_eq!(report, single);
    assert_eq!(report.table(), single.table());
    assert_eq!(report.to_json().unwrap(), single.to_json().unwrap());

    // a keyframe in two shards is refused
    let dup = vec![runs(&frames[..3]), runs(&frames[2..5])];
    assert!(matches!(merge_shards(dup), Err(EvalError::Shards(_))));
}

#[test]
fn score_frame_l2_is_frame_invariant_euclidean() {
    let gt = straight_gt(10.0);
    let plan = shifted(&gt.future, |_| [3.0, -4.0]);
    let (l2, _, _) = score_frame(&plan, &gt);
    assert_eq!(l2, [5.0; 6]);
}
