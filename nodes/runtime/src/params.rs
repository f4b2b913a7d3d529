//! Typed, validated node parameters.
//!
//! A node declares its parameters once, in a [`ParamSchema`] (name, default, range,
//! description). [`Params::new`] applies the values from `--params-file` / `-p` to that
//! schema and fails at start-up, naming the parameter, when a value has the wrong type
//! or is out of range. Later changes (from `ros2 param set`) go through the same checks.
//!
//! ```
//! use agent_driver_runtime::params::{ParamSchema, ParamSpec, Params};
//! use agent_driver_runtime::value::ParamValue;
//! use std::collections::BTreeMap;
//!
//! let schema = ParamSchema::new()
//!     .param(ParamSpec::new("alpha", 0.5).range_f64(0.0, 1.0).description("blend factor"))
//!     .param(ParamSpec::new("model", "qwen"));
//! let mut given = BTreeMap::new();
//! given.insert("alpha".to_owned(), (ParamValue::Double(0.25), agent_driver_runtime::args::ParamOrigin::CommandLine));
//! let params = Params::new(schema, &given).unwrap();
//! assert_eq!(params.get::<f64>("alpha").unwrap(), 0.25);
//! assert_eq!(params.get::<String>("model").unwrap(), "qwen");
//! assert!(params.set("alpha", ParamValue::Double(2.0)).unwrap_err().to_string().contains("alpha"));
//! ```

use agent_driver_interfaces::sync::RwLockExt;
use std::collections::BTreeMap;
use std::fmt;
use std::sync::{Arc, RwLock};

use thiserror::Error;
use tokio::sync::watch;

use crate::args::{validate_param_name, ParamOrigin};
use crate::paths::{PackageDirs, PathBase, PathError};
use crate::value::{ParamType, ParamValue};
use agent_driver_params::NodeParams;

/// A parameter problem; every variant names the parameter.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ParamError {
    /// No parameter of this name is declared.
    #[error("parameter {name:?} is not declared")]
    Unknown {
        /// The parameter.
        name: String,
    },
    /// The value has another type than the declared one.
    #[error("parameter {name:?}{origin}: expected {expected}, got {got}")]
    WrongType {
        /// The parameter.
        name: String,
        /// The declared type.
        expected: ParamType,
        /// The given value's type.
        got: ParamType,
        /// Where the value came from (`" (from ...)"` or empty).
        origin: String,
    },
    /// The value is outside the declared range.
    #[error("parameter {name:?}{origin}: value {value} is out of range {range}")]
    OutOfRange {
        /// The parameter.
        name: String,
        /// The rejected value.
        value: String,
        /// The declared range.
        range: String,
        /// Where the value came from.
        origin: String,
    },
    /// The node's own validator refused the value.
    #[error("parameter {name:?}{origin}: {reason}")]
    Invalid {
        /// The parameter.
        name: String,
        /// Why.
        reason: String,
        /// Where the value came from.
        origin: String,
    },
    /// A read-only parameter can only be set at start-up.
    #[error("parameter {name:?} is read-only")]
    ReadOnly {
        /// The parameter.
        name: String,
    },
    /// A parameter declared without a default got no value.
    #[error("parameter {name:?} ({expected}) is required but was not given")]
    Missing {
        /// The parameter.
        name: String,
        /// Its declared type.
        expected: ParamType,
    },
    /// The stored value cannot be read as the Rust type asked for.
    #[error("parameter {name:?}: {reason}")]
    Conversion {
        /// The parameter.
        name: String,
        /// Why.
        reason: String,
    },
    /// A path parameter was not given and its default cannot be placed.
    #[error("parameter {name:?} was not given and has no default here: {source}; give it (-p {name}:=PATH)")]
    PathDefault {
        /// The parameter.
        name: String,
        /// Why the base directory is unknown.
        source: PathError,
    },
    /// The node's own section of a parameter file gives a name the node does not
    /// declare (a typo, or a renamed parameter): start-up fails, as with Autoware's
    /// `additionalProperties: false`. Wildcard sections (`/**:`) only warn.
    #[error("parameter {name:?} (from {origin}) is not a parameter of this node{hint}")]
    Undeclared {
        /// The given name.
        name: String,
        /// Where it came from.
        origin: ParamOrigin,
        /// `"; did you mean ..."` or empty.
        hint: String,
    },
    /// The values do not make the node's config struct ([`NodeParams::check`] refused
    /// them, or serde did).
    #[error("{0}")]
    Config(String),
    /// The schema itself is wrong (a programming error in the node).
    #[error("parameter schema, {name:?}: {reason}")]
    Schema {
        /// The parameter.
        name: String,
        /// Why.
        reason: String,
    },
}

/// An allowed range, as `rcl_interfaces/msg/{Integer,FloatingPoint}Range` describe it.
/// For arrays it applies to every element.
#[derive(Clone, Debug, PartialEq)]
pub enum Range {
    /// Integers `from..=to`; with `step > 0` only `from + k * step` (and `to`).
    Integer {
        /// Lowest allowed value.
        from: i64,
        /// Highest allowed value.
        to: i64,
        /// 0 for any value.
        step: u64,
    },
    /// Doubles `from..=to`; with `step > 0` only `from + k * step` (and `to`).
    Double {
        /// Lowest allowed value.
        from: f64,
        /// Highest allowed value.
        to: f64,
        /// 0 for any value.
        step: f64,
    },
}

impl fmt::Display for Range {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Range::Integer { from, to, step } if *step > 0 => {
                write!(f, "[{from}, {to}] step {step}")
            }
            Range::Integer { from, to, .. } => write!(f, "[{from}, {to}]"),
            Range::Double { from, to, step } if *step > 0.0 => {
                write!(f, "[{from}, {to}] step {step}")
            }
            Range::Double { from, to, .. } => write!(f, "[{from}, {to}]"),
        }
    }
}

impl Range {
    fn contains_i64(&self, v: i64) -> bool {
        match *self {
            Range::Integer { from, to, step } => {
                v >= from && v <= to && (step == 0 || v == to || (v - from) as u64 % step == 0)
            }
            Range::Double { .. } => self.contains_f64(v as f64),
        }
    }

    fn contains_f64(&self, v: f64) -> bool {
        match *self {
            Range::Double { from, to, step } => {
                if !(v >= from && v <= to) {
                    return false;
                }
                if step <= 0.0 || (v - to).abs() <= 1e-9 * to.abs().max(1.0) {
                    return true;
                }
                let k = ((v - from) / step).round();
                (from + k * step - v).abs() <= 1e-9 * v.abs().max(1.0)
            }
            Range::Integer { from, to, .. } => v >= from as f64 && v <= to as f64,
        }
    }

    fn check(&self, v: &ParamValue) -> bool {
        match v {
            ParamValue::Integer(i) => self.contains_i64(*i),
            ParamValue::Double(d) => self.contains_f64(*d),
            ParamValue::IntegerArray(a) => a.iter().all(|i| self.contains_i64(*i)),
            ParamValue::DoubleArray(a) => a.iter().all(|d| self.contains_f64(*d)),
            ParamValue::ByteArray(a) => a.iter().all(|b| self.contains_i64((*b).into())),
            _ => true,
        }
    }
}

/// A node-specific check on a value; `Err` carries the reason shown to the user.
pub type Validator = Arc<dyn Fn(&ParamValue) -> Result<(), String> + Send + Sync>;

/// One declared parameter.
#[derive(Clone)]
pub struct ParamSpec {
    name: String,
    ptype: ParamType,
    default: Option<ParamValue>,
    description: String,
    constraints: String,
    read_only: bool,
    range: Option<Range>,
    validator: Option<Validator>,
    path_base: Option<PathBase>,
}

impl fmt::Debug for ParamSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ParamSpec")
            .field("name", &self.name)
            .field("type", &self.ptype)
            .field("default", &self.default)
            .field("range", &self.range)
            .field("read_only", &self.read_only)
            .field("path_base", &self.path_base)
            .finish_non_exhaustive()
    }
}

impl ParamSpec {
    /// A parameter whose type is that of its default value.
    pub fn new(name: &str, default: impl Into<ParamValue>) -> ParamSpec {
        let default = default.into();
        ParamSpec {
            name: name.to_owned(),
            ptype: default.param_type(),
            default: Some(default),
            description: String::new(),
            constraints: String::new(),
            read_only: false,
            range: None,
            validator: None,
            path_base: None,
        }
    }

    /// A parameter with no default: start-up fails unless a value is given.
    pub fn required(name: &str, ptype: ParamType) -> ParamSpec {
        ParamSpec {
            default: None,
            ptype,
            ..ParamSpec::new(name, ParamValue::NotSet)
        }
    }

    /// Text shown by `ros2 param describe`.
    pub fn description(mut self, text: &str) -> Self {
        self.description = text.to_owned();
        self
    }

    /// Free-text constraints shown by `ros2 param describe` (ranges are added to it).
    pub fn constraints(mut self, text: &str) -> Self {
        self.constraints = text.to_owned();
        self
    }

    /// Only settable at start-up (files, `-p`), not by `ros2 param set`.
    pub fn read_only(mut self) -> Self {
        self.read_only = true;
        self
    }

    /// Allowed integer range `from..=to`.
    pub fn range_i64(mut self, from: i64, to: i64) -> Self {
        self.range = Some(Range::Integer { from, to, step: 0 });
        self
    }

    /// Allowed double range `from..=to`.
    pub fn range_f64(mut self, from: f64, to: f64) -> Self {
        self.range = Some(Range::Double {
            from,
            to,
            step: 0.0,
        });
        self
    }

    /// Any [`Range`], with a step.
    pub fn range(mut self, range: Range) -> Self {
        self.range = Some(range);
        self
    }

    /// A node-specific check, run after the type and range checks.
    pub fn validate(
        mut self,
        f: impl Fn(&ParamValue) -> Result<(), String> + Send + Sync + 'static,
    ) -> Self {
        self.validator = Some(Arc::new(f));
        self
    }

    /// Makes this string parameter's default a path relative to `base` (the package's
    /// share directory, or its state directory under `$ROS_HOME`): when the node starts
    /// without a value for it, the value becomes that absolute path (see
    /// [`crate::paths`]). A given value is taken as it is, a relative one relative to
    /// the working directory.
    pub fn path_default(mut self, base: PathBase) -> Self {
        self.path_base = Some(base);
        self
    }

    /// The base a relative default is resolved against, if this is a path parameter.
    pub fn path_base(&self) -> Option<PathBase> {
        self.path_base
    }

    /// Restricts a string parameter to one of `choices`.
    pub fn one_of(self, choices: &[&str]) -> Self {
        let list: Vec<String> = choices.iter().map(|s| (*s).to_owned()).collect();
        let text = format!("one of: {}", list.join(", "));
        let mut s = self.validate(move |v| match v {
            ParamValue::String(s) if list.iter().any(|c| c == s) => Ok(()),
            other => Err(format!("{other} is not one of {}", list.join(", "))),
        });
        if s.constraints.is_empty() {
            s.constraints = text;
        }
        s
    }

    /// The parameter's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The declared type.
    pub fn param_type(&self) -> ParamType {
        self.ptype
    }

    fn origin_text(origin: Option<&ParamOrigin>) -> String {
        origin.map(|o| format!(" (from {o})")).unwrap_or_default()
    }

    /// Type-checks (with [`ParamValue::coerce_to`]), range-checks and validates a value,
    /// returning the value as stored.
    pub fn check(
        &self,
        value: &ParamValue,
        origin: Option<&ParamOrigin>,
    ) -> Result<ParamValue, ParamError> {
        let origin_s = Self::origin_text(origin);
        let v = value
            .coerce_to(self.ptype)
            .ok_or_else(|| ParamError::WrongType {
                name: self.name.clone(),
                expected: self.ptype,
                got: value.param_type(),
                origin: origin_s.clone(),
            })?;
        if let ParamValue::Double(d) = v {
            if d.is_nan() && self.range.is_some() {
                return Err(ParamError::OutOfRange {
                    name: self.name.clone(),
                    value: "NaN".into(),
                    range: self
                        .range
                        .as_ref()
                        .map(ToString::to_string)
                        .unwrap_or_default(),
                    origin: origin_s,
                });
            }
        }
        if let Some(r) = &self.range {
            if !r.check(&v) {
                return Err(ParamError::OutOfRange {
                    name: self.name.clone(),
                    value: v.to_string(),
                    range: r.to_string(),
                    origin: origin_s,
                });
            }
        }
        if let Some(f) = &self.validator {
            f(&v).map_err(|reason| ParamError::Invalid {
                name: self.name.clone(),
                reason,
                origin: origin_s,
            })?;
        }
        Ok(v)
    }

    /// What `ros2 param describe` shows.
    pub fn descriptor(&self) -> ParamDescriptor {
        let mut constraints = self.constraints.clone();
        if let Some(r) = &self.range {
            if !constraints.is_empty() {
                constraints.push_str("; ");
            }
            constraints.push_str(&format!("range {r}"));
        }
        ParamDescriptor {
            name: self.name.clone(),
            ptype: self.ptype,
            description: self.description.clone(),
            additional_constraints: constraints,
            read_only: self.read_only,
            range: self.range.clone(),
        }
    }
}

/// The description of one parameter (the Rust view of `rcl_interfaces/msg/ParameterDescriptor`).
#[derive(Clone, Debug, PartialEq)]
pub struct ParamDescriptor {
    /// Name.
    pub name: String,
    /// Type.
    pub ptype: ParamType,
    /// Description.
    pub description: String,
    /// Free-text constraints, ranges included.
    pub additional_constraints: String,
    /// Read-only after start-up.
    pub read_only: bool,
    /// Allowed range.
    pub range: Option<Range>,
}

/// The parameters a node declares.
#[derive(Clone, Debug, Default)]
pub struct ParamSchema {
    specs: Vec<ParamSpec>,
}

impl ParamSchema {
    /// An empty schema.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a parameter.
    pub fn param(mut self, spec: ParamSpec) -> Self {
        self.specs.push(spec);
        self
    }

    /// Adds a parameter unless one of that name is declared already.
    pub fn param_if_absent(mut self, spec: ParamSpec) -> Self {
        if !self.specs.iter().any(|s| s.name == spec.name) {
            self.specs.push(spec);
        }
        self
    }

    /// The declared parameters, in declaration order.
    pub fn specs(&self) -> &[ParamSpec] {
        &self.specs
    }

    /// Whether a parameter has a [`ParamSpec::path_default`].
    pub fn has_path_defaults(&self) -> bool {
        self.specs.iter().any(|s| s.path_base.is_some())
    }

    /// Replaces the default of every [`ParamSpec::path_default`] parameter that is not
    /// in `given` by the absolute path `dirs` resolve it to. Fails, naming the
    /// parameter, when the base directory is unknown; given parameters need no base.
    pub fn resolve_path_defaults(
        mut self,
        given: &BTreeMap<String, (ParamValue, ParamOrigin)>,
        dirs: &PackageDirs,
    ) -> Result<ParamSchema, ParamError> {
        for spec in &mut self.specs {
            let Some(base) = spec.path_base else { continue };
            if given.contains_key(&spec.name) {
                continue;
            }
            let Some(ParamValue::String(rel)) = &spec.default else {
                return Err(ParamError::Schema {
                    name: spec.name.clone(),
                    reason: "a path default must be a string".into(),
                });
            };
            let path = dirs
                .resolve(base, rel)
                .map_err(|source| ParamError::PathDefault {
                    name: spec.name.clone(),
                    source,
                })?;
            let path = path.to_string_lossy().into_owned();
            tracing::debug!(parameter = %spec.name, %path, "default relative to {base}");
            spec.default = Some(ParamValue::String(path));
        }
        Ok(self)
    }
}

impl ParamSchema {
    /// The declarations of a schema made from a node's config struct
    /// (`agent_driver_params`): names, types, defaults, ranges, choices, descriptions.
    pub fn from_schema(schema: &agent_driver_params::Schema) -> Result<ParamSchema, ParamError> {
        let mut out = ParamSchema::new();
        for p in &schema.params {
            out = out.param(ParamSpec::from_param(p)?);
        }
        Ok(out)
    }

    /// [`ParamSchema::from_schema`] of `T`'s schema.
    pub fn of<T: NodeParams>() -> Result<ParamSchema, ParamError> {
        let schema = agent_driver_params::Schema::of::<T>().map_err(|e| ParamError::Schema {
            name: T::NODE.to_owned(),
            reason: e.to_string(),
        })?;
        ParamSchema::from_schema(&schema)
    }
}

impl ParamSpec {
    /// The declaration of one schema parameter.
    pub fn from_param(p: &agent_driver_params::Param) -> Result<ParamSpec, ParamError> {
        let default =
            ParamValue::from_json(&p.default, p.kind).ok_or_else(|| ParamError::Schema {
                name: p.name.clone(),
                reason: format!("the default {} is no {}", p.default, p.kind),
            })?;
        let mut spec = ParamSpec::new(&p.name, default).description(&p.description);
        match p.range {
            Some(agent_driver_params::Range::Integer { from, to }) => {
                spec = spec.range_i64(from, to)
            }
            Some(agent_driver_params::Range::Double { from, to }) => {
                spec = spec.range_f64(from, to)
            }
            None => {}
        }
        if !p.choices.is_empty() {
            let choices: Vec<&str> = p.choices.iter().map(String::as_str).collect();
            spec = spec.one_of(&choices);
        }
        if p.read_only {
            spec = spec.read_only();
        }
        match p.path {
            Some(agent_driver_params::PathDefault::Share) => {
                spec = spec.path_default(PathBase::Share)
            }
            Some(agent_driver_params::PathDefault::State) => {
                spec = spec.path_default(PathBase::State)
            }
            None => {}
        }
        Ok(spec)
    }
}

/// The node's config struct `T` from its current parameter values (the ones `T`'s
/// schema names; others, such as `use_sim_time` or an `llm.*` section, are left out).
pub fn config<T: NodeParams>(params: &Params) -> Result<T, ParamError> {
    let schema = agent_driver_params::Schema::of::<T>().map_err(|e| ParamError::Schema {
        name: T::NODE.to_owned(),
        reason: e.to_string(),
    })?;
    let mut values = BTreeMap::new();
    for p in &schema.params {
        let v = params.value(&p.name).ok_or_else(|| ParamError::Unknown {
            name: p.name.clone(),
        })?;
        values.insert(p.name.clone(), v.to_json());
    }
    T::from_values(&values).map_err(|e| ParamError::Config(e.to_string()))
}

/// The declared name nearest to `name` (edit distance at most a third of its length),
/// for the hint of [`ParamError::Undeclared`].
fn closest<'a>(name: &str, names: impl Iterator<Item = &'a String>) -> Option<&'a String> {
    fn distance(a: &str, b: &str) -> usize {
        let b: Vec<char> = b.chars().collect();
        let mut row: Vec<usize> = (0..=b.len()).collect();
        for (i, ca) in a.chars().enumerate() {
            let mut prev = row[0];
            row[0] = i + 1;
            for (j, cb) in b.iter().enumerate() {
                let cur = row[j + 1];
                row[j + 1] = (prev + usize::from(ca != *cb)).min(row[j] + 1).min(cur + 1);
                prev = cur;
            }
        }
        row[b.len()]
    }
    names
        .map(|n| (distance(name, n), n))
        .filter(|(d, _)| *d <= name.len().div_ceil(3))
        .min_by_key(|(d, _)| *d)
        .map(|(_, n)| n)
}

struct Entry {
    spec: ParamSpec,
    value: ParamValue,
    /// The value is the declared default: none was given and none was set since.
    from_default: bool,
}

/// A node's parameter values: a cheap-to-clone handle shared by the node's code and its
/// parameter services.
#[derive(Clone)]
pub struct Params {
    entries: Arc<RwLock<BTreeMap<String, Entry>>>,
    changes: Arc<watch::Sender<u64>>,
}

impl fmt::Debug for Params {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let map = self.read();
        f.debug_map()
            .entries(map.iter().map(|(k, e)| (k, &e.value)))
            .finish()
    }
}

/// Conversion from a stored value to a Rust type, for [`Params::get`].
pub trait FromParam: Sized {
    /// Converts, or says why not.
    fn from_param(v: &ParamValue) -> Result<Self, String>;
}

fn mismatch<T>(want: &str, v: &ParamValue) -> Result<T, String> {
    Err(format!(
        "is a {} ({v}), cannot be read as {want}",
        v.param_type()
    ))
}

macro_rules! from_param_int {
    ($($t:ty),*) => {$(
        impl FromParam for $t {
            fn from_param(v: &ParamValue) -> Result<Self, String> {
                match v {
                    ParamValue::Integer(i) => <$t>::try_from(*i)
                        .map_err(|_| format!("value {i} does not fit in {}", stringify!($t))),
                    other => mismatch(stringify!($t), other),
                }
            }
        }
    )*};
}
from_param_int!(i64, i32, u32, u64, usize, u16, u8);

impl FromParam for f64 {
    fn from_param(v: &ParamValue) -> Result<Self, String> {
        match v {
            ParamValue::Double(d) => Ok(*d),
            ParamValue::Integer(i) => Ok(*i as f64),
            other => mismatch("f64", other),
        }
    }
}
impl FromParam for f32 {
    fn from_param(v: &ParamValue) -> Result<Self, String> {
        f64::from_param(v).map(|d| d as f32)
    }
}
impl FromParam for bool {
    fn from_param(v: &ParamValue) -> Result<Self, String> {
        match v {
            ParamValue::Bool(b) => Ok(*b),
            other => mismatch("bool", other),
        }
    }
}
impl FromParam for String {
    fn from_param(v: &ParamValue) -> Result<Self, String> {
        match v {
            ParamValue::String(s) => Ok(s.clone()),
            other => mismatch("String", other),
        }
    }
}
impl FromParam for Vec<bool> {
    fn from_param(v: &ParamValue) -> Result<Self, String> {
        match v {
            ParamValue::BoolArray(a) => Ok(a.clone()),
            other if other.is_empty_array() => Ok(Vec::new()),
            other => mismatch("Vec<bool>", other),
        }
    }
}
impl FromParam for Vec<i64> {
    fn from_param(v: &ParamValue) -> Result<Self, String> {
        match v {
            ParamValue::IntegerArray(a) => Ok(a.clone()),
            other if other.is_empty_array() => Ok(Vec::new()),
            other => mismatch("Vec<i64>", other),
        }
    }
}
impl FromParam for Vec<f64> {
    fn from_param(v: &ParamValue) -> Result<Self, String> {
        match v {
            ParamValue::DoubleArray(a) => Ok(a.clone()),
            ParamValue::IntegerArray(a) => Ok(a.iter().map(|i| *i as f64).collect()),
            other if other.is_empty_array() => Ok(Vec::new()),
            other => mismatch("Vec<f64>", other),
        }
    }
}
impl FromParam for Vec<String> {
    fn from_param(v: &ParamValue) -> Result<Self, String> {
        match v {
            ParamValue::StringArray(a) => Ok(a.clone()),
            other if other.is_empty_array() => Ok(Vec::new()),
            other => mismatch("Vec<String>", other),
        }
    }
}
impl FromParam for Vec<u8> {
    fn from_param(v: &ParamValue) -> Result<Self, String> {
        match v {
            ParamValue::ByteArray(a) => Ok(a.clone()),
            other if other.is_empty_array() => Ok(Vec::new()),
            other => mismatch("Vec<u8>", other),
        }
    }
}
impl FromParam for ParamValue {
    fn from_param(v: &ParamValue) -> Result<Self, String> {
        Ok(v.clone())
    }
}

impl Params {
    /// Builds the store from a schema and the values given for this node
    /// ([`crate::args::RosArgs::params_for`]). A value for an undeclared name from the
    /// node's own section of a parameter file is an error ([`ParamError::Undeclared`]);
    /// from a wildcard section or `-p` it is ignored with a warning (as rclcpp does
    /// without `allow_undeclared_parameters`).
    pub fn new(
        schema: ParamSchema,
        given: &BTreeMap<String, (ParamValue, ParamOrigin)>,
    ) -> Result<Params, ParamError> {
        let mut entries = BTreeMap::new();
        for spec in schema.specs {
            validate_param_name(&spec.name).map_err(|reason| ParamError::Schema {
                name: spec.name.clone(),
                reason,
            })?;
            if entries.contains_key(&spec.name) {
                return Err(ParamError::Schema {
                    name: spec.name.clone(),
                    reason: "declared twice".into(),
                });
            }
            if spec.ptype == ParamType::NotSet {
                return Err(ParamError::Schema {
                    name: spec.name.clone(),
                    reason: "a parameter needs a type".into(),
                });
            }
            let value = match (given.get(&spec.name), &spec.default) {
                (Some((v, origin)), _) => spec.check(v, Some(origin))?,
                (None, Some(default)) => {
                    spec.check(default, None).map_err(|e| ParamError::Schema {
                        name: spec.name.clone(),
                        reason: format!("the default is invalid: {e}"),
                    })?
                }
                (None, None) => {
                    return Err(ParamError::Missing {
                        name: spec.name.clone(),
                        expected: spec.ptype,
                    })
                }
            };
            let from_default = !given.contains_key(&spec.name);
            entries.insert(
                spec.name.clone(),
                Entry {
                    spec,
                    value,
                    from_default,
                },
            );
        }
        for (name, (_, origin)) in given {
            if entries.contains_key(name) {
                continue;
            }
            if let ParamOrigin::NodeFile(_) = origin {
                return Err(ParamError::Undeclared {
                    name: name.clone(),
                    origin: origin.clone(),
                    hint: closest(name, entries.keys())
                        .map(|c| format!("; did you mean {c:?}?"))
                        .unwrap_or_default(),
                });
            }
            tracing::warn!(parameter = %name, "ignoring undeclared parameter (from {origin})");
        }
        Ok(Params {
            entries: Arc::new(RwLock::new(entries)),
            changes: Arc::new(watch::channel(0).0),
        })
    }

    fn read(&self) -> std::sync::RwLockReadGuard<'_, BTreeMap<String, Entry>> {
        // A panic while holding the lock cannot leave an entry half-written, so the data
        // behind a poisoned lock is still consistent.
        self.entries.read_or_recover()
    }

    fn write(&self) -> std::sync::RwLockWriteGuard<'_, BTreeMap<String, Entry>> {
        self.entries.write_or_recover()
    }

    /// The value of `name` as `T` (`get::<f64>("alpha")`).
    pub fn get<T: FromParam>(&self, name: &str) -> Result<T, ParamError> {
        let map = self.read();
        let e = map.get(name).ok_or_else(|| ParamError::Unknown {
            name: name.to_owned(),
        })?;
        T::from_param(&e.value).map_err(|reason| ParamError::Conversion {
            name: name.to_owned(),
            reason,
        })
    }

    /// The raw value, `None` if not declared.
    pub fn value(&self, name: &str) -> Option<ParamValue> {
        self.read().get(name).map(|e| e.value.clone())
    }

    /// Whether `name` holds its declared default: no params file or `-p` gave it and no
    /// `ros2 param set` changed it (`false` when not declared).
    pub fn is_default(&self, name: &str) -> bool {
        self.read().get(name).is_some_and(|e| e.from_default)
    }

    /// Whether `name` is declared.
    pub fn has(&self, name: &str) -> bool {
        self.read().contains_key(name)
    }

    /// All declared names, sorted.
    pub fn names(&self) -> Vec<String> {
        self.read().keys().cloned().collect()
    }

    /// The descriptor of `name`, `None` if not declared.
    pub fn describe(&self, name: &str) -> Option<ParamDescriptor> {
        self.read().get(name).map(|e| e.spec.descriptor())
    }

    /// The declared type of `name`, `NotSet` if not declared.
    pub fn param_type(&self, name: &str) -> ParamType {
        self.read()
            .get(name)
            .map_or(ParamType::NotSet, |e| e.spec.ptype)
    }

    fn check_set(
        map: &BTreeMap<String, Entry>,
        name: &str,
        value: &ParamValue,
    ) -> Result<ParamValue, ParamError> {
        let e = map.get(name).ok_or_else(|| ParamError::Unknown {
            name: name.to_owned(),
        })?;
        if e.spec.read_only {
            return Err(ParamError::ReadOnly {
                name: name.to_owned(),
            });
        }
        if value.param_type() == ParamType::NotSet {
            return Err(ParamError::Invalid {
                name: name.to_owned(),
                reason: "cannot undeclare a declared parameter".into(),
                origin: String::new(),
            });
        }
        e.spec.check(value, None)
    }

    /// Sets one parameter at run time (type, range, validator and read-only checked).
    pub fn set(&self, name: &str, value: ParamValue) -> Result<(), ParamError> {
        let changed = {
            let mut map = self.write();
            let v = Self::check_set(&map, name, &value)?;
            let e = map.get_mut(name).expect("checked above");
            let changed = e.value != v;
            e.value = v;
            e.from_default = false;
            changed
        };
        if changed {
            self.changes.send_modify(|n| *n += 1);
        }
        Ok(())
    }

    /// Sets several parameters, all or none.
    pub fn set_atomically(&self, values: Vec<(String, ParamValue)>) -> Result<(), ParamError> {
        let changed = {
            let mut map = self.write();
            let mut checked = Vec::with_capacity(values.len());
            for (name, value) in &values {
                checked.push((name.clone(), Self::check_set(&map, name, value)?));
            }
            let mut changed = false;
            for (name, v) in checked {
                let e = map.get_mut(&name).expect("checked above");
                changed |= e.value != v;
                e.value = v;
                e.from_default = false;
            }
            changed
        };
        if changed {
            self.changes.send_modify(|n| *n += 1);
        }
        Ok(())
    }

    /// A receiver whose value changes after every successful change of any parameter,
    /// for nodes that react to `ros2 param set`.
    pub fn subscribe(&self) -> watch::Receiver<u64> {
        self.changes.subscribe()
    }

    /// `rcl_interfaces/srv/ListParameters` semantics (as rclcpp): names under any of
    /// `prefixes` (all names when empty) at most `depth` levels below the prefix
    /// (`0` = any depth), plus the distinct `a.b` prefixes of the names returned.
    pub fn list(&self, prefixes: &[String], depth: u64) -> (Vec<String>, Vec<String>) {
        let within = |rest: &str| depth == 0 || (rest.matches('.').count() as u64) < depth;
        let mut names = Vec::new();
        let mut found_prefixes: Vec<String> = Vec::new();
        for name in self.read().keys() {
            let selected = if prefixes.is_empty() {
                within(name)
            } else {
                prefixes.iter().any(|p| {
                    name == p
                        || name
                            .strip_prefix(p.as_str())
                            .and_then(|r| r.strip_prefix('.'))
                            .is_some_and(within)
                })
            };
            if selected {
                names.push(name.clone());
                if let Some((pre, _)) = name.rsplit_once('.') {
                    if !found_prefixes.iter().any(|p| p == pre) {
                        found_prefixes.push(pre.to_owned());
                    }
                }
            }
        }
        (names, found_prefixes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn schema() -> ParamSchema {
        ParamSchema::new()
            .param(ParamSpec::new("alpha", 0.5).range_f64(0.0, 1.0))
            .param(ParamSpec::new("rate_hz", 2_i64).range_i64(1, 100))
            .param(ParamSpec::new("model", "qwen").one_of(&["qwen", "llama"]))
            .param(ParamSpec::new("llm.timeout_s", 30.0).description("per call"))
            .param(ParamSpec::new("llm.retry.count", 2_i64))
            .param(ParamSpec::new("weights", vec![1.0, 2.0]).range_f64(0.0, 10.0))
            .param(ParamSpec::new("frame_id", "base_link").read_only())
    }

    fn given(items: &[(&str, ParamValue)]) -> BTreeMap<String, (ParamValue, ParamOrigin)> {
        items
            .iter()
            .map(|(k, v)| {
                (
                    (*k).to_owned(),
                    (v.clone(), ParamOrigin::File(PathBuf::from("planner.yaml"))),
                )
            })
            .collect()
    }

    #[test]
    fn defaults_and_given_values_are_typed() {
        let p = Params::new(
            schema(),
            &given(&[
                ("rate_hz", ParamValue::Integer(10)),
                ("alpha", ParamValue::Integer(1)),
                ("weights", ParamValue::StringArray(vec![])),
            ]),
        )
        .unwrap();
        assert_eq!(p.get::<i64>("rate_hz").unwrap(), 10);
        assert_eq!(p.get::<u32>("rate_hz").unwrap(), 10);
        // An integer given for a double parameter is widened.
        assert_eq!(p.value("alpha"), Some(ParamValue::Double(1.0)));
        assert_eq!(p.get::<Vec<f64>>("weights").unwrap(), Vec::<f64>::new());
        assert_eq!(p.get::<f64>("llm.timeout_s").unwrap(), 30.0);
        assert_eq!(p.get::<String>("model").unwrap(), "qwen");
    }

    #[test]
    fn startup_errors_name_the_parameter_and_the_source() {
        let e = Params::new(
            schema(),
            &given(&[("alpha", ParamValue::String("x".into()))]),
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "parameter \"alpha\" (from parameter file planner.yaml): expected double, got string"
        );
        let e = Params::new(schema(), &given(&[("rate_hz", ParamValue::Integer(0))])).unwrap_err();
        assert!(matches!(e, ParamError::OutOfRange { ref name, .. } if name == "rate_hz"));
        assert!(e.to_string().contains("[1, 100]"), "{e}");
        let e = Params::new(
            schema(),
            &given(&[("weights", ParamValue::DoubleArray(vec![1.0, 11.0]))]),
        )
        .unwrap_err();
        assert!(e.to_string().contains("weights"), "{e}");
        let e = Params::new(
            schema(),
            &given(&[("model", ParamValue::String("gpt".into()))]),
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("model") && e.to_string().contains("llama"),
            "{e}"
        );
        let e = Params::new(
            ParamSchema::new().param(ParamSpec::required("api_key", ParamType::String)),
            &BTreeMap::new(),
        )
        .unwrap_err();
        assert_eq!(
            e,
            ParamError::Missing {
                name: "api_key".into(),
                expected: ParamType::String
            }
        );
    }

    fn path_schema() -> ParamSchema {
        ParamSchema::new()
            .param(
                ParamSpec::new("rules_dir", "params/commonsense")
                    .path_default(PathBase::Share)
                    .read_only(),
            )
            .param(ParamSpec::new("store", "experience.sqlite").path_default(PathBase::State))
            .param(ParamSpec::new("abs", "/etc/x").path_default(PathBase::Share))
            .param(ParamSpec::new("plain", "relative/stays"))
    }

    #[test]
    fn path_defaults_resolve_against_their_base_and_given_values_stay_as_given() {
        let dirs = PackageDirs::fixed("/opt/ros/share/agent_driver", "/home/u/.ros/agent_driver");
        let given = given(&[("store", ParamValue::String("mine.sqlite".into()))]);
        let schema = path_schema().resolve_path_defaults(&given, &dirs).unwrap();
        let p = Params::new(schema, &given).unwrap();
        assert_eq!(
            p.get::<String>("rules_dir").unwrap(),
            "/opt/ros/share/agent_driver/params/commonsense"
        );
        // explicitly given: relative to the working directory, as the user wrote it
        assert_eq!(p.get::<String>("store").unwrap(), "mine.sqlite");
        assert_eq!(p.get::<String>("abs").unwrap(), "/etc/x");
        assert_eq!(p.get::<String>("plain").unwrap(), "relative/stays");
        assert!(p.is_default("rules_dir") && !p.is_default("store"));

        let p = Params::new(
            path_schema()
                .resolve_path_defaults(&BTreeMap::new(), &dirs)
                .unwrap(),
            &BTreeMap::new(),
        )
        .unwrap();
        assert_eq!(
            p.get::<String>("store").unwrap(),
            "/home/u/.ros/agent_driver/experience.sqlite"
        );
        assert!(p.is_default("store"));
        assert!(!p.is_default("undeclared"));
        // a change at run time is no longer the default
        p.set("store", ParamValue::String("/tmp/other.sqlite".into()))
            .unwrap();
        assert!(!p.is_default("store"));
    }

    #[test]
    fn a_path_default_without_its_base_fails_only_when_it_is_needed() {
        let dirs = PackageDirs::locate(None, |_| None);
        let e = path_schema()
            .resolve_path_defaults(&BTreeMap::new(), &dirs)
            .unwrap_err();
        assert!(matches!(e, ParamError::PathDefault { ref name, .. } if name == "rules_dir"));
        let text = e.to_string();
        assert!(
            text.contains("rules_dir") && text.contains("-p rules_dir:=PATH"),
            "{text}"
        );
        // both given (the absolute default needs no base): no error
        let given = given(&[
            ("rules_dir", ParamValue::String("r".into())),
            ("store", ParamValue::String("s".into())),
        ]);
        let schema = path_schema().resolve_path_defaults(&given, &dirs).unwrap();
        assert_eq!(
            Params::new(schema, &given)
                .unwrap()
                .get::<String>("abs")
                .unwrap(),
            "/etc/x"
        );
        let e = ParamSchema::new()
            .param(ParamSpec::new("n", 1_i64).path_default(PathBase::Share))
            .resolve_path_defaults(&BTreeMap::new(), &dirs)
            .unwrap_err();
        assert!(matches!(e, ParamError::Schema { .. }), "{e}");
    }

    #[test]
    fn bad_schemas_are_reported() {
        let e = Params::new(
            ParamSchema::new()
                .param(ParamSpec::new("a", 1_i64))
                .param(ParamSpec::new("a", 2_i64)),
            &BTreeMap::new(),
        )
        .unwrap_err();
        assert!(matches!(e, ParamError::Schema { .. }));
        let e = Params::new(
            ParamSchema::new().param(ParamSpec::new("a", 5_i64).range_i64(0, 3)),
            &BTreeMap::new(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("default"), "{e}");
    }

    #[test]
    fn runtime_sets_are_checked_and_notify() {
        let p = Params::new(schema(), &BTreeMap::new()).unwrap();
        let mut rx = p.subscribe();
        p.set("alpha", ParamValue::Double(0.9)).unwrap();
        assert!(rx.has_changed().unwrap());
        rx.mark_unchanged();
        assert_eq!(p.get::<f64>("alpha").unwrap(), 0.9);
        assert!(matches!(
            p.set("alpha", ParamValue::Double(1.5)),
            Err(ParamError::OutOfRange { .. })
        ));
        assert!(matches!(
            p.set("frame_id", ParamValue::String("map".into())),
            Err(ParamError::ReadOnly { .. })
        ));
        assert!(matches!(
            p.set("nope", ParamValue::Bool(true)),
            Err(ParamError::Unknown { .. })
        ));
        assert!(p.set("alpha", ParamValue::NotSet).is_err());
        assert!(!rx.has_changed().unwrap());
        assert!(matches!(
            p.get::<bool>("alpha"),
            Err(ParamError::Conversion { .. })
        ));
        // Atomic: one bad value leaves everything unchanged.
        let r = p.set_atomically(vec![
            ("alpha".into(), ParamValue::Double(0.1)),
            ("rate_hz".into(), ParamValue::Integer(1000)),
        ]);
        assert!(r.is_err());
        assert_eq!(p.get::<f64>("alpha").unwrap(), 0.9);
        p.set_atomically(vec![
            ("alpha".into(), ParamValue::Double(0.1)),
            ("rate_hz".into(), ParamValue::Integer(50)),
        ])
        .unwrap();
        assert_eq!(p.get::<i64>("rate_hz").unwrap(), 50);
    }

    #[test]
    fn an_undeclared_name_in_the_nodes_own_section_is_an_error_with_a_hint() {
        let own = ParamOrigin::NodeFile(PathBuf::from("params/planner.yaml"));
        let mut given = BTreeMap::new();
        given.insert("rate_hx".to_owned(), (ParamValue::Integer(3), own));
        let e = Params::new(schema(), &given).unwrap_err();
        assert_eq!(
            e.to_string(),
            "parameter \"rate_hx\" (from parameter file params/planner.yaml) is not a parameter \
             of this node; did you mean \"rate_hz\"?"
        );
        // far from every name: no hint
        given.clear();
        given.insert(
            "completely_else".to_owned(),
            (
                ParamValue::Integer(3),
                ParamOrigin::NodeFile("p.yaml".into()),
            ),
        );
        let e = Params::new(schema(), &given).unwrap_err();
        assert!(
            matches!(e, ParamError::Undeclared { ref hint, .. } if hint.is_empty()),
            "{e}"
        );
        // from a wildcard section or -p: ignored (rclcpp without allow_undeclared)
        for origin in [ParamOrigin::File("p.yaml".into()), ParamOrigin::CommandLine] {
            given.clear();
            given.insert("rate_hx".to_owned(), (ParamValue::Integer(3), origin));
            assert!(Params::new(schema(), &given).is_ok());
        }
    }

    #[derive(serde::Serialize, serde::Deserialize, Debug, PartialEq)]
    #[serde(default, deny_unknown_fields)]
    struct Demo {
        rate_hz: u32,
        weights: Vec<f64>,
        mode: String,
    }
    impl Default for Demo {
        fn default() -> Self {
            Demo {
                rate_hz: 10,
                weights: vec![1.0, 2.0],
                mode: "paper".into(),
            }
        }
    }
    impl NodeParams for Demo {
        const NODE: &'static str = "demo";
        fn docs() -> Vec<agent_driver_params::Doc> {
            use agent_driver_params::doc;
            vec![
                doc("rate_hz", "rate").range_i64(1, 100),
                doc("weights", "weights").range_f64(0.0, 10.0),
                doc("mode", "mode").one_of(&["paper", "rep103"]).read_only(),
            ]
        }
    }

    #[test]
    fn a_config_struct_declares_its_parameters_and_reads_them_back() {
        let given = given(&[
            ("rate_hz", ParamValue::Integer(20)),
            ("weights", ParamValue::IntegerArray(vec![3, 4])),
        ]);
        let p = Params::new(ParamSchema::of::<Demo>().unwrap(), &given).unwrap();
        assert_eq!(p.param_type("weights"), ParamType::DoubleArray);
        let d = p.describe("mode").unwrap();
        assert!(
            d.read_only && d.additional_constraints.contains("rep103"),
            "{d:?}"
        );
        assert!(p
            .describe("rate_hz")
            .unwrap()
            .additional_constraints
            .contains("[1, 100]"));
        let cfg: Demo = config(&p).unwrap();
        assert_eq!(
            cfg,
            Demo {
                rate_hz: 20,
                weights: vec![3.0, 4.0],
                mode: "paper".into()
            }
        );
        let bad = given_one("rate_hz", ParamValue::Integer(0));
        assert!(Params::new(ParamSchema::of::<Demo>().unwrap(), &bad).is_err());
    }

    fn given_one(k: &str, v: ParamValue) -> BTreeMap<String, (ParamValue, ParamOrigin)> {
        given(&[(k, v)])
    }

    #[test]
    fn ranges_with_steps() {
        let r = Range::Integer {
            from: 0,
            to: 10,
            step: 4,
        };
        assert!(r.check(&ParamValue::Integer(8)));
        assert!(r.check(&ParamValue::Integer(10)));
        assert!(!r.check(&ParamValue::Integer(6)));
        let r = Range::Double {
            from: 0.0,
            to: 1.0,
            step: 0.1,
        };
        assert!(r.check(&ParamValue::Double(0.3)));
        assert!(!r.check(&ParamValue::Double(0.35)));
        assert!(!r.check(&ParamValue::Double(f64::NAN)));
    }

    #[test]
    fn list_follows_rclcpp() {
        let p = Params::new(schema(), &BTreeMap::new()).unwrap();
        let (names, prefixes) = p.list(&[], 0);
        assert_eq!(names.len(), 7);
        assert_eq!(prefixes, ["llm.retry", "llm"]);
        let (names, _) = p.list(&[], 1);
        assert_eq!(names, ["alpha", "frame_id", "model", "rate_hz", "weights"]);
        let (names, prefixes) = p.list(&["llm".into()], 1);
        assert_eq!(names, ["llm.timeout_s"]);
        assert_eq!(prefixes, ["llm"]);
        let (names, _) = p.list(&["llm".into()], 0);
        assert_eq!(names, ["llm.retry.count", "llm.timeout_s"]);
    }

    #[test]
    fn descriptors_carry_ranges() {
        let p = Params::new(schema(), &BTreeMap::new()).unwrap();
        let d = p.describe("alpha").unwrap();
        assert_eq!(d.ptype, ParamType::Double);
        assert!(d.additional_constraints.contains("[0, 1]"));
        assert!(p.describe("frame_id").unwrap().read_only);
        assert!(p.describe("missing").is_none());
        assert_eq!(p.param_type("rate_hz"), ParamType::Integer);
    }
}
