//! One experience: the search key, what the planner saw, and what was driven.

use serde::{Deserialize, Serialize};

/// Ego-state values in a key: vx·0.5, vy·0.5, yaw rate, ax, ay, cx, cy, v0·0.5, curvature
/// (the reference's `gen_vector_keys` layout).
pub const EGO_DIM: usize = 9;
/// Mission-goal one-hot: right, left, forward.
pub const GOAL_DIM: usize = 3;
/// History values for 2 s at 0.5 s: 5 (x, y) points including the trailing (0, 0).
pub const DEFAULT_HISTORY_DIM: usize = 10;
/// Waypoints in a stored future trajectory (3 s at 0.5 s).
pub const TRAJECTORY_LEN: usize = 6;

/// A record that cannot be stored or a query that cannot be searched.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RecordError {
    /// A vector has the wrong length.
    #[error("{field} has {got} values, expected {expected}")]
    Length {
        /// Which vector.
        field: &'static str,
        /// Its length.
        got: usize,
        /// The length the store uses.
        expected: usize,
    },
    /// A value is NaN or infinite.
    #[error("{field}[{index}] is not finite ({value})")]
    NotFinite {
        /// Which vector.
        field: &'static str,
        /// Position in it.
        index: usize,
        /// The value.
        value: f64,
    },
}

/// The search key of an experience (and of a query).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExperienceKey {
    /// [`EGO_DIM`] ego-state values.
    pub ego: Vec<f64>,
    /// [`GOAL_DIM`] mission-goal one-hot values.
    pub goal: Vec<f64>,
    /// The flattened 2 s history (the store's history length).
    pub history: Vec<f64>,
}

fn check(field: &'static str, v: &[f64], expected: usize) -> Result<(), RecordError> {
    if v.len() != expected {
        return Err(RecordError::Length {
            field,
            got: v.len(),
            expected,
        });
    }
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(RecordError::NotFinite {
            field,
            index,
            value: v[index],
        }),
        None => Ok(()),
    }
}

impl ExperienceKey {
    /// Checks lengths (history against the store's `history_dim`) and finiteness.
    pub fn validate(&self, history_dim: usize) -> Result<(), RecordError> {
        check("ego_state", &self.ego, EGO_DIM)?;
        check("mission_goal", &self.goal, GOAL_DIM)?;
        check("history", &self.history, history_dim)
    }
}

/// One waypoint of a driven trajectory, base_link metres.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Waypoint {
    /// First coordinate, metres (stored exactly as given).
    pub x: f64,
    /// Second coordinate, metres.
    pub y: f64,
    /// Height, usually 0.
    #[serde(default)]
    pub z: f64,
}

/// A full experience record as stored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExperienceRecord {
    /// The search key.
    #[serde(flatten)]
    pub key: ExperienceKey,
    /// The scenario as the planner saw it (ego and perception summary).
    pub description: String,
    /// The driving plan label (e.g. `MOVE FORWARD WITH A CONSTANT SPEED`).
    pub driving_plan: String,
    /// The [`TRAJECTORY_LEN`] waypoints that were driven.
    pub trajectory: Vec<Waypoint>,
    /// The bag it came from (empty when added online without one).
    #[serde(default)]
    pub source_bag: String,
    /// Stamp of the source frame, nanoseconds since the epoch.
    #[serde(default)]
    pub source_stamp_ns: i64,
}

impl ExperienceRecord {
    /// Checks the key and the trajectory.
    pub fn validate(&self, history_dim: usize) -> Result<(), RecordError> {
        self.key.validate(history_dim)?;
        if self.trajectory.len() != TRAJECTORY_LEN {
            return Err(RecordError::Length {
                field: "trajectory",
                got: self.trajectory.len(),
                expected: TRAJECTORY_LEN,
            });
        }
        let flat: Vec<f64> = self
            .trajectory
            .iter()
            .flat_map(|w| [w.x, w.y, w.z])
            .collect();
        check("trajectory", &flat, flat.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_names_the_field() {
        let key = ExperienceKey {
            ego: vec![0.0; 9],
            goal: vec![0.0, 0.0, 1.0],
            history: vec![0.0; 8],
        };
        assert_eq!(
            key.validate(10).unwrap_err().to_string(),
            "history has 8 values, expected 10"
        );
        let mut key = key;
        key.history = vec![0.0; 10];
        key.ego[4] = f64::NAN;
        assert_eq!(
            key.validate(10).unwrap_err().to_string(),
            "ego_state[4] is not finite (NaN)"
        );
    }

    #[test]
    fn jsonl_shape_is_flat_and_z_is_optional() {
        let line = r#"{"ego":[0,0,0,0,0,0,0,0,0],"goal":[0,0,1],"history":[0,0,0,0,0,0,0,0,0,0],
            "description":"d","driving_plan":"STOP","trajectory":[{"x":0,"y":1},{"x":0,"y":2},
            {"x":0,"y":3},{"x":0,"y":4},{"x":0,"y":5},{"x":0,"y":6}]}"#;
        let r: ExperienceRecord = serde_json::from_str(line).unwrap();
        assert_eq!(
            r.trajectory[5],
            Waypoint {
                x: 0.0,
                y: 6.0,
                z: 0.0
            }
        );
        assert_eq!(r.source_bag, "");
        r.validate(10).unwrap();
    }
}
