//! The node's parameters: this struct's `Default` (the ring's settings and
//! [`ToolParams::default`]) is their one source: the node declares them from it,
//! `params/tool_server.yaml` and the table in `docs/tools.md` are checked against it.

use agent_driver_params::{doc, Doc, NodeParams};
use agent_driver_tools::ToolParams;
use serde::{Deserialize, Serialize};

/// Parameters of `tool_server`: the ring, the call wait and every tool parameter (under
/// the tool library's own names, `collision.*` nested).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ToolServerParams {
    /// Stamps held (the oldest is evicted first).
    pub ring_size: usize,
    /// Bound on the held frames' data, MiB.
    pub ring_max_mb: usize,
    /// How long a call waits for its frame's parts to arrive, milliseconds.
    pub frame_wait_ms: u64,
    /// The tool library's values.
    #[serde(flatten)]
    pub tools: ToolParams,
}

impl Default for ToolServerParams {
    fn default() -> Self {
        ToolServerParams {
            ring_size: 20,
            ring_max_mb: 100,
            frame_wait_ms: 200,
            tools: ToolParams::default(),
        }
    }
}

impl NodeParams for ToolServerParams {
    const NODE: &'static str = "tool_server";

    fn docs() -> Vec<Doc> {
        let mut docs = vec![
            doc("ring_size", "stamps held (the oldest is evicted first)").range_i64(1, 200),
            doc(
                "ring_max_mb",
                "bound on the held frames' data, MiB (oldest evicted)",
            )
            .range_i64(1, 4096),
            doc(
                "frame_wait_ms",
                "how long a call waits for its frame's parts to arrive, milliseconds",
            )
            .range_i64(0, 5000),
        ];
        docs.extend(ToolParams::docs());
        docs
    }

    fn check(&self) -> Result<(), String> {
        self.tools.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use agent_driver_params::Schema;
    use std::collections::BTreeMap;

    #[test]
    fn every_tool_parameter_is_declared_with_the_librarys_default() {
        let s = Schema::of::<ToolServerParams>().unwrap();
        let tools =
            agent_driver_params::flatten(&serde_json::to_value(ToolParams::default()).unwrap());
        for (name, default) in &tools {
            assert_eq!(&s.param(name).unwrap().default, default, "{name}");
        }
        assert_eq!(s.params.len(), tools.len() + 3);
    }

    #[test]
    fn values_reach_the_nested_collision_params_and_are_validated() {
        let mut v: BTreeMap<_, _> = agent_driver_params::flatten(
            &serde_json::to_value(ToolServerParams::default()).unwrap(),
        );
        v.insert("collision.safety_margin".into(), serde_json::json!(0.25));
        v.insert("range_filter".into(), serde_json::json!("current_position"));
        let p = ToolServerParams::from_values(&v).unwrap();
        assert_eq!(p.tools.collision.safety_margin, 0.25);
        assert_eq!(
            p.tools.range_filter,
            agent_driver_tools::params::RangeFilter::CurrentPosition
        );
        v.insert("collision.ego_length".into(), serde_json::json!(0.0));
        let e = ToolServerParams::from_values(&v).unwrap_err().to_string();
        assert!(
            e.contains("collision.ego_length must be a positive number"),
            "{e}"
        );
    }
}
