//! tool_server logic (no DDS): a bounded ring of recent world messages keyed by stamp,
//! frame assembly for the tool library, and the CallTool / ListTools handling.

use std::collections::BTreeMap;

use agent_driver_interfaces::agent_driver_msgs::msg::{
    WorldDetections, WorldMap, WorldOccupancy, WorldPredictions,
};
use agent_driver_interfaces::agent_driver_msgs::srv::{
    CallToolRequest, CallToolResponse, ListToolsRequest, ListToolsResponse,
};
use agent_driver_interfaces::builtin_interfaces::msg::Time;
use agent_driver_tools::convert::frame_from_world;
use agent_driver_tools::{Frame, Module, ToolRegistry};

/// Nanoseconds of a stamp, the ring's key.
pub fn stamp_key(t: &Time) -> i64 {
    i64::from(t.sec) * 1_000_000_000 + i64::from(t.nanosec)
}

/// The world messages of one stamp, as they arrive.
#[derive(Clone, Debug, Default)]
pub struct Parts {
    /// detections
    pub detections: Option<WorldDetections>,
    /// predictions
    pub predictions: Option<WorldPredictions>,
    /// occupancy
    pub occupancy: Option<WorldOccupancy>,
    /// map
    pub map: Option<WorldMap>,
}

/// A bounded ring of the most recent stamps; the oldest stamp is evicted first.
#[derive(Debug)]
pub struct FrameRing {
    capacity: usize,
    parts: BTreeMap<i64, Parts>,
}

impl FrameRing {
    /// A ring holding at most `capacity` stamps (at least 1).
    pub fn new(capacity: usize) -> FrameRing {
        FrameRing {
            capacity: capacity.max(1),
            parts: BTreeMap::new(),
        }
    }

    /// The entry of `stamp`, created (evicting the oldest) if new.
    pub fn entry(&mut self, stamp: &Time) -> &mut Parts {
        let key = stamp_key(stamp);
        if !self.parts.contains_key(&key) {
            while self.parts.len() >= self.capacity {
                self.parts.pop_first();
            }
        }
        self.parts.entry(key).or_default()
    }

    /// Number of stamps held.
    pub fn len(&self) -> usize {
        self.parts.len()
    }

    /// Whether no stamp is held.
    pub fn is_empty(&self) -> bool {
        self.parts.is_empty()
    }

    /// The tool frame of `stamp`, if any part of it has arrived (with conversion problems).
    pub fn frame(&self, stamp: &Time) -> Option<(Frame, Vec<String>)> {
        let p = self.parts.get(&stamp_key(stamp))?;
        Some(frame_from_world(
            p.detections.as_ref(),
            p.predictions.as_ref(),
            p.occupancy.as_ref(),
            p.map.as_ref(),
        ))
    }
}

/// Answers one CallTool request on an assembled frame (or `None` when it has not arrived).
pub fn handle_call(
    registry: &ToolRegistry,
    frame: Option<&Frame>,
    req: &CallToolRequest,
) -> CallToolResponse {
    let Some(frame) = frame else {
        return CallToolResponse {
            ok: false,
            error: format!(
                "no perception frame with stamp {}.{:09} has arrived; use the stamp of the current frame",
                req.frame_stamp.sec, req.frame_stamp.nanosec
            ),
            ..CallToolResponse::default()
        };
    };
    match registry.call(frame, &req.function_name, &req.arguments_json) {
        Ok(out) => CallToolResponse {
            ok: true,
            text: out.text,
            result_json: out.json.to_string(),
            error: String::new(),
        },
        Err(e) => CallToolResponse {
            ok: false,
            error: e.to_string(),
            ..CallToolResponse::default()
        },
    }
}

/// Answers ListTools: all modules, or one (an unknown module gives no tools).
pub fn handle_list(registry: &ToolRegistry, req: &ListToolsRequest) -> ListToolsResponse {
    let module = if req.module.is_empty() {
        None
    } else {
        Module::parse(&req.module)
    };
    let tools = if !req.module.is_empty() && module.is_none() {
        Vec::new()
    } else {
        registry.schemas(module)
    };
    ListToolsResponse {
        modules: Module::ALL.iter().map(|m| m.name().to_string()).collect(),
        tools_json: serde_json::Value::Array(tools).to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use agent_driver_interfaces::agent_driver_msgs::msg::WorldObject;
    use agent_driver_tools::ToolParams;

    fn t(sec: i32) -> Time {
        Time { sec, nanosec: 0 }
    }

    #[test]
    fn ring_is_bounded_and_evicts_oldest() {
        let mut r = FrameRing::new(2);
        r.entry(&t(1));
        r.entry(&t(2));
        r.entry(&t(3));
        assert_eq!(r.len(), 2);
        assert!(r.frame(&t(1)).is_none());
        assert!(r.frame(&t(3)).is_some());
    }

    #[test]
    fn call_on_assembled_frame_and_missing_frame() {
        let mut r = FrameRing::new(4);
        let mut d = WorldDetections::default();
        let mut o = WorldObject {
            id: 2,
            category: "car".into(),
            ..WorldObject::default()
        };
        o.position.x = 6.0;
        o.dimensions.x = 4.5;
        o.dimensions.y = 1.9;
        d.objects.push(o);
        r.entry(&t(5)).detections = Some(d);
        let reg = ToolRegistry::new(ToolParams::default());
        let req = CallToolRequest {
            frame_stamp: t(5),
            function_name: "get_leading_object_detection".into(),
            arguments_json: "{}".into(),
        };
        let frame = r.frame(&t(5)).map(|f| f.0);
        let resp = handle_call(&reg, frame.as_ref(), &req);
        assert!(resp.ok, "{}", resp.error);
        assert_eq!(
            resp.text,
            "Leading object detections:\n- car (id 2): position (0.00, 6.00), size (1.90, 4.50)"
        );
        let v: serde_json::Value = serde_json::from_str(&resp.result_json).unwrap();
        assert_eq!(v["objects"][0]["id"], 2);
        let missing = handle_call(
            &reg,
            None,
            &CallToolRequest {
                frame_stamp: t(9),
                ..req.clone()
            },
        );
        assert!(!missing.ok);
        assert!(
            missing.error.contains("9.000000000 has arrived"),
            "{}",
            missing.error
        );
        let bad = handle_call(
            &reg,
            frame.as_ref(),
            &CallToolRequest {
                function_name: "nope".into(),
                ..req
            },
        );
        assert!(!bad.ok && bad.error.starts_with("unknown function 'nope'"));
    }

    #[test]
    fn list_tools_by_module() {
        let reg = ToolRegistry::new(ToolParams::default());
        let all = handle_list(
            &reg,
            &ListToolsRequest {
                module: String::new(),
            },
        );
        let v: serde_json::Value = serde_json::from_str(&all.tools_json).unwrap();
        assert_eq!(v.as_array().unwrap().len(), 20);
        assert_eq!(
            all.modules,
            vec!["detection", "prediction", "occupancy", "map"]
        );
        let map = handle_list(
            &reg,
            &ListToolsRequest {
                module: "map".into(),
            },
        );
        let v: serde_json::Value = serde_json::from_str(&map.tools_json).unwrap();
        assert_eq!(v.as_array().unwrap().len(), 8);
    }
}
