//! Deterministic driving-scenario generator: roads (straight and curved multi-lane roads,
//! four-way intersections, crosswalks, shoulders), traffic (cars, trucks, buses, cyclists,
//! pedestrians) with IDM lane following and scripted events (hard braking, cut-ins, parked
//! and stopped vehicles, crossing and jaywalking pedestrians, oncoming traffic), and an
//! expert ego whose next 3 s are the ground-truth trajectory.
//!
//! The world is simulated at 0.1 s; every 0.5 s (the nuScenes keyframe rate) the generator
//! writes what perception and localisation would publish, plus the ground truth, as laid
//! down in `docs/bags.md`. Everything derives from the seed: no clock, no hash-map order,
//! no threads, so the same arguments give the same bytes.
//!
//! ```no_run
//! use agent_driver_scenario::{generate, GenerateArgs};
//! use clap::Parser;
//!
//! #[derive(Parser)]
//! struct Cli {
//!     #[command(flatten)]
//!     args: GenerateArgs,
//! }
//! let cli = Cli::parse_from(["x", "--seed", "3", "--scenes", "2", "--frames", "10", "--out", "/tmp/bag"]);
//! let summary = generate(&cli.args).unwrap();
//! println!("{} keyframes", summary.keyframes);
//! ```

pub mod geom;
pub mod map;
pub mod output;
pub mod rng;
pub mod scenes;
pub mod sim;

use agent_driver_interfaces::topics;
use std::path::PathBuf;

use agent_driver_bag::{BagWriter, Qos, WriterOptions};
use agent_driver_interfaces::agent_driver_msgs::msg::{
    BevMap, MissionGoal, OccupancyForecast, SceneFrame,
};
use agent_driver_interfaces::autoware_perception_msgs::msg::{DetectedObjects, PredictedObjects};
use agent_driver_interfaces::geometry_msgs::msg::AccelWithCovarianceStamped;
use agent_driver_interfaces::nav_msgs::msg::{Odometry, Path};

use crate::output::{FrameTruth, KeyframeInput, NoiseModel, GT_STEPS, STEPS_PER_KEYFRAME};
use crate::rng::Rng;
use crate::scenes::{Family, Scene, FAMILIES};
use crate::sim::{first_ego_collision, Snap};

/// Bag time of the first keyframe of a generated bag (ns): a fixed epoch, never the clock.
pub const T0_NS: u64 = 1_600_000_000_000_000_000;
/// Bag time between the last keyframe of a scene and the first of the next.
pub const SCENE_GAP_NS: u64 = 10_000_000_000;

/// Errors of the generator.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// a malformed `--mix`
    #[error("bad --mix entry {entry:?}: {reason} (families: {families})")]
    BadMix {
        /// the entry
        entry: String,
        /// what is wrong
        reason: String,
        /// the valid names
        families: String,
    },
    /// bad counts
    #[error("{0}")]
    BadArgs(String),
    /// no collision-free variant of a scene was found
    #[error("scene {index} ({family}): no collision-free variant in {tries} tries")]
    NoValidScene {
        /// scene index
        index: usize,
        /// family
        family: &'static str,
        /// attempts made
        tries: usize,
    },
    /// writing the bag
    #[error(transparent)]
    Bag(#[from] agent_driver_bag::BagError),
    /// writing the manifest
    #[error("manifest {path}: {source}")]
    Manifest {
        /// file
        path: PathBuf,
        /// cause
        source: std::io::Error,
    },
}

/// Arguments of `agent_driver generate`.
#[derive(clap::Args, Debug, Clone, PartialEq)]
pub struct GenerateArgs {
    /// Seed: the same arguments give a byte-identical bag.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Number of scenes.
    #[arg(long, default_value_t = 7)]
    pub scenes: usize,
    /// Keyframes (0.5 s apart) per scene.
    #[arg(long, default_value_t = 16)]
    pub frames: usize,
    /// Scene families and weights, e.g. `lead_brake=2,cut_in=1`; families: lead_brake,
    /// cut_in, parked, crosswalk, jaywalk, intersection, curve (the default mix), and
    /// free_road, follow_faster, follow_slower, stop_and_go, lane_change, naive_collision.
    #[arg(
        long,
        default_value = "lead_brake=1,cut_in=1,parked=1,crosswalk=1,jaywalk=1,intersection=1,curve=1"
    )]
    pub mix: String,
    /// Output bag directory (must not exist or be empty).
    #[arg(long)]
    pub out: PathBuf,
    /// Also write per-keyframe truth (objects, counts, ego) as JSON to this file.
    #[arg(long)]
    pub manifest: Option<PathBuf>,
    /// Detection position noise sigma (m) near the ego (grows with distance).
    #[arg(long, default_value_t = 0.25)]
    pub pos_noise: f64,
    /// Detection relative size noise sigma.
    #[arg(long, default_value_t = 0.05)]
    pub size_noise: f64,
    /// Detection yaw noise sigma (rad).
    #[arg(long, default_value_t = 0.05)]
    pub yaw_noise: f64,
    /// Detection speed noise sigma (m/s).
    #[arg(long, default_value_t = 0.3)]
    pub vel_noise: f64,
    /// Probability of missing an object near the ego (grows with distance).
    #[arg(long, default_value_t = 0.04)]
    pub miss_rate: f64,
    /// Mean number of false-positive detections per keyframe.
    #[arg(long, default_value_t = 0.3)]
    pub false_positives: f64,
    /// Predicted modes per moving object (1..=3).
    #[arg(long, default_value_t = 3)]
    pub modes: usize,
}

/// What a run produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// scenes written, with their family
    pub scenes: Vec<(String, &'static str)>,
    /// keyframes written
    pub keyframes: usize,
}

/// Parses `--mix` into families with positive weights, in the order given.
pub fn parse_mix(mix: &str) -> Result<Vec<(Family, f64)>, ScenarioError> {
    let families = FAMILIES
        .iter()
        .map(|f| f.name())
        .collect::<Vec<_>>()
        .join(", ");
    let bad = |entry: &str, reason: &str| ScenarioError::BadMix {
        entry: entry.into(),
        reason: reason.into(),
        families: families.clone(),
    };
    let mut out: Vec<(Family, f64)> = Vec::new();
    for entry in mix.split(',').map(str::trim).filter(|e| !e.is_empty()) {
        let (name, w) = entry.split_once('=').unwrap_or((entry, "1"));
        let fam = Family::from_name(name.trim()).ok_or_else(|| bad(entry, "unknown family"))?;
        let w: f64 = w
            .trim()
            .parse()
            .map_err(|_| bad(entry, "weight is not a number"))?;
        if !(w.is_finite() && w >= 0.0) {
            return Err(bad(entry, "weight must be >= 0"));
        }
        if out.iter().any(|(f, _)| *f == fam) {
            return Err(bad(entry, "family given twice"));
        }
        if w > 0.0 {
            out.push((fam, w));
        }
    }
    if out.is_empty() {
        return Err(bad(mix, "no family with a positive weight"));
    }
    Ok(out)
}

/// The family of every scene: smooth weighted round-robin, so that each family with a
/// weight shows up as soon as there are enough scenes, in proportion to its weight.
pub fn schedule(mix: &[(Family, f64)], scenes: usize) -> Vec<Family> {
    let total: f64 = mix.iter().map(|m| m.1).sum();
    let mut current = vec![0.0; mix.len()];
    let mut out = Vec::with_capacity(scenes);
    for _ in 0..scenes {
        for (c, m) in current.iter_mut().zip(mix) {
            *c += m.1;
        }
        let mut best = 0;
        for (i, c) in current.iter().enumerate() {
            if *c > current[best] + 1e-12 {
                best = i;
            }
        }
        current[best] -= total;
        out.push(mix[best].0);
    }
    out
}

/// A simulated scene with the states of all agents at every 0.1 s step.
#[derive(Debug, Clone)]
pub struct SimulatedScene {
    /// the scene (map and agents)
    pub scene: Scene,
    /// states[step][agent]
    pub states: Vec<Vec<Snap>>,
    /// the scene's token
    pub token: String,
    /// attempts it took to find a valid variant
    pub attempts: usize,
}

fn ego_on_road(scene: &Scene, states: &[Vec<Snap>]) -> bool {
    let ego = &scene.world.agents[0];
    states.iter().all(|s| {
        let b = ego.obox(s[0].pose);
        b.corners().iter().all(|c| scene.map.is_drivable(*c))
    })
}

/// Keyframes at which a constant-velocity plan (straight ahead at the current speed) runs
/// into a true box within 3 s.
pub fn naive_conflicts(scene: &Scene, states: &[Vec<Snap>], frames: usize) -> usize {
    (0..frames)
        .filter(|&k| naive_collides_at(scene, states, k, 0))
        .count()
}

/// Whether a constant-velocity plan (straight ahead at the current speed) from keyframe
/// `k` overlaps the true box of agent `n` (0: any agent) within 3 s.
pub fn naive_collides_at(scene: &Scene, states: &[Vec<Snap>], k: usize, n: usize) -> bool {
    let ego = &scene.world.agents[0];
    let i = k * STEPS_PER_KEYFRAME;
    let e = states[i][0];
    (1..=GT_STEPS).any(|j| {
        let t = j as f64 * 0.5;
        let p = e.pose.p + geom::V2::unit(e.pose.yaw) * (e.v * t);
        let b = ego.obox(geom::Pose2 { p, yaw: e.pose.yaw });
        let snaps = &states[i + j * STEPS_PER_KEYFRAME];
        scene
            .world
            .agents
            .iter()
            .enumerate()
            .skip(1)
            .any(|(m, a)| (n == 0 || m == n) && b.overlaps(&a.obox(snaps[m].pose)))
    })
}

/// The acceptance rule of the added families ([`scenes::EXTRA_FAMILIES`]) beyond
/// "never collides, never leaves the road": stop-and-go must stop and drive off again,
/// the lane change must end in the next lane, and the naive-collision family must make a
/// constant-velocity plan from the first keyframe run into the obstacle (agent 1).
fn extra_accepts(sim: &SimulatedScene, frames: usize) -> bool {
    let ego: Vec<&Snap> = sim.states.iter().map(|s| &s[0]).collect();
    match sim.scene.family {
        Family::StopAndGo => {
            let stop = ego.iter().position(|e| e.v < 0.3);
            stop.is_some_and(|i| ego[i..].iter().any(|e| e.v > 1.5))
        }
        // the world holds the state after the run
        Family::LaneChange => matches!(
            &sim.scene.world.agents[0].motion,
            sim::Motion::Lane(m) if (m.d - map::LANE_WIDTH).abs() < 0.3
        ),
        Family::NaiveCollision => frames > 0 && naive_collides_at(&sim.scene, &sim.states, 0, 1),
        _ => true,
    }
}

/// Builds and simulates scene `index` of a run from a fixed sequence of seeds: only
/// variants whose ego never touches another box and never leaves the drivable area count;
/// the first where a naive constant-velocity plan would collide in at least a fifth of the
/// keyframes is taken, else (after 12 valid ones) the one with the most such keyframes.
pub fn simulate_scene(
    seed: u64,
    index: usize,
    family: Family,
    frames: usize,
) -> Result<SimulatedScene, ScenarioError> {
    let duration = (frames.saturating_sub(1)) as f64 * 0.5 + GT_STEPS as f64 * 0.5;
    let steps = (frames.saturating_sub(1) + GT_STEPS) * STEPS_PER_KEYFRAME;
    let base = Rng::new(seed).fork(index as u64 + 1);
    let tries = 80;
    // the valid variant with the most naive-plan conflicts so far
    let mut best: Option<(usize, SimulatedScene)> = None;
    let mut valid = 0;
    for attempt in 0..tries {
        let mut rng = base.fork(attempt as u64 + 1);
        let mut scene = scenes::build(family, &mut rng, duration);
        let states = scene.world.run(steps);
        if first_ego_collision(&scene.world, &states).is_some() || !ego_on_road(&scene, &states) {
            continue;
        }
        valid += 1;
        let token = format!("{:016x}{:016x}", rng.next_u64(), rng.next_u64());
        let sim = SimulatedScene {
            scene,
            states,
            token,
            attempts: attempt + 1,
        };
        if family.is_extra() {
            // the added families pick by their own rule; the classic ones below are
            // untouched so that bags/val and bags/train regenerate byte for byte
            if extra_accepts(&sim, frames) {
                return Ok(sim);
            }
            continue;
        }
        let conflicts = naive_conflicts(&sim.scene, &sim.states, frames);
        if conflicts >= (frames / 5).max(1) {
            return Ok(sim);
        }
        if best.as_ref().is_none_or(|(c, _)| conflicts > *c) {
            best = Some((conflicts, sim));
        }
        if valid >= 12 {
            break;
        }
    }
    let fallback = best.map(|(_, s)| s);
    fallback.ok_or(ScenarioError::NoValidScene {
        index,
        family: family.name(),
        tries,
    })
}

/// Generates the bag (and the manifest) that `args` describe.
pub fn generate(args: &GenerateArgs) -> Result<Summary, ScenarioError> {
    if args.scenes == 0 || args.frames == 0 {
        return Err(ScenarioError::BadArgs(
            "--scenes and --frames must be at least 1".into(),
        ));
    }
    if args.frames > 1000 || args.scenes > 10_000 {
        return Err(ScenarioError::BadArgs(
            "at most 1000 frames per scene and 10000 scenes".into(),
        ));
    }
    if !(1..=3).contains(&args.modes) {
        return Err(ScenarioError::BadArgs("--modes must be 1, 2 or 3".into()));
    }
    for (name, v) in [
        ("--pos-noise", args.pos_noise),
        ("--size-noise", args.size_noise),
        ("--yaw-noise", args.yaw_noise),
        ("--vel-noise", args.vel_noise),
        ("--false-positives", args.false_positives),
    ] {
        if !(v.is_finite() && (0.0..=10.0).contains(&v)) {
            return Err(ScenarioError::BadArgs(format!(
                "{name} must be within 0..10"
            )));
        }
    }
    if !(0.0..=1.0).contains(&args.miss_rate) {
        return Err(ScenarioError::BadArgs(
            "--miss-rate must be within 0..1".into(),
        ));
    }
    let mix = parse_mix(&args.mix)?;
    let noise = NoiseModel {
        pos_sigma: args.pos_noise,
        size_sigma: args.size_noise,
        yaw_sigma: args.yaw_noise,
        vel_sigma: args.vel_noise,
        miss_rate: args.miss_rate,
        false_positives: args.false_positives,
        modes: args.modes,
    };
    let mut bag = BagWriter::create(&args.out, WriterOptions::default())?;
    let q = [Qos::reliable(10)];
    let t_odom = bag.add_typed_topic::<Odometry>(topics::ODOMETRY, &q)?;
    let t_acc = bag.add_typed_topic::<AccelWithCovarianceStamped>(topics::ACCELERATION, &q)?;
    let t_goal = bag.add_typed_topic::<MissionGoal>(topics::MISSION_GOAL, &q)?;
    let t_det = bag.add_typed_topic::<DetectedObjects>(topics::DETECTIONS, &q)?;
    let t_pred = bag.add_typed_topic::<PredictedObjects>(topics::PREDICTIONS, &q)?;
    let t_occ = bag.add_typed_topic::<OccupancyForecast>(topics::OCCUPANCY, &q)?;
    let t_bev = bag.add_typed_topic::<BevMap>(topics::BEV_MAP, &q)?;
    let t_fut = bag.add_typed_topic::<Path>(topics::GT_EGO_FUTURE, &q)?;
    let t_gtv = bag.add_typed_topic::<OccupancyForecast>(topics::GT_VEHICLES, &q)?;
    let t_gtp = bag.add_typed_topic::<OccupancyForecast>(topics::GT_PEDESTRIANS, &q)?;
    let t_scene = bag.add_typed_topic::<SceneFrame>(topics::SCENE, &q)?;

    let mut manifest: Vec<FrameTruth> = Vec::new();
    let mut summary = Summary {
        scenes: Vec::new(),
        keyframes: 0,
    };
    let mut stamp = T0_NS;
    for (index, family) in schedule(&mix, args.scenes).into_iter().enumerate() {
        let sim = simulate_scene(args.seed, index, family, args.frames)?;
        tracing::info!(
            index,
            family = family.name(),
            attempts = sim.attempts,
            "scene simulated"
        );
        let frame_rng = Rng::new(args.seed).fork(0x5CE7E ^ ((index as u64) << 20));
        for k in 0..args.frames {
            let kf = output::keyframe(KeyframeInput {
                scene: &sim.scene,
                states: &sim.states,
                k,
                stamp,
                scene_token: &sim.token,
                noise,
                rng: frame_rng.fork(k as u64 + 1),
            });
            bag.write_message(t_odom, stamp, stamp, &kf.odom)?;
            bag.write_message(t_acc, stamp, stamp, &kf.accel)?;
            bag.write_message(t_goal, stamp, stamp, &kf.goal)?;
            bag.write_message(t_det, stamp, stamp, &kf.detections)?;
            bag.write_message(t_pred, stamp, stamp, &kf.predictions)?;
            bag.write_message(t_occ, stamp, stamp, &kf.forecast)?;
            bag.write_message(t_bev, stamp, stamp, &kf.bev)?;
            bag.write_message(t_fut, stamp, stamp, &kf.gt_future)?;
            bag.write_message(t_gtv, stamp, stamp, &kf.gt_vehicles)?;
            bag.write_message(t_gtp, stamp, stamp, &kf.gt_pedestrians)?;
            bag.write_message(t_scene, stamp, stamp, &kf.scene)?;
            manifest.push(kf.truth);
            summary.keyframes += 1;
            stamp += 500_000_000;
        }
        stamp += SCENE_GAP_NS - 500_000_000;
        summary.scenes.push((sim.token.clone(), family.name()));
    }
    bag.finish()?;
    if let Some(path) = &args.manifest {
        let mut text = String::from("{\"frames\": [\n");
        for (i, f) in manifest.iter().enumerate() {
            let line = serde_json::to_string(f).unwrap_or_default();
            text.push_str(&line);
            text.push_str(if i + 1 < manifest.len() { ",\n" } else { "\n" });
        }
        text.push_str("]}\n");
        std::fs::write(path, text).map_err(|source| ScenarioError::Manifest {
            path: path.clone(),
            source,
        })?;
    }
    Ok(summary)
}

/// `agent_driver generate`: writes the bag and prints one line per scene.
pub fn run(args: &GenerateArgs) -> anyhow::Result<()> {
    let summary = generate(args)?;
    for (token, family) in &summary.scenes {
        println!("scene {token} {family}");
    }
    println!(
        "{} scenes, {} keyframes -> {}",
        summary.scenes.len(),
        summary.keyframes,
        args.out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mix_parsing_and_schedule() {
        let m = parse_mix("lead_brake=2, curve=1,parked=0").unwrap();
        assert_eq!(m, vec![(Family::LeadBrake, 2.0), (Family::Curve, 1.0)]);
        let s = schedule(&m, 6);
        assert_eq!(s.iter().filter(|f| **f == Family::LeadBrake).count(), 4);
        assert!(parse_mix("nope=1").is_err());
        assert!(parse_mix("curve=x").is_err());
        assert!(parse_mix("curve=1,curve=2").is_err());
        assert!(parse_mix("curve=0").is_err());
        let all = parse_mix(&FAMILIES.map(|f| f.name()).join(",")).unwrap();
        let s = schedule(&all, FAMILIES.len());
        for f in FAMILIES {
            assert!(s.contains(&f));
        }
    }
}
