//! `graph_probe`: a test fixture, not a product feature. It exercises every part of the
//! shared runtime that a real node uses (publishers, subscriptions, services both ways,
//! parameters, remapping) so the interop tests can check them against real rclpy and
//! Python `cyclonedds` peers. This library holds its answers; `main.rs` wires DDS.

use agent_driver_interfaces::agent_driver_msgs::srv::{CallToolRequest, CallToolResponse};
use agent_driver_interfaces::std_srvs::srv::{SetBoolRequest, SetBoolResponse};
use agent_driver_params::{doc, Doc, NodeParams};
use agent_driver_runtime::params::ParamSchema;
use serde::{Deserialize, Serialize};

/// The probe's parameters: this struct's `Default` is their one source.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GraphProbeParams {
    /// Prefix of each chatter message.
    pub greeting: String,
    /// Seconds between chatter messages.
    pub publish_period: f64,
    /// `std_srvs/Trigger` service to call at start; empty: none.
    pub call_service: String,
    /// How many times to call `call_service`.
    pub call_count: u32,
}

impl Default for GraphProbeParams {
    fn default() -> Self {
        GraphProbeParams {
            greeting: "hello".into(),
            publish_period: 0.1,
            call_service: String::new(),
            call_count: 1,
        }
    }
}

impl NodeParams for GraphProbeParams {
    const NODE: &'static str = "graph_probe";

    fn docs() -> Vec<Doc> {
        vec![
            doc("greeting", "prefix of each chatter message"),
            doc("publish_period", "seconds between chatter messages").range_f64(0.001, 10.0),
            doc(
                "call_service",
                "std_srvs/Trigger service to call at start; empty: none",
            ),
            doc("call_count", "how many times to call call_service").range_i64(0, 1000),
        ]
    }
}

/// The probe's parameter declarations, from [`GraphProbeParams`].
pub fn schema() -> ParamSchema {
    ParamSchema::of::<GraphProbeParams>().expect("GraphProbeParams is a valid schema")
}

/// The text of chatter message `n`.
pub fn chatter_text(greeting: &str, n: u64) -> String {
    format!("{greeting} {n}")
}

/// Answer of `/probe/set_flag`.
pub fn set_flag(req: &SetBoolRequest, node_fqn: &str) -> SetBoolResponse {
    SetBoolResponse {
        success: req.data,
        message: format!("flag set to {} by {node_fqn}", req.data),
    }
}

/// Answer of `/probe/call_tool`: echoes the arguments back.
pub fn call_tool(req: &CallToolRequest) -> CallToolResponse {
    CallToolResponse {
        ok: true,
        text: format!("called {}", req.function_name),
        result_json: req.arguments_json.clone(),
        error: String::new(),
    }
}

/// One JSON line of the probe's stdout protocol.
#[derive(Debug, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Event<'a> {
    /// The node is up.
    Ready {
        /// fully qualified node name
        node: &'a str,
    },
    /// A message arrived on an echoed topic.
    Received {
        /// resolved topic name
        topic: &'a str,
        /// the message, fields as in the .msg
        value: serde_json::Value,
    },
    /// A call of `call_service` returned.
    CallResult {
        /// response field
        success: bool,
        /// response field
        message: &'a str,
    },
    /// A call of `call_service` failed.
    CallError {
        /// why
        error: String,
    },
    /// The node is stopping.
    Shutdown,
}

impl Event<'_> {
    /// Prints the event as one line on stdout.
    pub fn emit(&self) {
        if let Ok(line) = serde_json::to_string(self) {
            println!("{line}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_are_derived_from_the_request() {
        let r = set_flag(&SetBoolRequest { data: false }, "/ns/probe");
        assert!(!r.success);
        assert_eq!(r.message, "flag set to false by /ns/probe");
        let t = call_tool(&CallToolRequest {
            function_name: "get_leading_object_detection".into(),
            arguments_json: "{\"a\":1}".into(),
            ..Default::default()
        });
        assert_eq!(t.text, "called get_leading_object_detection");
        assert_eq!(t.result_json, "{\"a\":1}");
        assert_eq!(chatter_text("hi", 3), "hi 3");
    }

    #[test]
    fn events_are_one_json_object_each() {
        let line = serde_json::to_string(&Event::CallResult {
            success: true,
            message: "m",
        })
        .unwrap();
        assert_eq!(
            line,
            r#"{"event":"call_result","success":true,"message":"m"}"#
        );
    }
}
