//! One source per parameter: a node's config struct (serde, with `Default`) gives the
//! names, types and defaults of its ROS parameters; a table of [`Doc`]s keyed by the same
//! names gives descriptions, ranges and choices. From the two, [`Schema::of`] builds the
//! schema that the runtime declares, the docs' parameter tables are rendered
//! ([`Schema::markdown_table`]) and `params/<node>.yaml` is checked
//! ([`Schema::check_yaml`]). No DDS here: the ROS side lives in `agent_driver_runtime`.
//!
//! Names are the struct's serde field names, nested structs joined with `.`
//! (`collision.safety_margin`), exactly as ROS parameter files nest them.
//!
//! ```
//! use agent_driver_params::{doc, Doc, NodeParams, Schema};
//! use serde::{Deserialize, Serialize};
//!
//! #[derive(Serialize, Deserialize)]
//! #[serde(default, deny_unknown_fields)]
//! struct Cfg { rate_hz: u32, blend: Blend }
//! #[derive(Serialize, Deserialize)]
//! #[serde(default, deny_unknown_fields)]
//! struct Blend { alpha: f64 }
//! impl Default for Cfg { fn default() -> Self { Cfg { rate_hz: 10, blend: Blend::default() } } }
//! impl Default for Blend { fn default() -> Self { Blend { alpha: 0.5 } } }
//! impl NodeParams for Cfg {
//!     const NODE: &'static str = "demo";
//!     fn docs() -> Vec<Doc> {
//!         vec![
//!             doc("rate_hz", "publish rate, Hz").range_i64(1, 100),
//!             doc("blend.alpha", "blend factor").range_f64(0.0, 1.0),
//!         ]
//!     }
//! }
//! let s = Schema::of::<Cfg>().unwrap();
//! assert_eq!(s.param("blend.alpha").unwrap().default, serde_json::json!(0.5));
//! let yaml = "demo:\n  ros__parameters:\n    rate_hz: 10\n    blend:\n      alpha: 0.5\n";
//! s.check_yaml(yaml, &[]).unwrap();
//! let typo = "demo:\n  ros__parameters:\n    rate_hz: 10\n    blend:\n      alpah: 0.5\n";
//! assert!(s.check_yaml(typo, &[]).unwrap_err().iter().any(|e| e.contains("alpah")));
//! ```

use std::collections::BTreeMap;
use std::fmt;

use serde::de::DeserializeOwned;
use serde::Serialize;
use serde_json::{Map, Value};
use thiserror::Error;

pub mod docgen;
pub mod duration;

/// The JSON crate of [`Param::default`] and [`NodeParams::from_values`].
pub use serde_json;

/// The type of a parameter (the ROS 2 parameter types this project uses).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// `bool`.
    Bool,
    /// `integer` (i64).
    Integer,
    /// `double`.
    Double,
    /// `string`.
    String,
    /// `bool[]`.
    BoolArray,
    /// `integer[]`.
    IntegerArray,
    /// `double[]`.
    DoubleArray,
    /// `string[]`.
    StringArray,
}

impl Kind {
    /// The kind of a JSON value, `None` for null, objects, mixed or empty arrays.
    pub fn of(v: &Value) -> Option<Kind> {
        Some(match v {
            Value::Bool(_) => Kind::Bool,
            Value::Number(n) if n.is_f64() => Kind::Double,
            Value::Number(_) => Kind::Integer,
            Value::String(_) => Kind::String,
            Value::Array(items) => {
                let first = Kind::of(items.first()?)?;
                let kind = match first {
                    Kind::Bool => Kind::BoolArray,
                    Kind::Integer => Kind::IntegerArray,
                    Kind::Double => Kind::DoubleArray,
                    Kind::String => Kind::StringArray,
                    _ => return None,
                };
                if items.iter().any(|i| Kind::of(i) != Some(first)) {
                    return None;
                }
                kind
            }
            _ => return None,
        })
    }

    /// Whether `v` is a value of this kind (an empty array is any array kind).
    pub fn accepts(self, v: &Value) -> bool {
        match (self, v) {
            (
                Kind::BoolArray | Kind::IntegerArray | Kind::DoubleArray | Kind::StringArray,
                Value::Array(a),
            ) if a.is_empty() => true,
            _ => Kind::of(v) == Some(self),
        }
    }
}

impl fmt::Display for Kind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Kind::Bool => "bool",
            Kind::Integer => "integer",
            Kind::Double => "double",
            Kind::String => "string",
            Kind::BoolArray => "bool[]",
            Kind::IntegerArray => "integer[]",
            Kind::DoubleArray => "double[]",
            Kind::StringArray => "string[]",
        })
    }
}

/// An allowed closed range (for arrays, of every element).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Range {
    /// Integers `from..=to`.
    Integer {
        /// Lowest allowed value.
        from: i64,
        /// Highest allowed value.
        to: i64,
    },
    /// Doubles `from..=to`.
    Double {
        /// Lowest allowed value.
        from: f64,
        /// Highest allowed value.
        to: f64,
    },
}

impl fmt::Display for Range {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Range::Integer { from, to } => write!(f, "[{from}, {to}]"),
            Range::Double { from, to } => write!(f, "[{from}, {to}]"),
        }
    }
}

/// Where a relative path default is placed when the parameter is not given.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PathDefault {
    /// The package's share directory (installed data such as rule files).
    Share,
    /// The package's state directory under `$ROS_HOME`.
    State,
}

/// What the struct cannot say about one parameter: its description, range, choices.
#[derive(Clone, Debug, PartialEq)]
pub struct Doc {
    key: String,
    description: String,
    range: Option<Range>,
    choices: Vec<String>,
    read_only: bool,
    path: Option<PathDefault>,
    kind: Option<Kind>,
}

/// A [`Doc`] for the parameter `key` (the struct's dotted serde name).
pub fn doc(key: &str, description: &str) -> Doc {
    Doc {
        key: key.to_owned(),
        description: description.to_owned(),
        range: None,
        choices: Vec::new(),
        read_only: false,
        path: None,
        kind: None,
    }
}

impl Doc {
    /// Allowed integer range `from..=to`.
    pub fn range_i64(mut self, from: i64, to: i64) -> Doc {
        self.range = Some(Range::Integer { from, to });
        self
    }

    /// Allowed double range `from..=to`.
    pub fn range_f64(mut self, from: f64, to: f64) -> Doc {
        self.range = Some(Range::Double { from, to });
        self
    }

    /// A string parameter restricted to `choices`.
    pub fn one_of(mut self, choices: &[&str]) -> Doc {
        self.choices = choices.iter().map(|c| (*c).to_owned()).collect();
        self
    }

    /// Settable only at start-up (files, `-p`), not by `ros2 param set`.
    pub fn read_only(mut self) -> Doc {
        self.read_only = true;
        self
    }

    /// A string path whose relative default is placed under `base` when not given.
    pub fn path_default(mut self, base: PathDefault) -> Doc {
        self.path = Some(base);
        self
    }

    /// The type, for a default that does not show it (an empty array).
    pub fn kind(mut self, kind: Kind) -> Doc {
        self.kind = Some(kind);
        self
    }
}

/// One parameter of a node: everything the runtime declares and the docs show.
#[derive(Clone, Debug, PartialEq)]
pub struct Param {
    /// Dotted name.
    pub name: String,
    /// Type.
    pub kind: Kind,
    /// Default, as JSON.
    pub default: Value,
    /// One line for `ros2 param describe` and the docs.
    pub description: String,
    /// Allowed range.
    pub range: Option<Range>,
    /// Allowed values of a string parameter (empty: any).
    pub choices: Vec<String>,
    /// Only settable at start-up.
    pub read_only: bool,
    /// Relative default placed under this base when not given.
    pub path: Option<PathDefault>,
}

impl Param {
    /// A parameter from its parts (for schemas that do not come from a struct).
    pub fn new(name: &str, default: Value, doc: Doc) -> Result<Param, SchemaError> {
        let kind = doc
            .kind
            .or_else(|| Kind::of(&default))
            .ok_or_else(|| SchemaError::NoType {
                name: name.to_owned(),
                default: default.to_string(),
            })?;
        if !kind.accepts(&default) {
            return Err(SchemaError::NoType {
                name: name.to_owned(),
                default: default.to_string(),
            });
        }
        Ok(Param {
            name: name.to_owned(),
            kind,
            default,
            description: doc.description,
            range: doc.range,
            choices: doc.choices,
            read_only: doc.read_only,
            path: doc.path,
        })
    }

    /// Checks a value's type, range and choice, saying what is wrong.
    pub fn check(&self, v: &Value) -> Result<(), String> {
        if !self.kind.accepts(v) {
            return Err(format!("expected {}, got {v}", self.kind));
        }
        let items: Vec<&Value> = match v {
            Value::Array(a) => a.iter().collect(),
            other => vec![other],
        };
        for item in items {
            let inside = match (self.range, item.as_f64()) {
                (Some(Range::Integer { from, to }), Some(x)) => x >= from as f64 && x <= to as f64,
                (Some(Range::Double { from, to }), Some(x)) => x >= from && x <= to,
                _ => true,
            };
            if !inside {
                return Err(format!(
                    "value {item} is out of range {}",
                    self.range.expect("checked")
                ));
            }
            if let (false, Value::String(s)) = (self.choices.is_empty(), item) {
                if !self.choices.contains(s) {
                    return Err(format!("{s:?} is not one of {}", self.choices.join(", ")));
                }
            }
        }
        Ok(())
    }
}

/// A mistake in a schema (a programming error, caught by each node's tests).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SchemaError {
    /// The struct's default does not serialize to a JSON object.
    #[error("node {node}: the config struct does not serialize to a map: {reason}")]
    NotAMap {
        /// The node.
        node: String,
        /// Why.
        reason: String,
    },
    /// The default gives no parameter type (null, an empty or mixed array).
    #[error("parameter {name:?}: the default {default} gives no parameter type; give Doc::kind")]
    NoType {
        /// The parameter.
        name: String,
        /// The default.
        default: String,
    },
    /// A struct field has no [`Doc`].
    #[error("parameter {name:?} has no description in the node's docs()")]
    Undocumented {
        /// The parameter.
        name: String,
    },
    /// A [`Doc`] names no field of the struct.
    #[error("docs() describes {name:?}, which is no field of the config struct")]
    UnknownDoc {
        /// The key.
        name: String,
    },
    /// The default itself is outside its range or choices.
    #[error("parameter {name:?}: the default is invalid: {reason}")]
    BadDefault {
        /// The parameter.
        name: String,
        /// Why.
        reason: String,
    },
    /// Two parameters have the same name.
    #[error("parameter {name:?} is declared twice")]
    Duplicate {
        /// The parameter.
        name: String,
    },
}

/// Values could not be turned into the node's config struct.
#[derive(Debug, Error)]
pub enum ConfigError {
    /// serde refused the values (a type the ROS checks let through).
    #[error("node {node}: the parameters do not fit the config: {source}")]
    Deserialize {
        /// The node.
        node: String,
        /// Why.
        source: serde_json::Error,
    },
    /// The node's own cross-parameter check ([`NodeParams::check`]) failed.
    #[error("node {node}: invalid parameters: {reason}")]
    Invalid {
        /// The node.
        node: String,
        /// Why, naming the parameter.
        reason: String,
    },
}

/// A node's config struct: `Default` gives the defaults, serde the names and types,
/// [`NodeParams::docs`] the rest.
pub trait NodeParams: Serialize + DeserializeOwned + Default {
    /// The node's name (its section in a parameter file).
    const NODE: &'static str;

    /// One [`Doc`] per parameter, keyed by the dotted serde name.
    fn docs() -> Vec<Doc>;

    /// Checks across parameters (or beyond a range) after the values are read; the
    /// reason names the parameter.
    fn check(&self) -> Result<(), String> {
        Ok(())
    }

    /// The config from the values of its parameters (dotted names, JSON values);
    /// names it does not have are ignored, missing ones keep their defaults.
    fn from_values(values: &BTreeMap<String, Value>) -> Result<Self, ConfigError> {
        let cfg: Self = serde_json::from_value(unflatten(values)).map_err(|source| {
            ConfigError::Deserialize {
                node: Self::NODE.to_owned(),
                source,
            }
        })?;
        cfg.check().map_err(|reason| ConfigError::Invalid {
            node: Self::NODE.to_owned(),
            reason,
        })?;
        Ok(cfg)
    }
}

/// The leaves of a JSON object under dotted names (arrays are leaves).
pub fn flatten(v: &Value) -> BTreeMap<String, Value> {
    fn rec(prefix: &str, v: &Value, out: &mut BTreeMap<String, Value>) {
        match v {
            Value::Object(m) => {
                for (k, v) in m {
                    let name = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    rec(&name, v, out);
                }
            }
            other => {
                out.insert(prefix.to_owned(), other.clone());
            }
        }
    }
    let mut out = BTreeMap::new();
    rec("", v, &mut out);
    out
}

/// The inverse of [`flatten`]: dotted names into nested objects.
pub fn unflatten(values: &BTreeMap<String, Value>) -> Value {
    let mut root = Map::new();
    for (name, v) in values {
        let mut node = &mut root;
        let mut parts = name.split('.').peekable();
        while let Some(part) = parts.next() {
            if parts.peek().is_none() {
                node.insert(part.to_owned(), v.clone());
            } else {
                let child = node
                    .entry(part.to_owned())
                    .or_insert_with(|| Value::Object(Map::new()));
                if !child.is_object() {
                    *child = Value::Object(Map::new());
                }
                node = child.as_object_mut().expect("made an object above");
            }
        }
    }
    Value::Object(root)
}

/// A node's parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct Schema {
    /// The node's name.
    pub node: String,
    /// Its parameters, in name order.
    pub params: Vec<Param>,
}

impl Schema {
    /// The schema of `T`: every leaf of `T::default()` is a parameter, described by the
    /// [`Doc`] of the same name. Fails on a field without a doc, a doc without a field,
    /// a default without a type or outside its own range.
    pub fn of<T: NodeParams>() -> Result<Schema, SchemaError> {
        let node = T::NODE.to_owned();
        let value = serde_json::to_value(T::default()).map_err(|e| SchemaError::NotAMap {
            node: node.clone(),
            reason: e.to_string(),
        })?;
        if !value.is_object() {
            return Err(SchemaError::NotAMap {
                node,
                reason: format!("got {value}"),
            });
        }
        let leaves = flatten(&value);
        let mut docs: BTreeMap<String, Doc> = BTreeMap::new();
        for d in T::docs() {
            if !leaves.contains_key(&d.key) {
                return Err(SchemaError::UnknownDoc { name: d.key });
            }
            if docs.insert(d.key.clone(), d.clone()).is_some() {
                return Err(SchemaError::Duplicate { name: d.key });
            }
        }
        let mut params = Vec::with_capacity(leaves.len());
        for (name, default) in leaves {
            let doc = docs
                .remove(&name)
                .ok_or_else(|| SchemaError::Undocumented { name: name.clone() })?;
            params.push(Param::new(&name, default, doc)?);
        }
        Schema {
            node,
            params: Vec::new(),
        }
        .with(params)
    }

    /// This schema with `extra` parameters (a shared section such as `llm.*`).
    pub fn with(mut self, extra: Vec<Param>) -> Result<Schema, SchemaError> {
        for p in extra {
            if self.param(&p.name).is_some() {
                return Err(SchemaError::Duplicate { name: p.name });
            }
            p.check(&p.default)
                .map_err(|reason| SchemaError::BadDefault {
                    name: p.name.clone(),
                    reason,
                })?;
            self.params.push(p);
        }
        self.params.sort_by(|a, b| a.name.cmp(&b.name));
        Ok(self)
    }

    /// The parameter `name`.
    pub fn param(&self, name: &str) -> Option<&Param> {
        self.params.iter().find(|p| p.name == name)
    }

    /// Checks `params/<node>.yaml` text against the schema: the node's section (`node:`
    /// or `/node:`) must give every parameter (path defaults may be left out), with its
    /// type and its default, except the deliberate `overrides` (name, value the file
    /// must give); it must give nothing else. Other sections are not looked at. Returns
    /// every difference.
    pub fn check_yaml(&self, text: &str, overrides: &[(&str, Value)]) -> Result<(), Vec<String>> {
        let given = match section_values(text, &self.node) {
            Ok(g) => g,
            Err(e) => return Err(vec![e]),
        };
        let mut problems = Vec::new();
        for p in &self.params {
            let Some(v) = given.get(&p.name) else {
                // A path default is placed at start-up (share or state directory); a
                // file that gave it would make it relative to the working directory.
                if p.path.is_none() {
                    problems.push(format!("{}: missing (default {})", p.name, p.default));
                }
                continue;
            };
            if !p.kind.accepts(v) {
                problems.push(format!(
                    "{}: the file gives {v}, the schema's type is {}",
                    p.name, p.kind
                ));
                continue;
            }
            let want = overrides
                .iter()
                .find(|(n, _)| *n == p.name)
                .map_or(&p.default, |(_, v)| v);
            if !same_value(v, want) {
                problems.push(format!(
                    "{}: the file gives {v}, expected {want}{}",
                    p.name,
                    if std::ptr::eq(want, &p.default) {
                        " (the default)"
                    } else {
                        " (a listed override)"
                    }
                ));
            }
        }
        for (name, _) in overrides {
            if self.param(name).is_none() {
                problems.push(format!("{name}: an override of no parameter"));
            }
        }
        for name in given.keys() {
            if self.param(name).is_none() {
                problems.push(format!("{name}: not a parameter of {}", self.node));
            }
        }
        if problems.is_empty() {
            Ok(())
        } else {
            Err(problems)
        }
    }

    /// The Markdown table of the parameters (name, type, default, range or choices,
    /// description), as the docs show it.
    pub fn markdown_table(&self) -> String {
        let mut out = String::from(
            "| Parameter | Type | Default | Range / choices | Description |\n|---|---|---|---|---|\n",
        );
        for p in &self.params {
            let mut constraint = match (&p.range, p.choices.is_empty()) {
                (Some(r), _) => r.to_string(),
                (None, false) => p.choices.join(", "),
                (None, true) => String::new(),
            };
            if p.read_only {
                if !constraint.is_empty() {
                    constraint.push_str("; ");
                }
                constraint.push_str("read-only");
            }
            let default = match (&p.default, p.path) {
                (Value::String(s), Some(PathDefault::Share)) => {
                    format!("`{s}` (in the package's share)")
                }
                (Value::String(s), Some(PathDefault::State)) => {
                    format!("`{s}` (in `$ROS_HOME/agent_driver`)")
                }
                (v, _) => format!("`{}`", value_text(v)),
            };
            out.push_str(&format!(
                "| `{}` | {} | {} | {} | {} |\n",
                p.name,
                p.kind,
                default,
                constraint,
                p.description.replace('|', "\\|")
            ));
        }
        out
    }
}

/// Equal as parameter values (numbers compared as numbers).
fn same_value(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            x.as_f64() == y.as_f64() && x.is_f64() == y.is_f64()
        }
        (Value::Array(x), Value::Array(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(a, b)| same_value(a, b))
        }
        _ => a == b,
    }
}

/// A value as YAML would show it (`""` for an empty string, floats with a point).
pub fn value_text(v: &Value) -> String {
    match v {
        Value::String(s) if s.is_empty() => "\"\"".to_owned(),
        Value::String(s) => s.clone(),
        Value::Number(n) if n.is_f64() => {
            let f = n.as_f64().expect("is_f64");
            format!("{f:?}")
        }
        Value::Array(a) => format!(
            "[{}]",
            a.iter().map(value_text).collect::<Vec<_>>().join(", ")
        ),
        other => other.to_string(),
    }
}

/// The flattened `ros__parameters` of `node`'s section (`node:` or `/node:`) of a
/// parameter file.
pub fn section_values(text: &str, node: &str) -> Result<BTreeMap<String, Value>, String> {
    let doc: serde_yaml::Value =
        serde_yaml::from_str(text).map_err(|e| format!("not YAML: {e}"))?;
    let top = doc.as_mapping().ok_or("the file is not a mapping")?;
    let section = top
        .iter()
        .find(|(k, _)| {
            k.as_str()
                .is_some_and(|k| k.strip_prefix('/').unwrap_or(k) == node)
        })
        .map(|(_, v)| v)
        .ok_or_else(|| format!("no section {node}: in the file"))?;
    let params = section
        .get("ros__parameters")
        .ok_or_else(|| format!("section {node}: has no ros__parameters"))?;
    let json = serde_json::to_value(params).map_err(|e| format!("section {node}: {e}"))?;
    Ok(flatten(&json))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;
    use serde_json::json;

    #[derive(Serialize, Deserialize, Debug, PartialEq)]
    #[serde(default, deny_unknown_fields)]
    struct Inner {
        margin: f64,
        both: bool,
    }
    impl Default for Inner {
        fn default() -> Self {
            Inner {
                margin: 1.0,
                both: false,
            }
        }
    }
    #[derive(Serialize, Deserialize, Debug, PartialEq)]
    #[serde(default, deny_unknown_fields)]
    struct Cfg {
        mode: String,
        steps: usize,
        weights: Vec<f64>,
        sets: Vec<String>,
        collision: Inner,
    }
    impl Default for Cfg {
        fn default() -> Self {
            Cfg {
                mode: "paper".into(),
                steps: 12,
                weights: vec![1.0, 10.0],
                sets: Vec::new(),
                collision: Inner::default(),
            }
        }
    }
    impl NodeParams for Cfg {
        const NODE: &'static str = "demo";
        fn docs() -> Vec<Doc> {
            vec![
                doc("mode", "text frame").one_of(&["paper", "rep103"]),
                doc("steps", "steps").range_i64(1, 100),
                doc("weights", "weights").range_f64(0.0, 100.0),
                doc("sets", "rule sets").kind(Kind::StringArray),
                doc("collision.margin", "metres").range_f64(0.0, 10.0),
                doc("collision.both", "both"),
            ]
        }
        fn check(&self) -> Result<(), String> {
            if self.weights.len() != 2 {
                return Err(format!(
                    "weights: expected 2 values, got {}",
                    self.weights.len()
                ));
            }
            Ok(())
        }
    }

    const YAML: &str = "\
/**:
  ros__parameters:
    use_sim_time: false
demo:
  ros__parameters:
    mode: paper
    steps: 12
    weights: [1.0, 10.0]
    sets: []
    collision:
      margin: 1.0
      both: false
other:
  ros__parameters:
    anything: 1
";

    #[test]
    fn the_schema_comes_from_the_struct_and_the_docs() {
        let s = Schema::of::<Cfg>().unwrap();
        let names: Vec<&str> = s.params.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "collision.both",
                "collision.margin",
                "mode",
                "sets",
                "steps",
                "weights"
            ]
        );
        let m = s.param("collision.margin").unwrap();
        assert_eq!((m.kind, m.default.clone()), (Kind::Double, json!(1.0)));
        assert_eq!(s.param("steps").unwrap().kind, Kind::Integer);
        assert_eq!(s.param("sets").unwrap().kind, Kind::StringArray);
        assert_eq!(s.param("weights").unwrap().kind, Kind::DoubleArray);
    }

    #[test]
    fn values_round_trip_into_the_struct_and_are_checked() {
        let mut v = flatten(&serde_json::to_value(Cfg::default()).unwrap());
        v.insert("collision.margin".into(), json!(2.5));
        v.insert("steps".into(), json!(3));
        let cfg = Cfg::from_values(&v).unwrap();
        assert_eq!(cfg.collision.margin, 2.5);
        assert_eq!(cfg.steps, 3);
        v.insert("weights".into(), json!([1.0]));
        let e = Cfg::from_values(&v).unwrap_err().to_string();
        assert!(e.contains("weights: expected 2 values"), "{e}");
    }

    #[test]
    fn the_yaml_check_finds_every_difference() {
        let s = Schema::of::<Cfg>().unwrap();
        s.check_yaml(YAML, &[]).unwrap();
        let bad = YAML
            .replace("steps: 12", "steps: 13")
            .replace("margin: 1.0", "margn: 1.0")
            .replace("both: false", "both: 0");
        let e = s.check_yaml(&bad, &[]).unwrap_err();
        assert_eq!(e.len(), 4, "{e:?}");
        assert!(
            e[0].starts_with("collision.both: the file gives 0"),
            "{e:?}"
        );
        assert!(e[1].starts_with("collision.margin: missing"), "{e:?}");
        assert!(
            e[2].starts_with("steps: the file gives 13, expected 12"),
            "{e:?}"
        );
        assert!(
            e[3].starts_with("collision.margn: not a parameter"),
            "{e:?}"
        );
        // an integer where the schema has a double is a type difference
        let e = s
            .check_yaml(&YAML.replace("margin: 1.0", "margin: 1"), &[])
            .unwrap_err();
        assert!(e[0].contains("type is double"), "{e:?}");
        // a listed override must be given exactly
        s.check_yaml(
            &YAML.replace("steps: 12", "steps: 13"),
            &[("steps", json!(13))],
        )
        .unwrap();
        assert!(s.check_yaml(YAML, &[("steps", json!(13))]).is_err());
        assert!(s.check_yaml("x: 1", &[]).unwrap_err()[0].contains("no section demo"));
    }

    #[test]
    fn schema_mistakes_are_reported() {
        #[derive(Serialize, Deserialize, Default)]
        struct Missing {
            a: f64,
            b: Vec<f64>,
        }
        impl NodeParams for Missing {
            const NODE: &'static str = "m";
            fn docs() -> Vec<Doc> {
                vec![doc("a", "a"), doc("c", "c")]
            }
        }
        assert_eq!(
            Schema::of::<Missing>().unwrap_err(),
            SchemaError::UnknownDoc { name: "c".into() }
        );
        #[derive(Serialize, Deserialize, Default)]
        struct Untyped {
            b: Vec<f64>,
        }
        impl NodeParams for Untyped {
            const NODE: &'static str = "u";
            fn docs() -> Vec<Doc> {
                vec![doc("b", "b")]
            }
        }
        assert!(matches!(
            Schema::of::<Untyped>(),
            Err(SchemaError::NoType { .. })
        ));
        #[derive(Serialize, Deserialize, Default)]
        struct OutOfRange {
            n: i64,
        }
        impl NodeParams for OutOfRange {
            const NODE: &'static str = "o";
            fn docs() -> Vec<Doc> {
                vec![doc("n", "n").range_i64(1, 3)]
            }
        }
        assert!(matches!(
            Schema::of::<OutOfRange>(),
            Err(SchemaError::BadDefault { .. })
        ));
    }

    #[test]
    fn the_table_shows_types_defaults_and_ranges() {
        let t = Schema::of::<Cfg>().unwrap().markdown_table();
        assert!(
            t.contains("| `collision.margin` | double | `1.0` | [0, 10] | metres |"),
            "{t}"
        );
        assert!(
            t.contains("| `mode` | string | `paper` | paper, rep103 | text frame |"),
            "{t}"
        );
        assert!(
            t.contains("| `weights` | double[] | `[1.0, 10.0]` |"),
            "{t}"
        );
    }
}
