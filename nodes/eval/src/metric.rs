//! Per-frame scores and their aggregation into the two published conventions.
//!
//! Per frame and step t: L2[t] = Euclidean distance between plan and ground truth (the
//! bags' futures are complete, so the reference's mask is all ones); the plan's ego box
//! collides at t when it covers occupied ground truth of step t, and it is *counted* only
//! when the ground-truth trajectory's own box does not collide at t (the reference's
//! exclusion rule). Rates are counts divided by the number of frames.
//!
//! ST-P3 reports at k s the mean over steps `0..2k`; UniAD the value at step `2k - 1`;
//! "avg" is the mean of the 1 s, 2 s and 3 s values in both.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::geometry::{box_collisions, Convention, GroundTruth, Waypoints, STEPS};
use crate::EvalError;

/// Collision flags of one frame under one convention.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct CollisionFlags {
    /// The plan's ego box covers occupied ground truth, per step.
    pub plan: [bool; STEPS],
    /// The ground-truth trajectory's own box does, per step (those steps are excluded).
    pub ground_truth: [bool; STEPS],
}

impl CollisionFlags {
    /// The steps that count: plan collides and ground truth does not.
    pub fn counted(&self) -> [bool; STEPS] {
        std::array::from_fn(|t| self.plan[t] && !self.ground_truth[t])
    }

    /// Whether any step counts.
    pub fn any_counted(&self) -> bool {
        self.counted().iter().any(|&c| c)
    }
}

/// How a frame's plan came about.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameStatus {
    /// The run's own plan was scored.
    Planned,
    /// No plan for this keyframe: scored as the constant-velocity plan (`--allow-missing`).
    Missing,
    /// A plan with the wrong waypoint count or non-finite values: scored like a missing one.
    Invalid,
}

/// Everything scored for one keyframe of one run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrameResult {
    /// Keyframe stamp (ns since the epoch).
    pub stamp_ns: i64,
    /// Scene of the keyframe.
    pub scene_token: String,
    /// Index of the keyframe within its scene.
    pub frame_index: u32,
    /// L2 error (m) per step.
    pub l2: [f64; STEPS],
    /// ST-P3 collision flags (vehicles and pedestrians).
    pub stp3: CollisionFlags,
    /// UniAD collision flags (vehicles only).
    pub uniad: CollisionFlags,
    /// Whether the run's own plan was scored.
    pub status: FrameStatus,
    /// `PlanResult.source` of the plan (empty for baselines and fallbacks).
    pub source: String,
    /// The waypoints that were scored (`base_link`).
    pub waypoints: Waypoints,
}

impl FrameResult {
    /// The flags of one convention.
    pub fn flags(&self, convention: Convention) -> &CollisionFlags {
        match convention {
            Convention::Stp3 => &self.stp3,
            Convention::Uniad => &self.uniad,
        }
    }
}

/// Scores one plan against one keyframe's ground truth.
pub fn score_frame(
    plan: &Waypoints,
    gt: &GroundTruth,
) -> ([f64; STEPS], CollisionFlags, CollisionFlags) {
    let l2 = std::array::from_fn(|t| {
        let dx = plan[t][0] - gt.future[t][0];
        let dy = plan[t][1] - gt.future[t][1];
        (dx * dx + dy * dy).sqrt()
    });
    let flags = |c| CollisionFlags {
        plan: box_collisions(plan, gt, c),
        ground_truth: box_collisions(&gt.future, gt, c),
    };
    (l2, flags(Convention::Stp3), flags(Convention::Uniad))
}

/// One convention's table row: 1 s, 2 s, 3 s and their mean.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HorizonValues {
    /// L2 (m) at 1 s, 2 s, 3 s, avg.
    pub l2: [f64; 4],
    /// Collision rate (percent) at 1 s, 2 s, 3 s, avg.
    pub collision_percent: [f64; 4],
    /// Per step: mean L2 over frames (m).
    pub l2_per_step: [f64; STEPS],
    /// Per step: frames whose collision counts.
    pub collisions_per_step: [u64; STEPS],
}

/// The metrics of one run over all its frames.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Metrics {
    /// Frames scored (the divisor).
    pub frames: usize,
    /// Frames without a plan (scored as constant velocity).
    pub missing: usize,
    /// Frames with an unusable plan (scored as constant velocity).
    pub invalid: usize,
    /// ST-P3 convention.
    pub stp3: HorizonValues,
    /// UniAD convention.
    pub uniad: HorizonValues,
}

impl Metrics {
    /// One convention's values.
    pub fn of(&self, convention: Convention) -> &HorizonValues {
        match convention {
            Convention::Stp3 => &self.stp3,
            Convention::Uniad => &self.uniad,
        }
    }
}

/// Aggregates per-frame results. Frames are summed in stamp order, so the result does not
/// depend on the order they come in (shards merge to exactly the single-run numbers).
pub fn aggregate(frames: &[FrameResult]) -> Result<Metrics, EvalError> {
    if frames.is_empty() {
        return Err(EvalError::NoFrames);
    }
    let mut order: Vec<&FrameResult> = frames.iter().collect();
    order.sort_by(|a, b| (a.stamp_ns, &a.scene_token).cmp(&(b.stamp_ns, &b.scene_token)));
    let n = order.len() as f64;
    let mut l2_sum = [0.0f64; STEPS];
    for f in &order {
        for (s, v) in l2_sum.iter_mut().zip(f.l2) {
            *s += v;
        }
    }
    let l2_per_step = l2_sum.map(|s| s / n);
    let values = |c: Convention| {
        let mut counts = [0u64; STEPS];
        for f in &order {
            for (k, hit) in counts.iter_mut().zip(f.flags(c).counted()) {
                *k += u64::from(hit);
            }
        }
        let rate = counts.map(|k| k as f64 / n);
        HorizonValues {
            l2: horizons(c, &l2_per_step),
            collision_percent: horizons(c, &rate).map(|r| r * 100.0),
            l2_per_step,
            collisions_per_step: counts,
        }
    };
    Ok(Metrics {
        frames: order.len(),
        missing: count_status(&order, FrameStatus::Missing),
        invalid: count_status(&order, FrameStatus::Invalid),
        stp3: values(Convention::Stp3),
        uniad: values(Convention::Uniad),
    })
}

fn count_status(frames: &[&FrameResult], status: FrameStatus) -> usize {
    frames.iter().filter(|f| f.status == status).count()
}

/// 1 s, 2 s, 3 s and avg of per-step values under a convention.
pub fn horizons(convention: Convention, per_step: &[f64; STEPS]) -> [f64; 4] {
    let at = |k: usize| match convention {
        Convention::Stp3 => per_step[..2 * k].iter().sum::<f64>() / (2 * k) as f64,
        Convention::Uniad => per_step[2 * k - 1],
    };
    let (a, b, c) = (at(1), at(2), at(3));
    [a, b, c, (a + b + c) / 3.0]
}

/// What a table row comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RunKind {
    /// Plans recorded from a planner run.
    Planner,
    /// A baseline computed by `eval` from the scenario bag.
    Baseline,
}

/// The per-frame results of one run (one table row), possibly only a shard of its frames.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunResult {
    /// Row name.
    pub name: String,
    /// Planner run or baseline.
    pub kind: RunKind,
    /// Plans whose stamp matched no keyframe.
    pub unmatched_plans: usize,
    /// Keyframes that had more than one plan (the last one was scored).
    pub duplicate_plans: usize,
    /// One entry per keyframe.
    pub frames: Vec<FrameResult>,
}

/// Merges per-frame results of several shards (each a list of runs over a subset of the
/// keyframes) into one list of runs, in the order the runs first appear, frames sorted by
/// stamp. A keyframe scored twice for the same run, or a run whose kind differs between
/// shards, is an error.
pub fn merge_shards(shards: Vec<Vec<RunResult>>) -> Result<Vec<RunResult>, EvalError> {
    let mut order: Vec<String> = Vec::new();
    let mut merged: BTreeMap<String, RunResult> = BTreeMap::new();
    for shard in shards {
        for run in shard {
            match merged.get_mut(&run.name) {
                None => {
                    order.push(run.name.clone());
                    merged.insert(run.name.clone(), run);
                }
                Some(into) => {
                    if into.kind != run.kind {
                        return Err(EvalError::Shards(format!(
                            "run {} is a {:?} in one shard and a {:?} in another",
                            run.name, into.kind, run.kind
                        )));
                    }
                    into.unmatched_plans += run.unmatched_plans;
                    into.duplicate_plans += run.duplicate_plans;
                    into.frames.extend(run.frames);
                }
            }
        }
    }
    let mut out = Vec::with_capacity(order.len());
    for name in order {
        let mut run = merged.remove(&name).expect("every name was inserted");
        run.frames
            .sort_by(|a, b| (a.stamp_ns, &a.scene_token).cmp(&(b.stamp_ns, &b.scene_token)));
        if let Some(w) = run
            .frames
            .windows(2)
            .find(|w| (w[0].stamp_ns, &w[0].scene_token) == (w[1].stamp_ns, &w[1].scene_token))
        {
            return Err(EvalError::Shards(format!(
                "run {name}: keyframe {} of scene {} is in more than one shard",
                w[0].stamp_ns, w[0].scene_token
            )));
        }
        out.push(run);
    }
    Ok(out)
}
