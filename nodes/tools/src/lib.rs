//! The tool library of agent_driver: the paper's 20 perception functions, which turn
//! neural-module outputs into short text on demand (and the same as JSON for programs).
//!
//! No DDS here: the tool-server, the embedded reasoner and self-reflection all call this
//! code. Frames are in `base_link` (REP 103); [`textframe`] alone converts to the text
//! layer the LLM reads (the paper's x right / y forward by default).
//!
//! ```
//! use agent_driver_tools::{frame::{Frame, Object, Vec2}, params::ToolParams, ToolRegistry};
//! let car = Object { id: 3, category: "car".into(), position: Vec2::new(8.0, 0.5), yaw: 0.0,
//!     length: 4.5, width: 1.9, velocity: Vec2::default() };
//! let frame = Frame { objects: Some(vec![car]), ..Frame::default() };
//! let tools = ToolRegistry::new(ToolParams::default());
//! let out = tools.call(&frame, "get_leading_object_detection", "{}").unwrap();
//! assert_eq!(out.text, "Leading object detections:\n- car (id 3): position (-0.50, 8.00), size (1.90, 4.50)");
//! ```

#![warn(missing_docs)]

#[cfg(feature = "msgs")]
pub mod convert;
pub mod detection;
pub mod error;
pub mod frame;
pub mod grid;
pub mod map;
pub mod occupancy;
pub mod params;
pub mod prediction;
pub mod registry;
pub mod textframe;

pub use error::ToolError;
pub use frame::Frame;
pub use params::ToolParams;
pub use registry::ToolRegistry;

use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

/// The answer of one function: text for the LLM and JSON for programs.
#[derive(Clone, Debug, PartialEq)]
pub struct ToolOutput {
    /// Short, deterministic text, coordinates in the text frame with 2 decimals.
    pub text: String,
    /// The same result as JSON (coordinates in the text frame).
    pub json: Value,
}

impl ToolOutput {
    /// The answer when the frame lacks the data a function needs.
    pub(crate) fn unavailable(what: &str) -> ToolOutput {
        ToolOutput {
            text: format!("None: no {what} available for this frame."),
            json: json!({"available": false}),
        }
    }

    /// Lists `items` under `header`, one line each, with `{"objects": [...]}` as JSON;
    /// with no items, a "None" line: `none_text` is the whole sentence.
    pub(crate) fn listing<T>(
        items: &[T],
        header: &str,
        none_text: String,
        line: impl Fn(&T) -> String,
        to_json: impl Fn(&T) -> Value,
    ) -> ToolOutput {
        if items.is_empty() {
            return ToolOutput {
                text: none_text,
                json: json!({"objects": []}),
            };
        }
        let mut text = String::from(header);
        for item in items {
            text.push('\n');
            text.push_str(&line(item));
        }
        ToolOutput {
            text,
            json: json!({"objects": items.iter().map(to_json).collect::<Vec<_>>()}),
        }
    }
}

/// The paper's four neural modules, by which the menu is grouped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Module {
    /// Object detections.
    Detection,
    /// Object motion predictions.
    Prediction,
    /// Occupancy forecast.
    Occupancy,
    /// BEV map.
    Map,
}

impl Module {
    /// All modules in the order the paper asks about them.
    pub const ALL: [Module; 4] = [
        Module::Detection,
        Module::Prediction,
        Module::Occupancy,
        Module::Map,
    ];

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Module::Detection => "detection",
            Module::Prediction => "prediction",
            Module::Occupancy => "occupancy",
            Module::Map => "map",
        }
    }

    /// Parses a lower-case name.
    pub fn parse(s: &str) -> Option<Module> {
        Module::ALL.into_iter().find(|m| m.name() == s)
    }
}
