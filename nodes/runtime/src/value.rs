//! Parameter values as ROS 2 knows them (`rcl_interfaces/msg/ParameterValue`), and how
//! YAML text (parameter files, `-p name:=value`) turns into them.

use std::fmt;

use agent_driver_params::serde_json;

/// The type of a parameter, with the numeric codes of `rcl_interfaces/msg/ParameterType`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum ParamType {
    /// `PARAMETER_NOT_SET` (0).
    NotSet = 0,
    /// `PARAMETER_BOOL` (1).
    Bool = 1,
    /// `PARAMETER_INTEGER` (2).
    Integer = 2,
    /// `PARAMETER_DOUBLE` (3).
    Double = 3,
    /// `PARAMETER_STRING` (4).
    String = 4,
    /// `PARAMETER_BYTE_ARRAY` (5).
    ByteArray = 5,
    /// `PARAMETER_BOOL_ARRAY` (6).
    BoolArray = 6,
    /// `PARAMETER_INTEGER_ARRAY` (7).
    IntegerArray = 7,
    /// `PARAMETER_DOUBLE_ARRAY` (8).
    DoubleArray = 8,
    /// `PARAMETER_STRING_ARRAY` (9).
    StringArray = 9,
}

impl ParamType {
    /// The ROS wire code (`rcl_interfaces/msg/ParameterType`).
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The type for a ROS wire code, `None` for codes ROS does not define.
    pub fn from_code(code: u8) -> Option<ParamType> {
        Some(match code {
            0 => ParamType::NotSet,
            1 => ParamType::Bool,
            2 => ParamType::Integer,
            3 => ParamType::Double,
            4 => ParamType::String,
            5 => ParamType::ByteArray,
            6 => ParamType::BoolArray,
            7 => ParamType::IntegerArray,
            8 => ParamType::DoubleArray,
            9 => ParamType::StringArray,
            _ => return None,
        })
    }

    /// Whether this is one of the array types.
    pub fn is_array(self) -> bool {
        matches!(
            self,
            ParamType::ByteArray
                | ParamType::BoolArray
                | ParamType::IntegerArray
                | ParamType::DoubleArray
                | ParamType::StringArray
        )
    }

    /// The name `ros2 param` prints for this type.
    pub fn ros_name(self) -> &'static str {
        match self {
            ParamType::NotSet => "not set",
            ParamType::Bool => "boolean",
            ParamType::Integer => "integer",
            ParamType::Double => "double",
            ParamType::String => "string",
            ParamType::ByteArray => "byte array",
            ParamType::BoolArray => "boolean array",
            ParamType::IntegerArray => "integer array",
            ParamType::DoubleArray => "double array",
            ParamType::StringArray => "string array",
        }
    }
}

impl fmt::Display for ParamType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.ros_name())
    }
}

/// One parameter value (the Rust view of `rcl_interfaces/msg/ParameterValue`).
#[derive(Clone, Debug, PartialEq, Default)]
pub enum ParamValue {
    /// No value (`PARAMETER_NOT_SET`).
    #[default]
    NotSet,
    /// `bool`.
    Bool(bool),
    /// `int64`.
    Integer(i64),
    /// `float64`.
    Double(f64),
    /// `string`.
    String(String),
    /// `byte[]`.
    ByteArray(Vec<u8>),
    /// `bool[]`.
    BoolArray(Vec<bool>),
    /// `int64[]`.
    IntegerArray(Vec<i64>),
    /// `float64[]`.
    DoubleArray(Vec<f64>),
    /// `string[]`.
    StringArray(Vec<String>),
}

impl ParamValue {
    /// The type of this value.
    pub fn param_type(&self) -> ParamType {
        match self {
            ParamValue::NotSet => ParamType::NotSet,
            ParamValue::Bool(_) => ParamType::Bool,
            ParamValue::Integer(_) => ParamType::Integer,
            ParamValue::Double(_) => ParamType::Double,
            ParamValue::String(_) => ParamType::String,
            ParamValue::ByteArray(_) => ParamType::ByteArray,
            ParamValue::BoolArray(_) => ParamType::BoolArray,
            ParamValue::IntegerArray(_) => ParamType::IntegerArray,
            ParamValue::DoubleArray(_) => ParamType::DoubleArray,
            ParamValue::StringArray(_) => ParamType::StringArray,
        }
    }

    /// Whether this is an array with no elements (its element type is then meaningless:
    /// YAML `[]` can fill any array parameter).
    pub fn is_empty_array(&self) -> bool {
        match self {
            ParamValue::ByteArray(v) => v.is_empty(),
            ParamValue::BoolArray(v) => v.is_empty(),
            ParamValue::IntegerArray(v) => v.is_empty(),
            ParamValue::DoubleArray(v) => v.is_empty(),
            ParamValue::StringArray(v) => v.is_empty(),
            _ => false,
        }
    }

    /// Converts this value to `want`, allowing only the lossless widenings a user
    /// means: an integer where a double is wanted (`alpha: 1`), integer arrays to double
    /// arrays, and an empty array to any array type. `None` when the types do not fit.
    pub fn coerce_to(&self, want: ParamType) -> Option<ParamValue> {
        if self.param_type() == want {
            return Some(self.clone());
        }
        match (self, want) {
            (ParamValue::Integer(i), ParamType::Double) => Some(ParamValue::Double(*i as f64)),
            (ParamValue::IntegerArray(v), ParamType::DoubleArray) => Some(ParamValue::DoubleArray(
                v.iter().map(|i| *i as f64).collect(),
            )),
            (ParamValue::IntegerArray(v), ParamType::ByteArray) => v
                .iter()
                .map(|i| u8::try_from(*i).ok())
                .collect::<Option<Vec<u8>>>()
                .map(ParamValue::ByteArray),
            (v, t) if v.is_empty_array() && t.is_array() => Some(match t {
                ParamType::ByteArray => ParamValue::ByteArray(Vec::new()),
                ParamType::BoolArray => ParamValue::BoolArray(Vec::new()),
                ParamType::IntegerArray => ParamValue::IntegerArray(Vec::new()),
                ParamType::DoubleArray => ParamValue::DoubleArray(Vec::new()),
                _ => ParamValue::StringArray(Vec::new()),
            }),
            _ => None,
        }
    }

    /// Parses the value half of `-p name:=value` the way rcl does: as one YAML
    /// scalar or flow sequence (`true`, `3`, `2.5`, `hello`, `"007"`, `[1, 2]`).
    /// An empty value is the empty string.
    pub fn parse_yaml_text(text: &str) -> Result<ParamValue, String> {
        if text.trim().is_empty() {
            return Ok(ParamValue::String(String::new()));
        }
        let yaml: serde_yaml::Value =
            serde_yaml::from_str(text).map_err(|e| format!("not valid YAML: {e}"))?;
        match yaml {
            serde_yaml::Value::Mapping(_) => Err(
                "a mapping is not a parameter value (quote the value if it contains ': ')".into(),
            ),
            other => ParamValue::from_yaml(&other),
        }
    }

    /// Converts one YAML node that is a parameter value (not a nested group of
    /// parameters) into a value.
    pub fn from_yaml(yaml: &serde_yaml::Value) -> Result<ParamValue, String> {
        use serde_yaml::Value as Y;
        match yaml {
            Y::Null => Err("has no value (null)".into()),
            Y::Bool(b) => Ok(ParamValue::Bool(*b)),
            Y::Number(n) => number_value(n),
            Y::String(s) => Ok(ParamValue::String(s.clone())),
            Y::Sequence(items) => array_value(items),
            Y::Mapping(_) => Err("a mapping is not a parameter value".into()),
            Y::Tagged(t) => Err(format!("YAML tag {} is not supported", t.tag)),
        }
    }
}

fn number_value(n: &serde_yaml::Number) -> Result<ParamValue, String> {
    if let Some(i) = n.as_i64() {
        Ok(ParamValue::Integer(i))
    } else if n.is_u64() {
        Err(format!("integer {n} does not fit in int64"))
    } else {
        Ok(ParamValue::Double(n.as_f64().unwrap_or(f64::NAN)))
    }
}

fn array_value(items: &[serde_yaml::Value]) -> Result<ParamValue, String> {
    use serde_yaml::Value as Y;
    if items.is_empty() {
        // Element type unknown; `coerce_to` lets an empty array fill any array type.
        return Ok(ParamValue::StringArray(Vec::new()));
    }
    if items.iter().all(|v| matches!(v, Y::Bool(_))) {
        return Ok(ParamValue::BoolArray(
            items.iter().filter_map(Y::as_bool).collect(),
        ));
    }
    if items.iter().all(|v| matches!(v, Y::String(_))) {
        return Ok(ParamValue::StringArray(
            items
                .iter()
                .filter_map(|v| v.as_str().map(str::to_owned))
                .collect(),
        ));
    }
    if items.iter().all(|v| matches!(v, Y::Number(_))) {
        let mut ints = Vec::with_capacity(items.len());
        let mut all_int = true;
        for v in items {
            match v {
                Y::Number(n) => match number_value(n)? {
                    ParamValue::Integer(i) => ints.push(i),
                    _ => all_int = false,
                },
                _ => unreachable!("checked above"),
            }
        }
        if all_int {
            return Ok(ParamValue::IntegerArray(ints));
        }
        // A mix of integers and doubles is a double array (`[1, 2.5]`).
        return Ok(ParamValue::DoubleArray(
            items.iter().filter_map(Y::as_f64).collect(),
        ));
    }
    Err("array elements must all have one type (bool, number or string)".into())
}

impl fmt::Display for ParamValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fn list<T: fmt::Debug>(f: &mut fmt::Formatter<'_>, v: &[T]) -> fmt::Result {
            write!(f, "{v:?}")
        }
        match self {
            ParamValue::NotSet => f.write_str("<not set>"),
            ParamValue::Bool(b) => write!(f, "{b}"),
            ParamValue::Integer(i) => write!(f, "{i}"),
            ParamValue::Double(d) => write!(f, "{d}"),
            ParamValue::String(s) => write!(f, "{s:?}"),
            ParamValue::ByteArray(v) => list(f, v),
            ParamValue::BoolArray(v) => list(f, v),
            ParamValue::IntegerArray(v) => list(f, v),
            ParamValue::DoubleArray(v) => list(f, v),
            ParamValue::StringArray(v) => list(f, v),
        }
    }
}

impl ParamValue {
    /// A value of `kind` from JSON (a config struct's serde form), `None` when it is not
    /// one (an integer is widened for a double).
    pub fn from_json(v: &serde_json::Value, kind: agent_driver_params::Kind) -> Option<ParamValue> {
        use agent_driver_params::Kind;
        use serde_json::Value;
        fn all<T>(v: &Value, f: impl Fn(&Value) -> Option<T>) -> Option<Vec<T>> {
            v.as_array()?.iter().map(f).collect()
        }
        Some(match kind {
            Kind::Bool => ParamValue::Bool(v.as_bool()?),
            Kind::Integer => ParamValue::Integer(v.as_i64()?),
            Kind::Double => ParamValue::Double(v.as_f64()?),
            Kind::String => ParamValue::String(v.as_str()?.to_owned()),
            Kind::BoolArray => ParamValue::BoolArray(all(v, Value::as_bool)?),
            Kind::IntegerArray => ParamValue::IntegerArray(all(v, Value::as_i64)?),
            Kind::DoubleArray => ParamValue::DoubleArray(all(v, Value::as_f64)?),
            Kind::StringArray => {
                ParamValue::StringArray(all(v, |s| s.as_str().map(str::to_owned))?)
            }
        })
    }

    /// This value as JSON (`null` for not set; a double that is not finite too).
    pub fn to_json(&self) -> serde_json::Value {
        use serde_json::Value;
        let num = |d: f64| serde_json::Number::from_f64(d).map_or(Value::Null, Value::Number);
        match self {
            ParamValue::NotSet => Value::Null,
            ParamValue::Bool(b) => Value::Bool(*b),
            ParamValue::Integer(i) => Value::from(*i),
            ParamValue::Double(d) => num(*d),
            ParamValue::String(s) => Value::String(s.clone()),
            ParamValue::ByteArray(a) => Value::from(a.clone()),
            ParamValue::BoolArray(a) => Value::from(a.clone()),
            ParamValue::IntegerArray(a) => Value::from(a.clone()),
            ParamValue::DoubleArray(a) => Value::Array(a.iter().map(|d| num(*d)).collect()),
            ParamValue::StringArray(a) => Value::from(a.clone()),
        }
    }
}

impl From<bool> for ParamValue {
    fn from(v: bool) -> Self {
        ParamValue::Bool(v)
    }
}
impl From<i64> for ParamValue {
    fn from(v: i64) -> Self {
        ParamValue::Integer(v)
    }
}
impl From<i32> for ParamValue {
    fn from(v: i32) -> Self {
        ParamValue::Integer(v.into())
    }
}
impl From<f64> for ParamValue {
    fn from(v: f64) -> Self {
        ParamValue::Double(v)
    }
}
impl From<&str> for ParamValue {
    fn from(v: &str) -> Self {
        ParamValue::String(v.to_owned())
    }
}
impl From<String> for ParamValue {
    fn from(v: String) -> Self {
        ParamValue::String(v)
    }
}
impl From<Vec<bool>> for ParamValue {
    fn from(v: Vec<bool>) -> Self {
        ParamValue::BoolArray(v)
    }
}
impl From<Vec<i64>> for ParamValue {
    fn from(v: Vec<i64>) -> Self {
        ParamValue::IntegerArray(v)
    }
}
impl From<Vec<f64>> for ParamValue {
    fn from(v: Vec<f64>) -> Self {
        ParamValue::DoubleArray(v)
    }
}
impl From<Vec<String>> for ParamValue {
    fn from(v: Vec<String>) -> Self {
        ParamValue::StringArray(v)
    }
}
impl From<Vec<u8>> for ParamValue {
    fn from(v: Vec<u8>) -> Self {
        ParamValue::ByteArray(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scalars_parse_as_rcl_does() {
        assert_eq!(
            ParamValue::parse_yaml_text("true").unwrap(),
            ParamValue::Bool(true)
        );
        assert_eq!(
            ParamValue::parse_yaml_text("42").unwrap(),
            ParamValue::Integer(42)
        );
        assert_eq!(
            ParamValue::parse_yaml_text("-2.5").unwrap(),
            ParamValue::Double(-2.5)
        );
        assert_eq!(
            ParamValue::parse_yaml_text("1e3").unwrap(),
            ParamValue::Double(1000.0)
        );
        assert_eq!(
            ParamValue::parse_yaml_text("hello world").unwrap(),
            ParamValue::String("hello world".into())
        );
        assert_eq!(
            ParamValue::parse_yaml_text("'true'").unwrap(),
            ParamValue::String("true".into())
        );
        assert_eq!(
            ParamValue::parse_yaml_text("\"007\"").unwrap(),
            ParamValue::String("007".into())
        );
        assert_eq!(
            ParamValue::parse_yaml_text("http://127.0.0.1:8080/v1").unwrap(),
            ParamValue::String("http://127.0.0.1:8080/v1".into())
        );
        assert_eq!(
            ParamValue::parse_yaml_text("").unwrap(),
            ParamValue::String(String::new())
        );
    }

    #[test]
    fn arrays_parse_by_element_type() {
        assert_eq!(
            ParamValue::parse_yaml_text("[1, 2, 3]").unwrap(),
            ParamValue::IntegerArray(vec![1, 2, 3])
        );
        assert_eq!(
            ParamValue::parse_yaml_text("[1, 2.5]").unwrap(),
            ParamValue::DoubleArray(vec![1.0, 2.5])
        );
        assert_eq!(
            ParamValue::parse_yaml_text("[true, false]").unwrap(),
            ParamValue::BoolArray(vec![true, false])
        );
        assert_eq!(
            ParamValue::parse_yaml_text("[a, 'b c']").unwrap(),
            ParamValue::StringArray(vec!["a".into(), "b c".into()])
        );
        assert!(ParamValue::parse_yaml_text("[]").unwrap().is_empty_array());
    }

    #[test]
    fn bad_values_are_errors_with_a_reason() {
        let e = ParamValue::parse_yaml_text("[1, a]").unwrap_err();
        assert!(e.contains("one type"), "{e}");
        let e = ParamValue::parse_yaml_text("[1, 2").unwrap_err();
        assert!(e.contains("YAML"), "{e}");
        let e = ParamValue::parse_yaml_text("a: b").unwrap_err();
        assert!(e.contains("mapping"), "{e}");
        let e = ParamValue::parse_yaml_text("99999999999999999999").unwrap_err();
        assert!(e.contains("int64") || e.contains("YAML"), "{e}");
    }

    #[test]
    fn coercion_allows_only_lossless_widening() {
        assert_eq!(
            ParamValue::Integer(2).coerce_to(ParamType::Double),
            Some(ParamValue::Double(2.0))
        );
        assert_eq!(
            ParamValue::StringArray(vec![]).coerce_to(ParamType::DoubleArray),
            Some(ParamValue::DoubleArray(vec![]))
        );
        assert_eq!(ParamValue::Double(2.0).coerce_to(ParamType::Integer), None);
        assert_eq!(
            ParamValue::String("1".into()).coerce_to(ParamType::Integer),
            None
        );
        assert_eq!(
            ParamValue::IntegerArray(vec![1, 300]).coerce_to(ParamType::ByteArray),
            None
        );
        assert_eq!(ParamType::from_code(8), Some(ParamType::DoubleArray));
        assert_eq!(ParamType::from_code(10), None);
    }
}
