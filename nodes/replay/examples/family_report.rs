//! The ablation runner's plans per scene family: builds the experience memory from the
//! training bags (as `agent_driver ablate`), plans every keyframe of a generated bag with
//! the full system and with the experience memory off, scores them with
//! `agent_driver_eval`, and writes per-family metrics and the per-frame results (scored
//! waypoints included) as JSON. The family of a keyframe comes from the generator's
//! manifest beside the bag (`bags/<name>.manifest.json`).
//!
//! ```text
//! cargo run -p agent_driver_replay --example family_report -- \
//!     bags/val_extra bags/val_extra.manifest.json OUT.json bags/train [bags/train_extra]
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use agent_driver_eval::scenario::load_scenario;
use agent_driver_eval::{aggregate, score_baseline, score_plans, Baseline, FrameResult};
use agent_driver_planner::chain::{ChainConfig, Source};
use agent_driver_replay::ablate::{configurations, plan_keyframes, plan_set, setup};
use agent_driver_replay::read_bag;
use anyhow::{bail, Context, Result};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 4 {
        bail!("usage: family_report BAG MANIFEST OUT.json TRAIN_BAG...");
    }
    let (bag, manifest, out) = (Path::new(&args[0]), Path::new(&args[1]), &args[2]);
    let train: Vec<PathBuf> = args[3..].iter().map(PathBuf::from).collect();
    let text = std::fs::read_to_string(manifest)
        .with_context(|| format!("reading {}", manifest.display()))?;
    let m: serde_json::Value = serde_json::from_str(&text).context("parsing the manifest")?;
    // the ground-truth future's 3 s speed and displacement, per keyframe
    let gt: BTreeMap<i64, (f64, f64)> = m["frames"]
        .as_array()
        .context("manifest without frames")?
        .iter()
        .filter_map(|f| {
            let pts: Vec<[f64; 2]> = f["gt_future"]
                .as_array()?
                .iter()
                .filter_map(|p| Some([p[0].as_f64()?, p[1].as_f64()?]))
                .collect();
            (pts.len() == 6).then(|| (f["stamp_ns"].as_i64(), speed_and_reach(&pts)))
        })
        .filter_map(|(k, v)| Some((k?, v)))
        .collect();
    let family: BTreeMap<i64, String> = m["frames"]
        .as_array()
        .context("manifest without frames")?
        .iter()
        .filter_map(|f| Some((f["stamp_ns"].as_i64()?, f["family"].as_str()?.to_string())))
        .collect();
    let setup = setup(&train, Path::new("params/commonsense"))?;
    let keyframes = read_bag(bag)?;
    let scenario = load_scenario(bag)?;
    let mut report = serde_json::Map::new();
    report.insert("bag".into(), args[0].clone().into());
    report.insert("train_bags".into(), args[3..].to_vec().into());
    report.insert("experiences".into(), setup.experiences.into());
    for config in configurations()
        .into_iter()
        .filter(|c| matches!(c.name, "full" | "no_experience"))
    {
        let cfg = ChainConfig {
            switches: config.switches.clone(),
            ..ChainConfig::default()
        };
        let outcomes = plan_keyframes(&keyframes.frames, &setup, &cfg)?;
        let plans = plan_set(&keyframes.frames, &outcomes);
        let run = score_plans(&scenario.frames, config.name, &plans, true)?;
        let per_family = by_family(&run.frames, &family)?;
        println!(
            "{}: family | frames | ST-P3 L2 avg | ST-P3 coll avg % | UniAD L2 avg | UniAD coll avg % | speed@3s within 0.5 m/s | 3 s displacement within 1.5 m | mean speed@3s - GT | mean displacement - GT",
            config.name
        );
        for (name, metrics) in &per_family {
            let mine: Vec<&FrameResult> = run
                .frames
                .iter()
                .filter(|f| family.get(&f.stamp_ns) == Some(name))
                .collect();
            let (mut speed_ok, mut reach_ok, mut dv, mut dd) = (0, 0, 0.0, 0.0);
            for f in &mine {
                let (v, d) = speed_and_reach(&f.waypoints);
                let (vg, dg) = gt.get(&f.stamp_ns).copied().unwrap_or((f64::NAN, f64::NAN));
                speed_ok += usize::from((v - vg).abs() <= 0.5);
                reach_ok += usize::from((d - dg).abs() <= 1.5);
                dv += v - vg;
                dd += d - dg;
            }
            let n = mine.len();
            let h = |c: &str, k: &str, i: usize| metrics[c][k][i].as_f64().unwrap_or(f64::NAN);
            println!(
                "| {name} | {n} | {:.3} | {:.3} | {:.3} | {:.3} | {speed_ok}/{n} | {reach_ok}/{n} | {:+.2} | {:+.2} |",
                h("stp3", "l2", 3),
                h("stp3", "collision_percent", 3),
                h("uniad", "l2", 3),
                h("uniad", "collision_percent", 3),
                dv / n as f64,
                dd / n as f64
            );
        }
        let sources: BTreeMap<i64, (bool, bool)> = keyframes
            .frames
            .iter()
            .zip(&outcomes)
            .map(|(f, o)| {
                (
                    f.stamp_ns,
                    (o.source == Source::Fallback, o.source == Source::Reflected),
                )
            })
            .collect();
        let mut frames = Vec::new();
        for f in &run.frames {
            let mut v = serde_json::to_value(f)?;
            v["family"] = family.get(&f.stamp_ns).cloned().unwrap_or_default().into();
            let (fallback, reflected) = sources.get(&f.stamp_ns).copied().unwrap_or_default();
            v["fallback"] = fallback.into();
            v["reflected"] = reflected.into();
            frames.push(v);
        }
        let mut row = serde_json::Map::new();
        row.insert(
            "whole_bag".into(),
            serde_json::to_value(aggregate(&run.frames)?)?,
        );
        row.insert("per_family".into(), per_family.into());
        row.insert("frames".into(), frames.into());
        report.insert(config.name.into(), row.into());
    }
    // the constant-velocity baseline ("straight ahead at the current speed"), per family
    let cv = score_baseline(&scenario.frames, Baseline::ConstantVelocity)?;
    let mut row = serde_json::Map::new();
    row.insert(
        "whole_bag".into(),
        serde_json::to_value(aggregate(&cv.frames)?)?,
    );
    row.insert("per_family".into(), by_family(&cv.frames, &family)?.into());
    report.insert("constant_velocity".into(), row.into());
    std::fs::write(out, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("writing {out}"))?;
    Ok(())
}

/// The metrics of each family's frames.
fn by_family(
    frames: &[FrameResult],
    family: &BTreeMap<i64, String>,
) -> Result<serde_json::Map<String, serde_json::Value>> {
    let mut out = serde_json::Map::new();
    let mut names: Vec<&String> = family.values().collect();
    names.sort();
    names.dedup();
    for name in names {
        let mine: Vec<FrameResult> = frames
            .iter()
            .filter(|f| family.get(&f.stamp_ns) == Some(name))
            .cloned()
            .collect();
        if !mine.is_empty() {
            out.insert(name.clone(), serde_json::to_value(aggregate(&mine)?)?);
        }
    }
    Ok(out)
}

/// Speed over the last 0.5 s step and distance from the ego at 3 s of a 6-waypoint plan.
fn speed_and_reach(w: &[[f64; 2]]) -> (f64, f64) {
    let (a, b) = (w[4], w[5]);
    ((b[0] - a[0]).hypot(b[1] - a[1]) / 0.5, b[0].hypot(b[1]))
}
