//! tool_server logic (no DDS): a bounded ring of tool frames keyed by stamp, each world
//! message converted once on arrival (not per call), which parts a function needs, and
//! the CallTool / ListTools handling with error texts the LLM can act on.

pub mod params;
pub use params::ToolServerParams;

use std::collections::BTreeMap;
use std::sync::Arc;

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
    agent_driver_interfaces::time::nanos_from_time(t)
}

/// A stamp as the texts show it: `sec.nanosec` with 9 digits.
pub fn stamp_text(key: i64) -> String {
    format!(
        "{}.{:09}",
        key.div_euclid(1_000_000_000),
        key.rem_euclid(1_000_000_000)
    )
}

/// A set of the four world parts of a frame (a bit each).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Parts(u8);

impl Parts {
    /// No part.
    pub const NONE: Parts = Parts(0);
    /// `/agent_driver/world/detections`.
    pub const DETECTIONS: Parts = Parts(1);
    /// `/agent_driver/world/predictions`.
    pub const PREDICTIONS: Parts = Parts(2);
    /// `/agent_driver/world/occupancy`.
    pub const OCCUPANCY: Parts = Parts(4);
    /// `/agent_driver/world/map`.
    pub const MAP: Parts = Parts(8);

    /// The union of two sets.
    pub const fn with(self, other: Parts) -> Parts {
        Parts(self.0 | other.0)
    }

    /// Whether every part of `other` is in `self`.
    pub const fn contains(self, other: Parts) -> bool {
        self.0 & other.0 == other.0
    }

    /// The parts of `self` that `other` lacks.
    pub const fn minus(self, other: Parts) -> Parts {
        Parts(self.0 & !other.0)
    }

    /// Names of the parts, for texts ("detections, map").
    pub fn names(self) -> Vec<&'static str> {
        [
            (Parts::DETECTIONS, "detections"),
            (Parts::PREDICTIONS, "predictions"),
            (Parts::OCCUPANCY, "occupancy"),
            (Parts::MAP, "map"),
        ]
        .into_iter()
        .filter(|(p, _)| self.contains(*p))
        .map(|(_, n)| n)
        .collect()
    }
}

/// The world parts function `name` reads; `None` for an unknown function. The collision
/// check reads occupancy, detections and predictions (object boxes and their futures).
pub fn parts_needed(registry: &ToolRegistry, name: &str) -> Option<Parts> {
    if name == "check_collision_for_planned_trajectory" {
        return Some(
            Parts::OCCUPANCY
                .with(Parts::DETECTIONS)
                .with(Parts::PREDICTIONS),
        );
    }
    Some(match registry.module_of(name)? {
        Module::Detection => Parts::DETECTIONS,
        Module::Prediction => Parts::PREDICTIONS,
        Module::Occupancy => Parts::OCCUPANCY,
        Module::Map => Parts::MAP,
    })
}

/// One stamp of the ring: the converted frame (shared with calls in progress), which parts
/// arrived and its approximate size.
#[derive(Debug, Default)]
struct Entry {
    frame: Arc<Frame>,
    arrived: Parts,
    bytes: usize,
}

/// What the ring holds for a stamp.
#[derive(Clone, Debug)]
pub enum Lookup {
    /// Every needed part has arrived.
    Ready(Arc<Frame>),
    /// Some parts of the stamp arrived, not all needed ones (`missing`).
    Partial {
        /// The frame as it is.
        frame: Arc<Frame>,
        /// Needed parts not arrived yet.
        missing: Parts,
    },
    /// Nothing of this stamp is held.
    Absent,
}

/// A bounded ring of tool frames keyed by stamp: at most `capacity` stamps and about
/// `max_bytes` of frame data; the oldest stamp is evicted first. Each world message is
/// converted into the frame model once, when it arrives.
#[derive(Debug)]
pub struct FrameRing {
    capacity: usize,
    max_bytes: usize,
    entries: BTreeMap<i64, Entry>,
    bytes: usize,
    evicted: u64,
}

impl FrameRing {
    /// A ring of at most `capacity` stamps (at least 1) and about `max_bytes` of frames
    /// (the newest stamp is always kept, even if it alone is larger).
    pub fn new(capacity: usize, max_bytes: usize) -> FrameRing {
        FrameRing {
            capacity: capacity.max(1),
            max_bytes,
            entries: BTreeMap::new(),
            bytes: 0,
            evicted: 0,
        }
    }

    /// Stores the detections of their stamp; returns the conversion problems.
    pub fn insert_detections(&mut self, msg: &WorldDetections) -> Vec<String> {
        let (f, problems) = frame_from_world(Some(msg), None, None, None);
        self.store(&msg.header.stamp, Parts::DETECTIONS, |fr| {
            fr.objects = f.objects
        });
        problems
    }

    /// Stores the predictions of their stamp; returns the conversion problems.
    pub fn insert_predictions(&mut self, msg: &WorldPredictions) -> Vec<String> {
        let (f, problems) = frame_from_world(None, Some(msg), None, None);
        self.store(&msg.header.stamp, Parts::PREDICTIONS, |fr| {
            fr.predictions = f.predictions
        });
        problems
    }

    /// Stores the occupancy forecast of its stamp; returns the conversion problems.
    pub fn insert_occupancy(&mut self, msg: &WorldOccupancy) -> Vec<String> {
        let (f, problems) = frame_from_world(None, None, Some(msg), None);
        self.store(&msg.header.stamp, Parts::OCCUPANCY, |fr| {
            fr.occupancy = f.occupancy
        });
        problems
    }

    /// Stores the map of its stamp; returns the conversion problems.
    pub fn insert_map(&mut self, msg: &WorldMap) -> Vec<String> {
        let (f, problems) = frame_from_world(None, None, None, Some(msg));
        self.store(&msg.header.stamp, Parts::MAP, |fr| fr.map = f.map);
        problems
    }

    fn store(&mut self, stamp: &Time, part: Parts, set: impl FnOnce(&mut Frame)) {
        let key = stamp_key(stamp);
        let e = self.entries.entry(key).or_default();
        // Copies the frame only when a call still reads the old one.
        set(Arc::make_mut(&mut e.frame));
        e.arrived = e.arrived.with(part);
        let bytes = e.frame.approx_bytes();
        self.bytes = self.bytes - e.bytes + bytes;
        e.bytes = bytes;
        while self.entries.len() > self.capacity
            || (self.bytes > self.max_bytes && self.entries.len() > 1)
        {
            if let Some((_, old)) = self.entries.pop_first() {
                self.bytes -= old.bytes;
                self.evicted += 1;
            }
        }
    }

    /// What is held for `stamp`, judged against the `needed` parts.
    pub fn lookup(&self, stamp: &Time, needed: Parts) -> Lookup {
        let Some(e) = self.entries.get(&stamp_key(stamp)) else {
            return Lookup::Absent;
        };
        let missing = needed.minus(e.arrived);
        if missing == Parts::NONE {
            Lookup::Ready(e.frame.clone())
        } else {
            Lookup::Partial {
                frame: e.frame.clone(),
                missing,
            }
        }
    }

    /// Number of stamps held.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether no stamp is held.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Approximate bytes of all held frames (`Frame::approx_bytes` summed).
    pub fn bytes(&self) -> usize {
        self.bytes
    }

    /// Stamps evicted so far.
    pub fn evicted(&self) -> u64 {
        self.evicted
    }

    /// Oldest and newest stamp keys held.
    pub fn range(&self) -> Option<(i64, i64)> {
        Some((
            *self.entries.first_key_value()?.0,
            *self.entries.last_key_value()?.0,
        ))
    }

    /// The error text for a stamp the ring does not hold after waiting `waited_ms`:
    /// what is held instead and which stamp to call again with.
    pub fn absent_error(&self, stamp: &Time, waited_ms: u64) -> String {
        let want = stamp_text(stamp_key(stamp));
        let Some((oldest, newest)) = self.range() else {
            return format!(
                "no perception frame has arrived yet (waited {waited_ms} ms for stamp {want}); \
                 wait for the first frame, then call again with its stamp"
            );
        };
        let (o, n) = (stamp_text(oldest), stamp_text(newest));
        let held = self.entries.len();
        if stamp_key(stamp) < oldest {
            format!(
                "the perception frame with stamp {want} is no longer held (the {held} held frames \
                 span {o} .. {n}); call again with frame_stamp {n}, the newest frame"
            )
        } else {
            format!(
                "no perception frame with stamp {want} has arrived (waited {waited_ms} ms; the \
                 {held} held frames span {o} .. {n}); call again with frame_stamp {n}, the newest frame"
            )
        }
    }
}

/// Answers one CallTool request on a frame (`None`: not held, with the `absent` text).
pub fn handle_call(
    registry: &ToolRegistry,
    frame: Result<&Frame, String>,
    req: &CallToolRequest,
) -> CallToolResponse {
    let frame = match frame {
        Ok(f) => f,
        Err(absent) => {
            return CallToolResponse {
                ok: false,
                error: absent,
                ..CallToolResponse::default()
            }
        }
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

/// The error of a request that no frame can make valid (unknown function, bad or
/// missing arguments), found without waiting for its frame; `None` if it is valid.
pub fn request_error(registry: &ToolRegistry, req: &CallToolRequest) -> Option<CallToolResponse> {
    // The functions answer an empty frame at once ("None: ..."), so this only checks
    // the name and the arguments.
    let r = handle_call(registry, Ok(&Frame::default()), req);
    (!r.ok).then_some(r)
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
    use agent_driver_interfaces::agent_driver_msgs::msg::{
        MapLayer, PredictedMode, WorldObject, WorldPrediction,
    };
    use agent_driver_interfaces::geometry_msgs::msg::Point;
    use agent_driver_interfaces::nav_msgs::msg::OccupancyGrid;
    use agent_driver_interfaces::std_msgs::msg::Header;
    use agent_driver_tools::ToolParams;

    fn t(sec: i32) -> Time {
        Time { sec, nanosec: 0 }
    }

    fn header(sec: i32) -> Header {
        Header {
            stamp: t(sec),
            frame_id: "base_link".into(),
        }
    }

    fn detections(sec: i32, n: usize) -> WorldDetections {
        let objects = (0..n)
            .map(|i| {
                let mut o = WorldObject {
                    id: i as u32,
                    category: "car".into(),
                    ..WorldObject::default()
                };
                o.position.x = 6.0 + i as f64;
                o.position.y = (i % 5) as f64 - 2.0;
                o.dimensions.x = 4.5;
                o.dimensions.y = 1.9;
                o
            })
            .collect();
        WorldDetections {
            header: header(sec),
            objects,
            dropped: 0,
        }
    }

    fn predictions(sec: i32, n: usize) -> WorldPredictions {
        let objects = (0..n)
            .map(|i| WorldPrediction {
                object_id: i as u32,
                category: "car".into(),
                position: Point {
                    x: 6.0 + i as f64,
                    y: 0.0,
                    z: 0.0,
                },
                modes: (0..3)
                    .map(|m| PredictedMode {
                        confidence: 0.5 - 0.1 * m as f32,
                        time_step: 0.5,
                        waypoints: (1..=12)
                            .map(|k| Point {
                                x: 6.0 + i as f64 + k as f64,
                                y: m as f64,
                                z: 0.0,
                            })
                            .collect(),
                    })
                    .collect(),
            })
            .collect();
        WorldPredictions {
            header: header(sec),
            objects,
            dropped: 0,
        }
    }

    /// A 200 x 200 grid at 0.5 m, every cell non-zero (the largest `nonzero` index).
    fn grid() -> OccupancyGrid {
        let mut g = OccupancyGrid::default();
        g.info.width = 200;
        g.info.height = 200;
        g.info.resolution = 0.5;
        g.info.origin.position.x = -50.0;
        g.info.origin.position.y = -50.0;
        g.info.origin.orientation.w = 1.0;
        g.data = (0..200 * 200).map(|i| (i % 100) as i8 + 1).collect();
        g
    }

    fn occupancy(sec: i32) -> WorldOccupancy {
        WorldOccupancy {
            header: header(sec),
            frame_times: vec![0.0, 0.5, 1.0, 1.5, 2.0],
            frames: vec![grid(); 5],
        }
    }

    fn map(sec: i32) -> WorldMap {
        WorldMap {
            header: header(sec),
            layers: ["drivable", "lane_divider", "ped_crossing", "boundary"]
                .iter()
                .map(|n| MapLayer {
                    name: (*n).into(),
                    grid: grid(),
                })
                .collect(),
            missing_layers: Vec::new(),
        }
    }

    fn req(sec: i32, function: &str, args: &str) -> CallToolRequest {
        CallToolRequest {
            frame_stamp: t(sec),
            function_name: function.into(),
            arguments_json: args.into(),
        }
    }

    #[test]
    fn ring_is_bounded_by_count_and_evicts_oldest() {
        let mut r = FrameRing::new(2, usize::MAX);
        for s in 1..=3 {
            r.insert_detections(&detections(s, 1));
        }
        assert_eq!(r.len(), 2);
        assert_eq!(r.evicted(), 1);
        assert!(matches!(r.lookup(&t(1), Parts::DETECTIONS), Lookup::Absent));
        assert!(matches!(
            r.lookup(&t(3), Parts::DETECTIONS),
            Lookup::Ready(_)
        ));
        // a late part of an evicted (older) stamp is dropped, not kept in place of a newer one
        r.insert_map(&map(1));
        assert!(matches!(r.lookup(&t(1), Parts::MAP), Lookup::Absent));
        assert_eq!(r.range(), Some((2_000_000_000, 3_000_000_000)));
    }

    #[test]
    fn parts_arrive_separately_and_are_converted_once() {
        let mut r = FrameRing::new(4, usize::MAX);
        r.insert_detections(&detections(5, 2));
        let Lookup::Partial { missing, frame } = r.lookup(&t(5), Parts::MAP) else {
            panic!("map not arrived yet")
        };
        assert_eq!(missing, Parts::MAP);
        assert_eq!(frame.objects.as_ref().map(Vec::len), Some(2));
        // a call in progress keeps its frame while the map arrives
        let before = frame.clone();
        r.insert_map(&map(5));
        let Lookup::Ready(now) = r.lookup(&t(5), Parts::MAP.with(Parts::DETECTIONS)) else {
            panic!("both arrived")
        };
        assert!(before.map.is_none());
        assert_eq!(now.map.as_ref().map(|m| m.layers.len()), Some(4));
        // the held frame is shared, not re-converted per lookup
        let Lookup::Ready(again) = r.lookup(&t(5), Parts::MAP) else {
            panic!()
        };
        assert!(Arc::ptr_eq(&now, &again));
    }

    /// 25 full frames (200 x 200 grids: 5 occupancy + 4 map layers, every cell non-zero;
    /// 50 objects with 3 modes of 12 waypoints) into a ring of 20: 20 kept, under 100 MB.
    #[test]
    fn twenty_full_frames_stay_under_100_mb() {
        let mut r = FrameRing::new(20, 100 << 20);
        for s in 1..=25 {
            assert!(r.insert_detections(&detections(s, 50)).is_empty());
            r.insert_predictions(&predictions(s, 50));
            r.insert_occupancy(&occupancy(s));
            r.insert_map(&map(s));
        }
        assert_eq!(r.len(), 20);
        let per_frame = r.bytes() / 20;
        // 9 grids x 40,000 cells x (4 B value + 4 B non-zero index) = 2.88 MB
        assert!(
            (2_880_000..3_000_000).contains(&per_frame),
            "per frame {per_frame}"
        );
        assert!(r.bytes() < 100 << 20, "{} bytes", r.bytes());
        // the byte bound evicts as well: 10 MB holds 3 of these frames
        let mut small = FrameRing::new(20, 10 << 20);
        for s in 1..=6 {
            small.insert_occupancy(&occupancy(s));
            small.insert_map(&map(s));
        }
        assert_eq!(small.len(), 3);
        assert!(small.bytes() <= 10 << 20);
    }

    #[test]
    fn call_on_held_frame_and_absent_texts() {
        let mut r = FrameRing::new(4, usize::MAX);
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
        d.header.stamp = t(5);
        r.insert_detections(&d);
        let reg = ToolRegistry::new(ToolParams::default());
        let rq = req(5, "get_leading_object_detection", "{}");
        let Lookup::Ready(frame) = r.lookup(&t(5), Parts::DETECTIONS) else {
            panic!()
        };
        let resp = handle_call(&reg, Ok(&frame), &rq);
        assert!(resp.ok, "{}", resp.error);
        assert_eq!(
            resp.text,
            "Leading object detections:\n- car (id 2): position (0.00, 6.00), size (1.90, 4.50)"
        );
        let v: serde_json::Value = serde_json::from_str(&resp.result_json).unwrap();
        assert_eq!(v["objects"][0]["id"], 2);

        let newer = r.absent_error(&Time { sec: 9, nanosec: 5 }, 200);
        assert_eq!(
            newer,
            "no perception frame with stamp 9.000000005 has arrived (waited 200 ms; the 1 held \
             frames span 5.000000000 .. 5.000000000); call again with frame_stamp 5.000000000, \
             the newest frame"
        );
        let older = r.absent_error(&t(1), 200);
        assert!(older.contains("1.000000000 is no longer held"), "{older}");
        let none = FrameRing::new(4, usize::MAX).absent_error(&t(1), 50);
        assert!(none.starts_with("no perception frame has arrived yet (waited 50 ms"));
        let resp = handle_call(&reg, Err(newer.clone()), &rq);
        assert!(!resp.ok && resp.error == newer && resp.text.is_empty());
    }

    #[test]
    fn bad_requests_are_found_without_a_frame() {
        let reg = ToolRegistry::new(ToolParams::default());
        let e = request_error(&reg, &req(1, "nope", "{}")).unwrap();
        assert!(
            e.error.starts_with("unknown function 'nope'"),
            "{}",
            e.error
        );
        let e = request_error(&reg, &req(1, "get_drivable_at_locations", "{oops")).unwrap();
        assert!(!e.ok && !e.error.is_empty());
        let many: Vec<[f64; 2]> = (0..51).map(|i| [0.0, i as f64]).collect();
        let args = serde_json::json!({ "locations": many }).to_string();
        let e = request_error(&reg, &req(1, "get_drivable_at_locations", &args)).unwrap();
        assert!(e.error.contains("split"), "{}", e.error);
        assert!(request_error(
            &reg,
            &req(1, "get_drivable_at_locations", "{\"locations\": [[0, 1]]}")
        )
        .is_none());
        assert_eq!(
            parts_needed(&reg, "check_collision_for_planned_trajectory"),
            Some(Parts(7))
        );
        assert_eq!(parts_needed(&reg, "get_current_shoulder"), Some(Parts::MAP));
        assert_eq!(parts_needed(&reg, "nope"), None);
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
