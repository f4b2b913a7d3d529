//! The full system on a bag with parts of its configuration overridden, for tuning the
//! safety layer against the ground truth: prints ST-P3 / UniAD L2 and collision averages,
//! the safety cascade's outcome counts, and the keyframes whose plan collides with the
//! ground truth (with the candidate that went out).
//!
//! ```text
//! EMBEDDED_JSON='{"idm_max_decel": 9.0}' REFLECTION_JSON='{"cost": "reference"}' \
//! LIMITS_JSON='{"max_accel": 12.0}' cargo run -p agent_driver_replay --example val_variants -- \
//!     bags/val bags/train [bags/train_extra]
//! ```
//!
//! With `NAIVE=1` the proposals are an LLM's naive plan (straight ahead at the current
//! speed, the embedded reasoner's perception), and the ground-truth collisions of the
//! published plans on the keyframes where the proposal was flagged (the perception saw the
//! obstacle) are compared with the embedded reasoner's on the same keyframes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use agent_driver_eval::scenario::load_scenario;
use agent_driver_eval::{aggregate, score_plans};
use agent_driver_planner::chain::{ChainConfig, FrameOutcome, ProposalRequest};
use agent_driver_replay::ablate::{plan_keyframes, plan_one_with, plan_set, runtime, setup};
use agent_driver_replay::proposing::ProposingReasoner;
use agent_driver_replay::read_bag;
use agent_driver_tools::frame::Vec2;
use anyhow::{bail, Context, Result};

/// `base` with the fields of the JSON object in environment variable `var` replaced.
fn overridden<T: serde::Serialize + serde::de::DeserializeOwned>(base: &T, var: &str) -> Result<T> {
    let Ok(text) = std::env::var(var) else {
        return Ok(serde_json::from_value(serde_json::to_value(base)?)?);
    };
    let mut v = serde_json::to_value(base)?;
    let patch: serde_json::Value = serde_json::from_str(&text).with_context(|| var.to_string())?;
    for (k, x) in patch.as_object().context("an object")? {
        v[k] = x.clone();
    }
    serde_json::from_value(v).with_context(|| var.to_string())
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        bail!("usage: val_variants BAG TRAIN_BAG...");
    }
    let bag = Path::new(&args[0]);
    let train: Vec<PathBuf> = args[1..].iter().map(PathBuf::from).collect();
    let mut cfg = ChainConfig::default();
    cfg.embedded = overridden(&cfg.embedded, "EMBEDDED_JSON")?;
    cfg.reflection = overridden(&cfg.reflection, "REFLECTION_JSON")?;
    cfg.limits = overridden(&cfg.limits, "LIMITS_JSON")?;
    if std::env::var("NO_EXPERIENCE").is_ok() {
        cfg.switches.experience = false;
    }
    let setup = setup(&train, Path::new("params/commonsense"))?;
    let keyframes = read_bag(bag)?;
    let scenario = load_scenario(bag)?;
    let embedded = plan_keyframes(&keyframes.frames, &setup, &cfg)?;
    let outcomes: Vec<FrameOutcome> = if std::env::var("NAIVE").is_ok() {
        let rt = runtime()?;
        // straight ahead at the ego's speed, whatever is in the way
        let naive = ProposingReasoner(|r: &ProposalRequest<'_>| {
            let v = r.ego.speed();
            std::array::from_fn(|i| Vec2::new(v * 0.5 * (i + 1) as f64, 0.0))
        });
        keyframes
            .frames
            .iter()
            .map(|f| plan_one_with(&rt, f, &setup, &cfg, &naive))
            .collect()
    } else {
        embedded.clone()
    };
    let plans = plan_set(&keyframes.frames, &outcomes);
    let run = score_plans(&scenario.frames, "full", &plans, true)?;
    let m = aggregate(&run.frames)?;
    println!(
        "ST-P3 L2 avg {:.3} coll avg {:.3} %  UniAD L2 avg {:.3} coll avg {:.3} %",
        m.stp3.l2[3], m.stp3.collision_percent[3], m.uniad.l2[3], m.uniad.collision_percent[3]
    );
    let embedded_run = score_plans(
        &scenario.frames,
        "embedded",
        &plan_set(&keyframes.frames, &embedded),
        true,
    )?;
    let gt: BTreeMap<i64, bool> = embedded_run
        .frames
        .iter()
        .map(|f| (f.stamp_ns, f.stp3.plan.iter().any(|c| *c)))
        .collect();
    let (mut seen, mut ours, mut theirs) = (0, 0, 0);
    for (f, o) in run.frames.iter().zip(&outcomes) {
        if o.collided_before {
            seen += 1;
            ours += usize::from(f.stp3.plan.iter().any(|c| *c));
            theirs += usize::from(gt.get(&f.stamp_ns).copied().unwrap_or(false));
        }
    }
    println!("flagged proposals {seen}: ground-truth collisions {ours} (published) vs {theirs} (embedded reasoner)");
    // TRACE=<stamp_ns>: the whole trace of one keyframe
    if let Ok(stamp) = std::env::var("TRACE") {
        for (f, o) in keyframes.frames.iter().zip(&outcomes) {
            if f.stamp_ns.to_string() == stamp {
                for step in o.steps() {
                    println!("[{:?} {:?}] {}", step.stage, step.role, step.text);
                }
            }
        }
    }
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    for o in &outcomes {
        *counts
            .entry(format!("{:?}/{}", o.safety, o.candidate.as_str()))
            .or_default() += 1;
    }
    println!("cascade: {counts:?}");
    let by_stamp: BTreeMap<i64, usize> = keyframes
        .frames
        .iter()
        .enumerate()
        .map(|(i, f)| (f.stamp_ns, i))
        .collect();
    for f in &run.frames {
        if f.stp3.plan.iter().any(|c| *c) {
            let o = by_stamp.get(&f.stamp_ns).map(|i| &outcomes[*i]);
            let pts = |w: &[agent_driver_tools::frame::Vec2]| {
                w.iter()
                    .map(|p| format!("({:.1},{:.1})", p.x, p.y))
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            println!(
                "  GT collision {} steps {:?} {}",
                f.stamp_ns,
                f.stp3.plan,
                o.map(|o| format!(
                    "{} [{}] <- [{}] {}",
                    o.candidate.as_str(),
                    pts(&o.waypoints),
                    pts(&o.before_reflection),
                    o.reason()
                ))
                .unwrap_or_default()
            );
        }
    }
    Ok(())
}
