//! prediction_adapter logic: `autoware_perception_msgs/PredictedObjects` -> the normalised
//! `agent_driver_msgs/WorldPredictions`: per object all valid modes, most likely first,
//! resampled to a fixed step (0.5 s). Ids are the order of the kept objects, the same
//! rule as detection_adapter, so the two agree when the perception node lists objects in
//! the same order.

pub mod params;
pub use params::PredictionAdapterParams;

use std::collections::BTreeMap;

use agent_driver_interfaces::agent_driver_msgs::msg::{
    PredictedMode, WorldPrediction, WorldPredictions,
};
use agent_driver_interfaces::autoware_perception_msgs::msg::{
    PredictedObject, PredictedObjects, PredictedPath,
};
use agent_driver_interfaces::geometry_msgs::msg::Point;

/// Why items were dropped, with counts.
pub type Drops = BTreeMap<&'static str, u64>;

/// Frames that are the ego frame.
pub const EGO_FRAMES: [&str; 3] = ["base_link", "ego", "lidar_top"];

/// Resampling settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Resample {
    /// Output step, seconds.
    pub dt: f64,
    /// At most this many output waypoints per mode.
    pub max_steps: usize,
    /// Largest distance from the ego, metres.
    pub max_range: f64,
}

impl Default for Resample {
    fn default() -> Self {
        Resample {
            dt: 0.5,
            max_steps: 12,
            max_range: 200.0,
        }
    }
}

/// One Autoware path (pose i at i x time_step, pose 0 = now) resampled to `r.dt` from
/// `r.dt` on, by linear interpolation; `Err` when it is unusable.
pub fn resample(path: &PredictedPath, r: &Resample) -> Result<PredictedMode, &'static str> {
    let ts = f64::from(path.time_step.sec) + f64::from(path.time_step.nanosec) * 1e-9;
    if !(ts.is_finite() && ts > 1e-3) {
        return Err("bad_time_step");
    }
    let pts: Vec<(f64, f64)> = path
        .path
        .iter()
        .map(|p| (p.position.x, p.position.y))
        .collect();
    if pts.len() < 2 {
        return Err("short_path");
    }
    if pts.iter().any(|(x, y)| !(x.is_finite() && y.is_finite())) {
        return Err("non_finite_path");
    }
    let end = (pts.len() - 1) as f64 * ts;
    let mut waypoints = Vec::new();
    for k in 1..=r.max_steps {
        let t = k as f64 * r.dt;
        if t > end + 1e-9 {
            break;
        }
        let f = t / ts;
        let i = (f.floor() as usize).min(pts.len() - 1);
        let w = f - i as f64;
        let (x, y) = if i + 1 < pts.len() {
            (
                pts[i].0 + (pts[i + 1].0 - pts[i].0) * w,
                pts[i].1 + (pts[i + 1].1 - pts[i].1) * w,
            )
        } else {
            pts[i]
        };
        waypoints.push(Point { x, y, z: 0.0 });
    }
    let confidence = if path.confidence.is_finite() {
        path.confidence.clamp(0.0, 1.0)
    } else {
        0.0
    };
    Ok(PredictedMode {
        confidence,
        time_step: r.dt as f32,
        waypoints,
    })
}

fn convert(
    o: &PredictedObject,
    r: &Resample,
    drops: &mut Drops,
) -> Result<WorldPrediction, &'static str> {
    let p = &o.kinematics.initial_pose_with_covariance.pose.position;
    if !(p.x.is_finite() && p.y.is_finite()) {
        return Err("non_finite_position");
    }
    if p.x.hypot(p.y) > r.max_range {
        return Err("out_of_range");
    }
    let mut modes = Vec::new();
    for path in &o.kinematics.predicted_paths {
        match resample(path, r) {
            Ok(m) => modes.push(m),
            Err(reason) => *drops.entry(reason).or_default() += 1,
        }
    }
    modes.sort_by(|a, b| b.confidence.total_cmp(&a.confidence));
    Ok(WorldPrediction {
        object_id: 0,
        category: agent_driver_detection_category(&o.classification).into(),
        position: Point {
            x: p.x,
            y: p.y,
            z: p.z,
        },
        modes,
    })
}

/// Short class name of the most probable classification.
fn agent_driver_detection_category(
    classes: &[agent_driver_interfaces::autoware_perception_msgs::msg::ObjectClassification],
) -> &'static str {
    use agent_driver_interfaces::autoware_perception_msgs::msg::ObjectClassification as C;
    let best = classes
        .iter()
        .filter(|c| c.probability.is_finite())
        .max_by(|a, b| a.probability.total_cmp(&b.probability));
    match best.map(|c| c.label) {
        Some(C::CAR) => "car",
        Some(C::TRUCK) => "truck",
        Some(C::BUS) => "bus",
        Some(C::TRAILER) => "trailer",
        Some(C::MOTORCYCLE) => "motorcycle",
        Some(C::BICYCLE) => "bicycle",
        Some(C::PEDESTRIAN) => "pedestrian",
        Some(C::ANIMAL) => "animal",
        Some(C::HAZARD) => "hazard",
        Some(C::OVER_DRIVABLE) => "over_drivable",
        Some(C::UNDER_DRIVABLE) => "under_drivable",
        _ => "unknown",
    }
}

/// Normalises one prediction message (input must be in the ego frame).
pub fn normalise(msg: &PredictedObjects, r: &Resample) -> (WorldPredictions, Drops) {
    let mut drops = Drops::new();
    let mut out = WorldPredictions {
        header: msg.header.clone(),
        ..WorldPredictions::default()
    };
    out.header.frame_id = "base_link".into();
    if !EGO_FRAMES.contains(&msg.header.frame_id.as_str()) {
        *drops.entry("unknown_frame").or_default() += msg.objects.len() as u64;
        out.dropped = msg.objects.len() as u32;
        return (out, drops);
    }
    for o in &msg.objects {
        match convert(o, r, &mut drops) {
            Ok(mut w) => {
                w.object_id = out.objects.len() as u32;
                out.objects.push(w);
            }
            Err(reason) => {
                *drops.entry(reason).or_default() += 1;
                out.dropped += 1;
            }
        }
    }
    (out, drops)
}

#[cfg(test)]
mod tests {
    use super::*;
    use agent_driver_interfaces::geometry_msgs::msg::Pose;

    fn path(step_s: f64, xs: &[f64], confidence: f32) -> PredictedPath {
        let mut p = PredictedPath::default();
        p.time_step.sec = step_s.trunc() as i32;
        p.time_step.nanosec = (step_s.fract() * 1e9).round() as u32;
        p.confidence = confidence;
        p.path = xs
            .iter()
            .map(|x| {
                let mut pose = Pose::default();
                pose.position.x = *x;
                pose
            })
            .collect();
        p
    }

    #[test]
    fn resamples_to_half_seconds() {
        // 1 s steps: 0, 2, 4 m -> at 0.5, 1.0, 1.5, 2.0 s: 1, 2, 3, 4 m
        let m = resample(&path(1.0, &[0.0, 2.0, 4.0], 0.6), &Resample::default()).unwrap();
        let xs: Vec<f64> = m.waypoints.iter().map(|p| p.x).collect();
        assert_eq!(xs, vec![1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m.time_step, 0.5);
        assert_eq!(
            resample(&path(0.0, &[0.0, 1.0], 0.5), &Resample::default()),
            Err("bad_time_step")
        );
        assert_eq!(
            resample(&path(0.5, &[0.0, f64::NAN], 0.5), &Resample::default()),
            Err("non_finite_path")
        );
    }

    #[test]
    fn modes_sorted_and_bad_paths_counted() {
        let mut o = PredictedObject::default();
        o.kinematics.initial_pose_with_covariance.pose.position.x = 5.0;
        o.kinematics.predicted_paths = vec![
            path(0.5, &[5.0, 6.0], 0.2),
            path(0.5, &[5.0, 5.5], 0.7),
            path(0.5, &[5.0], 0.9),
        ];
        let mut m = PredictedObjects::default();
        m.header.frame_id = "base_link".into();
        m.objects = vec![o];
        let (out, drops) = normalise(&m, &Resample::default());
        let confs: Vec<f32> = out.objects[0].modes.iter().map(|m| m.confidence).collect();
        assert_eq!(confs, vec![0.7, 0.2]);
        assert_eq!(drops.get("short_path"), Some(&1));
        assert_eq!(out.objects[0].object_id, 0);
    }
}
