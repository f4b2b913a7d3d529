//! The node's parameters: this struct's `Default` is their one source (the node declares
//! them from it, `params/prediction_adapter.yaml` and the table in `docs/launch.md` are
//! checked against it).

use agent_driver_interfaces::topics;
use agent_driver_params::{doc, Doc, NodeParams};
use serde::{Deserialize, Serialize};

use crate::Resample;

/// Parameters of `prediction_adapter`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PredictionAdapterParams {
    /// Input `autoware_perception_msgs/PredictedObjects`.
    pub input_topic: String,
    /// Normalised output.
    pub output_topic: String,
    /// Output step, seconds.
    pub resample_dt: f64,
    /// At most this many output waypoints per mode.
    pub max_steps: usize,
    /// Largest distance from the ego, metres.
    pub max_range: f64,
}

impl Default for PredictionAdapterParams {
    fn default() -> Self {
        let r = Resample::default();
        PredictionAdapterParams {
            input_topic: topics::PREDICTIONS.into(),
            output_topic: topics::WORLD_PREDICTIONS.into(),
            resample_dt: r.dt,
            max_steps: r.max_steps,
            max_range: r.max_range,
        }
    }
}

impl PredictionAdapterParams {
    /// The resampling settings.
    pub fn resample(&self) -> Resample {
        Resample {
            dt: self.resample_dt,
            max_steps: self.max_steps,
            max_range: self.max_range,
        }
    }
}

impl NodeParams for PredictionAdapterParams {
    const NODE: &'static str = "prediction_adapter";

    fn docs() -> Vec<Doc> {
        vec![
            doc("input_topic", "input PredictedObjects topic"),
            doc("output_topic", "normalised output topic"),
            doc("resample_dt", "output step of the predicted paths, seconds").range_f64(0.05, 5.0),
            doc("max_steps", "output waypoints per mode at most").range_i64(1, 100),
            doc(
                "max_range",
                "objects farther from the ego are dropped, metres",
            )
            .range_f64(1.0, 10000.0),
        ]
    }
}
