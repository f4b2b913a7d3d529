//! The node's parameters: this struct's `Default` is their one source (the node declares
//! them from it, `params/map_adapter.yaml` and the table in `docs/launch.md` are
//! checked against it).

use agent_driver_interfaces::topics;
use agent_driver_params::{doc, Doc, NodeParams};
use serde::{Deserialize, Serialize};

/// Parameters of `map_adapter`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapAdapterParams {
    /// Input `BevMap`.
    pub input_topic: String,
    /// Normalised output.
    pub output_topic: String,
}

impl Default for MapAdapterParams {
    fn default() -> Self {
        MapAdapterParams {
            input_topic: topics::BEV_MAP.into(),
            output_topic: topics::WORLD_MAP.into(),
        }
    }
}

impl NodeParams for MapAdapterParams {
    const NODE: &'static str = "map_adapter";

    fn docs() -> Vec<Doc> {
        vec![
            doc("input_topic", "input topic"),
            doc("output_topic", "normalised output topic"),
        ]
    }
}
