//! The node's parameters: this struct's `Default` is their one source (the node declares
//! them from it, `params/occupancy_adapter.yaml` and the table in `docs/launch.md` are
//! checked against it).

use agent_driver_interfaces::topics;
use agent_driver_params::{doc, Doc, NodeParams};
use serde::{Deserialize, Serialize};

/// Parameters of `occupancy_adapter`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OccupancyAdapterParams {
    /// Input `OccupancyForecast`.
    pub input_topic: String,
    /// Normalised output.
    pub output_topic: String,
}

impl Default for OccupancyAdapterParams {
    fn default() -> Self {
        OccupancyAdapterParams {
            input_topic: topics::OCCUPANCY.into(),
            output_topic: topics::WORLD_OCCUPANCY.into(),
        }
    }
}

impl NodeParams for OccupancyAdapterParams {
    const NODE: &'static str = "occupancy_adapter";

    fn docs() -> Vec<Doc> {
        vec![
            doc("input_topic", "input topic"),
            doc("output_topic", "normalised output topic"),
        ]
    }
}
