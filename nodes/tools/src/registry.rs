//! The tool menu: OpenAI tool schemas grouped by module, and dispatch of a call by name
//! from the JSON arguments the LLM wrote, with typed errors the LLM can act on.

use serde_json::{json, Map, Value};

use crate::detection::{self, TextRange};
use crate::error::ToolError;
use crate::frame::Frame;
use crate::params::ToolParams;
use crate::{map, occupancy, prediction, Module, ToolOutput};

/// The kinds of argument a function takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Arg {
    /// A coordinate in [-limit, limit].
    Coord,
    /// A list of [x, y] locations, at most `max_locations`.
    Locations,
    /// A list of object ids (integers >= 0), at most `max_object_ids`.
    Ids,
    /// Prediction timestep 1..=prediction_steps.
    PredTimestep,
    /// Occupancy timestep 0..=occupancy_max_timestep.
    OccTimestep,
    /// A boolean.
    Bool,
}

/// One function of the library.
struct Spec {
    name: &'static str,
    module: Module,
    description: &'static str,
    args: &'static [(&'static str, Arg, &'static str)],
}

const RANGE_ARGS: &[(&str, Arg, &str)] = &[
    ("x_start", Arg::Coord, "smallest x of the range, metres"),
    ("x_end", Arg::Coord, "largest x of the range, metres"),
    ("y_start", Arg::Coord, "smallest y of the range, metres"),
    ("y_end", Arg::Coord, "largest y of the range, metres"),
];
const LOC_ARGS: &[(&str, Arg, &str)] = &[(
    "locations",
    Arg::Locations,
    "locations to query, each [x, y] in metres",
)];
const TRAJ_ARGS: &[(&str, Arg, &str)] = &[(
    "trajectory",
    Arg::Locations,
    "planned waypoints [x, y] in metres, one per 0.5 s starting at 0.5 s",
)];

const SPECS: &[Spec] = &[
    Spec { name: "get_leading_object_detection", module: Module::Detection,
        description: "Get the detection of the leading object: the object ahead of the ego vehicle in its lane (within 3 m laterally and 10 m ahead).", args: &[] },
    Spec { name: "get_surrounding_object_detections", module: Module::Detection,
        description: "Get the detections of the objects around the ego vehicle in a 20 m x 20 m range centred on it.", args: &[] },
    Spec { name: "get_front_object_detections", module: Module::Detection,
        description: "Get the detections of the objects in front of the ego vehicle in a 10 m wide x 20 m long range.", args: &[] },
    Spec { name: "get_object_detections_in_range", module: Module::Detection,
        description: "Get the detections of the objects whose centre lies in the given x and y range (bounds included).", args: RANGE_ARGS },
    Spec { name: "get_all_object_detections", module: Module::Detection,
        description: "Get the detections of all objects of the frame. The answer is long: prefer the other detection functions.", args: &[] },
    Spec { name: "get_leading_object_future_trajectory", module: Module::Prediction,
        description: "Get the predicted future trajectory (3 s) of the leading object ahead of the ego vehicle in its lane.", args: &[] },
    Spec { name: "get_future_trajectories_for_specific_objects", module: Module::Prediction,
        description: "Get the predicted future trajectories (3 s) of the objects with the given ids.",
        args: &[("object_ids", Arg::Ids, "ids of the objects, as the detection functions report them")] },
    Spec { name: "get_future_trajectories_in_range", module: Module::Prediction,
        description: "Get the predicted future trajectories (3 s) of the objects with any waypoint in the given x and y range.", args: RANGE_ARGS },
    Spec { name: "get_future_waypoint_of_specific_objects_at_timestep", module: Module::Prediction,
        description: "Get the predicted position of the objects with the given ids at a future timestep (timestep t is t x 0.5 s from now).",
        args: &[("object_ids", Arg::Ids, "ids of the objects"), ("timestep", Arg::PredTimestep, "future timestep, t x 0.5 s from now")] },
    Spec { name: "get_all_future_trajectories", module: Module::Prediction,
        description: "Get the predicted future trajectories of all objects. The answer is long: prefer the other prediction functions.", args: &[] },
    Spec { name: "get_occupancy_at_locations_for_timestep", module: Module::Occupancy,
        description: "Get whether the given locations are occupied at a timestep of the occupancy forecast (timestep t is t x 0.5 s from now, 0 is now).",
        args: &[("locations", Arg::Locations, "locations to query, each [x, y] in metres"), ("timestep", Arg::OccTimestep, "forecast timestep, 0 = now")] },
    Spec { name: "check_collision_for_planned_trajectory", module: Module::Occupancy,
        description: "Check a planned trajectory for collisions of the ego vehicle box with occupied space and with the predicted boxes of other objects.", args: TRAJ_ARGS },
    Spec { name: "get_drivable_at_locations", module: Module::Map,
        description: "Get whether the given locations are drivable.", args: LOC_ARGS },
    Spec { name: "check_drivable_of_planned_trajectory", module: Module::Map,
        description: "Check whether every waypoint of a planned trajectory is drivable.", args: TRAJ_ARGS },
    Spec { name: "get_lane_category_at_locations", module: Module::Map,
        description: "Get the lane categories (divider, ped_crossing, boundary) at the given locations, optionally with their probabilities.",
        args: &[("locations", Arg::Locations, "locations to query, each [x, y] in metres"), ("return_prob", Arg::Bool, "also return the probability of each category")] },
    Spec { name: "get_distance_to_shoulder_at_locations", module: Module::Map,
        description: "Get the distance from the given locations to the left and right road shoulder.", args: LOC_ARGS },
    Spec { name: "get_current_shoulder", module: Module::Map,
        description: "Get the distance from the ego vehicle to the left and right road shoulder.", args: &[] },
    Spec { name: "get_distance_to_lane_divider_at_locations", module: Module::Map,
        description: "Get the distance from the given locations to the left and right lane divider.", args: LOC_ARGS },
    Spec { name: "get_current_lane_divider", module: Module::Map,
        description: "Get the distance from the ego vehicle to the left and right lane divider.", args: &[] },
    Spec { name: "get_nearest_pedestrian_crossing", module: Module::Map,
        description: "Get the location of the nearest pedestrian crossing ahead of the ego vehicle.", args: &[] },
];

/// The library's functions with their schemas and a dispatcher.
#[derive(Clone, Debug)]
pub struct ToolRegistry {
    params: ToolParams,
}

/// Arguments after checking, by kind.
enum Value2 {
    Num(f64),
    Locs(Vec<[f64; 2]>),
    Ids(Vec<u32>),
    Int(usize),
    Bool(bool),
}

impl ToolRegistry {
    /// A registry whose functions use `params`.
    pub fn new(params: ToolParams) -> ToolRegistry {
        ToolRegistry { params }
    }

    /// The parameters in use.
    pub fn params(&self) -> &ToolParams {
        &self.params
    }

    /// Names of all functions, in menu order.
    pub fn names(&self) -> Vec<&'static str> {
        SPECS.iter().map(|s| s.name).collect()
    }

    /// The module a function belongs to.
    pub fn module_of(&self, name: &str) -> Option<Module> {
        SPECS.iter().find(|s| s.name == name).map(|s| s.module)
    }

    /// OpenAI tool schemas (`{"type":"function","function":{name,description,parameters}}`)
    /// of one module, or of all when `module` is `None`.
    pub fn schemas(&self, module: Option<Module>) -> Vec<Value> {
        SPECS
            .iter()
            .filter(|s| module.is_none_or(|m| s.module == m))
            .map(|s| self.schema(s))
            .collect()
    }

    fn schema(&self, s: &Spec) -> Value {
        let p = &self.params;
        let lim = p.coordinate_limit;
        let mut props = Map::new();
        for (name, kind, doc) in s.args {
            let v = match kind {
                Arg::Coord => {
                    json!({"type": "number", "minimum": -lim, "maximum": lim, "description": doc})
                }
                Arg::Locations => {
                    json!({"type": "array", "minItems": 1, "maxItems": p.max_locations,
                    "description": doc,
                    "items": {"type": "array", "minItems": 2, "maxItems": 2,
                        "items": {"type": "number", "minimum": -lim, "maximum": lim}}})
                }
                Arg::Ids => json!({"type": "array", "minItems": 1, "maxItems": p.max_object_ids,
                    "description": doc, "items": {"type": "integer", "minimum": 0}}),
                Arg::PredTimestep => {
                    json!({"type": "integer", "minimum": 1, "maximum": p.prediction_steps, "description": doc})
                }
                Arg::OccTimestep => {
                    json!({"type": "integer", "minimum": 0, "maximum": p.occupancy_max_timestep, "description": doc})
                }
                Arg::Bool => json!({"type": "boolean", "description": doc}),
            };
            props.insert((*name).to_string(), v);
        }
        let required: Vec<&str> = s.args.iter().map(|a| a.0).collect();
        let description = format!(
            "{} Coordinates: {}.",
            s.description,
            p.text_frame.describe()
        );
        json!({"type": "function", "function": {
            "name": s.name,
            "description": description,
            "parameters": {"type": "object", "properties": props, "required": required,
                "additionalProperties": false},
        }})
    }

    /// Calls function `name` on `frame` with the JSON-object `arguments` (empty = none).
    pub fn call(
        &self,
        frame: &Frame,
        name: &str,
        arguments: &str,
    ) -> Result<ToolOutput, ToolError> {
        let spec =
            SPECS
                .iter()
                .find(|s| s.name == name)
                .ok_or_else(|| ToolError::UnknownFunction {
                    name: name.chars().take(80).collect(),
                    known: self.names().join(", "),
                })?;
        let mut a = self.check_args(spec, arguments)?;
        let p = &self.params;
        let mut take = || a.remove(0);
        let num = |v: Value2| if let Value2::Num(x) = v { x } else { 0.0 };
        let locs = |v: Value2| {
            if let Value2::Locs(x) = v {
                x
            } else {
                Vec::new()
            }
        };
        let ids = |v: Value2| {
            if let Value2::Ids(x) = v {
                x
            } else {
                Vec::new()
            }
        };
        let int = |v: Value2| if let Value2::Int(x) = v { x } else { 0 };
        let boolean = |v: Value2| matches!(v, Value2::Bool(true));
        let out = match spec.name {
            "get_leading_object_detection" => detection::get_leading_object_detection(frame, p),
            "get_surrounding_object_detections" => {
                detection::get_surrounding_object_detections(frame, p)
            }
            "get_front_object_detections" => detection::get_front_object_detections(frame, p),
            "get_object_detections_in_range" => {
                let r = TextRange::new(num(take()), num(take()), num(take()), num(take()));
                detection::get_object_detections_in_range(frame, p, r)
            }
            "get_all_object_detections" => detection::get_all_object_detections(frame, p),
            "get_leading_object_future_trajectory" => {
                prediction::get_leading_object_future_trajectory(frame, p)
            }
            "get_future_trajectories_for_specific_objects" => {
                prediction::get_future_trajectories_for_specific_objects(frame, p, &ids(take()))
            }
            "get_future_trajectories_in_range" => {
                let r = TextRange::new(num(take()), num(take()), num(take()), num(take()));
                prediction::get_future_trajectories_in_range(frame, p, r)
            }
            "get_future_waypoint_of_specific_objects_at_timestep" => {
                let i = ids(take());
                prediction::get_future_waypoint_of_specific_objects_at_timestep(
                    frame,
                    p,
                    &i,
                    int(take()),
                )
            }
            "get_all_future_trajectories" => prediction::get_all_future_trajectories(frame, p),
            "get_occupancy_at_locations_for_timestep" => {
                let l = locs(take());
                occupancy::get_occupancy_at_locations_for_timestep(frame, p, &l, int(take()))
            }
            "check_collision_for_planned_trajectory" => {
                occupancy::check_collision_for_planned_trajectory(frame, p, &locs(take()))
            }
            "get_drivable_at_locations" => map::get_drivable_at_locations(frame, p, &locs(take())),
            "check_drivable_of_planned_trajectory" => {
                map::check_drivable_of_planned_trajectory(frame, p, &locs(take()))
            }
            "get_lane_category_at_locations" => {
                let l = locs(take());
                map::get_lane_category_at_locations(frame, p, &l, boolean(take()))
            }
            "get_distance_to_shoulder_at_locations" => {
                map::get_distance_to_shoulder_at_locations(frame, p, &locs(take()))
            }
            "get_current_shoulder" => map::get_current_shoulder(frame, p),
            "get_distance_to_lane_divider_at_locations" => {
                map::get_distance_to_lane_divider_at_locations(frame, p, &locs(take()))
            }
            "get_current_lane_divider" => map::get_current_lane_divider(frame, p),
            "get_nearest_pedestrian_crossing" => map::get_nearest_pedestrian_crossing(frame, p),
            other => unreachable!("spec {other} has no dispatch arm"),
        };
        Ok(out)
    }

    /// Parses and checks the arguments of `spec`, in the spec's order.
    fn check_args(&self, spec: &Spec, arguments: &str) -> Result<Vec<Value2>, ToolError> {
        let f = spec.name;
        let trimmed = arguments.trim();
        let mut obj = if trimmed.is_empty() || trimmed == "null" {
            Map::new()
        } else {
            match serde_json::from_str::<Value>(trimmed) {
                Ok(Value::Object(m)) => m,
                Ok(other) => {
                    return Err(ToolError::BadJson {
                        function: f.into(),
                        detail: format!(
                            "expected an object like {{\"name\": value}}, got {}",
                            short(&other)
                        ),
                    })
                }
                Err(e) => {
                    return Err(ToolError::BadJson {
                        function: f.into(),
                        detail: e.to_string(),
                    })
                }
            }
        };
        // the reference code names this flag return_score; accept both
        if spec.name == "get_lane_category_at_locations" && !obj.contains_key("return_prob") {
            if let Some(v) = obj.remove("return_score") {
                obj.insert("return_prob".into(), v);
            }
        }
        let known: Vec<&str> = spec.args.iter().map(|a| a.0).collect();
        if let Some(extra) = obj.keys().find(|k| !known.contains(&k.as_str())) {
            return Err(ToolError::UnknownArgument {
                function: f.into(),
                argument: extra.chars().take(60).collect(),
                known: if known.is_empty() {
                    "none".into()
                } else {
                    known.join(", ")
                },
            });
        }
        let p = &self.params;
        let mut out = Vec::with_capacity(spec.args.len());
        for (name, kind, _) in spec.args {
            let expected = expected_of(*kind);
            let v = obj.get(*name).ok_or_else(|| ToolError::MissingArgument {
                function: f.into(),
                argument: (*name).into(),
                expected: expected.into(),
            })?;
            let wrong = |arg: String, got: &Value| ToolError::WrongType {
                function: f.into(),
                argument: arg,
                expected: expected.into(),
                got: short(got),
            };
            let range =
                |arg: String, value: String, min: String, max: String| ToolError::OutOfRange {
                    function: f.into(),
                    argument: arg,
                    value,
                    min,
                    max,
                };
            let lim = p.coordinate_limit;
            let coord = |arg: String, v: &Value| -> Result<f64, ToolError> {
                let x = v.as_f64().ok_or_else(|| wrong(arg.clone(), v))?;
                if !(-lim..=lim).contains(&x) {
                    return Err(range(
                        arg,
                        format!("{x}"),
                        format!("{}", -lim),
                        format!("{lim}"),
                    ));
                }
                Ok(x)
            };
            let parsed = match kind {
                Arg::Coord => Value2::Num(coord((*name).into(), v)?),
                Arg::Bool => Value2::Bool(v.as_bool().ok_or_else(|| wrong((*name).into(), v))?),
                Arg::Locations => {
                    let list = v.as_array().ok_or_else(|| wrong((*name).into(), v))?;
                    if list.len() > p.max_locations {
                        return Err(ToolError::TooMany {
                            function: f.into(),
                            argument: (*name).into(),
                            count: list.len(),
                            max: p.max_locations,
                        });
                    }
                    if list.is_empty() {
                        return Err(wrong((*name).into(), v));
                    }
                    let mut locs = Vec::with_capacity(list.len());
                    for (i, item) in list.iter().enumerate() {
                        let arg = format!("{name}[{i}]");
                        let pair = item.as_array().filter(|a| a.len() == 2).ok_or_else(|| {
                            ToolError::WrongType {
                                function: f.into(),
                                argument: arg.clone(),
                                expected: "a pair of numbers [x, y]".into(),
                                got: short(item),
                            }
                        })?;
                        locs.push([
                            coord(format!("{arg}[0]"), &pair[0])?,
                            coord(format!("{arg}[1]"), &pair[1])?,
                        ]);
                    }
                    Value2::Locs(locs)
                }
                Arg::Ids => {
                    let list = v.as_array().ok_or_else(|| wrong((*name).into(), v))?;
                    if list.len() > p.max_object_ids {
                        return Err(ToolError::TooMany {
                            function: f.into(),
                            argument: (*name).into(),
                            count: list.len(),
                            max: p.max_object_ids,
                        });
                    }
                    if list.is_empty() {
                        return Err(wrong((*name).into(), v));
                    }
                    let mut ids = Vec::with_capacity(list.len());
                    for (i, item) in list.iter().enumerate() {
                        let arg = format!("{name}[{i}]");
                        let id = integer(item).ok_or_else(|| ToolError::WrongType {
                            function: f.into(),
                            argument: arg.clone(),
                            expected: "an integer id >= 0".into(),
                            got: short(item),
                        })?;
                        if id < 0 || id > i64::from(u32::MAX) {
                            return Err(range(
                                arg,
                                id.to_string(),
                                "0".into(),
                                u32::MAX.to_string(),
                            ));
                        }
                        ids.push(id as u32);
                    }
                    Value2::Ids(ids)
                }
                Arg::PredTimestep | Arg::OccTimestep => {
                    let (min, max) = if *kind == Arg::PredTimestep {
                        (1, p.prediction_steps as i64)
                    } else {
                        (0, p.occupancy_max_timestep as i64)
                    };
                    let t = integer(v).ok_or_else(|| wrong((*name).into(), v))?;
                    if t < min || t > max {
                        return Err(range(
                            (*name).into(),
                            t.to_string(),
                            min.to_string(),
                            max.to_string(),
                        ));
                    }
                    Value2::Int(t as usize)
                }
            };
            out.push(parsed);
        }
        Ok(out)
    }
}

/// An integer from JSON, accepting 2.0 but not 2.5.
fn integer(v: &Value) -> Option<i64> {
    if let Some(i) = v.as_i64() {
        return Some(i);
    }
    let x = v.as_f64()?;
    (x.fract() == 0.0 && x.abs() < 9.0e15).then_some(x as i64)
}

fn expected_of(kind: Arg) -> &'static str {
    match kind {
        Arg::Coord => "a number in metres",
        Arg::Locations => "a non-empty list of [x, y] pairs of numbers",
        Arg::Ids => "a non-empty list of integer object ids",
        Arg::PredTimestep | Arg::OccTimestep => "an integer timestep",
        Arg::Bool => "true or false",
    }
}

/// A JSON value shortened for error texts.
fn short(v: &Value) -> String {
    let s = v.to_string();
    if s.chars().count() > 60 {
        format!("{}...", s.chars().take(57).collect::<String>())
    } else {
        s
    }
}
