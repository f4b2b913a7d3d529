//! The node's parameters: this struct's `Default` is their one source (the node declares
//! them from it, `params/detection_adapter.yaml` and the table in `docs/launch.md` are
//! checked against it).

use agent_driver_interfaces::topics;
use agent_driver_params::{doc, Doc, NodeParams};
use serde::{Deserialize, Serialize};

use crate::Limits;

/// Parameters of `detection_adapter`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectionAdapterParams {
    /// Input `autoware_perception_msgs/DetectedObjects`.
    pub input_topic: String,
    /// Odometry for world-frame input.
    pub odometry_topic: String,
    /// Normalised output.
    pub output_topic: String,
    /// Largest box side, metres.
    pub max_dimension: f64,
    /// Largest distance from the ego, metres.
    pub max_range: f64,
    /// Seconds a world-frame detection waits for the odometry of its stamp.
    pub odometry_wait: f64,
}

impl Default for DetectionAdapterParams {
    fn default() -> Self {
        let limits = Limits::default();
        DetectionAdapterParams {
            input_topic: topics::DETECTIONS.into(),
            odometry_topic: topics::ODOMETRY.into(),
            output_topic: topics::WORLD_DETECTIONS.into(),
            max_dimension: limits.max_dimension,
            max_range: limits.max_range,
            odometry_wait: 0.5,
        }
    }
}

impl DetectionAdapterParams {
    /// The sanity limits.
    pub fn limits(&self) -> Limits {
        Limits {
            max_dimension: self.max_dimension,
            max_range: self.max_range,
        }
    }
}

impl NodeParams for DetectionAdapterParams {
    const NODE: &'static str = "detection_adapter";

    fn docs() -> Vec<Doc> {
        vec![
            doc("input_topic", "input DetectedObjects topic"),
            doc("odometry_topic", "odometry giving the ego pose of world-frame input"),
            doc("output_topic", "normalised output topic"),
            doc("max_dimension", "objects with a larger box side are dropped, metres")
                .range_f64(0.1, 1000.0),
            doc("max_range", "objects farther from the ego are dropped, metres")
                .range_f64(1.0, 10000.0),
            doc(
                "odometry_wait",
                "seconds a world-frame detection waits for the odometry of its stamp (tf2-filter style)",
            )
            .range_f64(0.0, 10.0),
        ]
    }
}
