//! Parser for the ROS 2 `.msg` / `.srv` interface definition language.
//!
//! Covers what rosidl accepts for messages: primitive and nested types, unbounded,
//! bounded and fixed arrays, bounded strings, constants and default values. Errors
//! name the file and line so a malformed definition is easy to fix.

use std::fmt;

use crate::CodegenError;

/// A ROS primitive type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Primitive {
    /// `bool`
    Bool,
    /// `byte` (an opaque octet)
    Byte,
    /// `char` (ROS 2: an unsigned 8-bit character)
    Char,
    /// `int8`
    Int8,
    /// `uint8`
    Uint8,
    /// `int16`
    Int16,
    /// `uint16`
    Uint16,
    /// `int32`
    Int32,
    /// `uint32`
    Uint32,
    /// `int64`
    Int64,
    /// `uint64`
    Uint64,
    /// `float32`
    Float32,
    /// `float64`
    Float64,
    /// `string` or `string<=N`
    String,
    /// `wstring` (UTF-16 on the wire; not supported by the generator)
    WString,
}

impl Primitive {
    /// Looks a primitive up by its `.msg` spelling (without bounds).
    pub fn from_name(name: &str) -> Option<Self> {
        Some(match name {
            "bool" => Self::Bool,
            "byte" => Self::Byte,
            "char" => Self::Char,
            "int8" => Self::Int8,
            "uint8" => Self::Uint8,
            "int16" => Self::Int16,
            "uint16" => Self::Uint16,
            "int32" => Self::Int32,
            "uint32" => Self::Uint32,
            "int64" => Self::Int64,
            "uint64" => Self::Uint64,
            "float32" => Self::Float32,
            "float64" => Self::Float64,
            "string" => Self::String,
            "wstring" => Self::WString,
            _ => return None,
        })
    }

    /// The `.msg` spelling.
    pub fn msg_name(self) -> &'static str {
        match self {
            Self::Bool => "bool",
            Self::Byte => "byte",
            Self::Char => "char",
            Self::Int8 => "int8",
            Self::Uint8 => "uint8",
            Self::Int16 => "int16",
            Self::Uint16 => "uint16",
            Self::Int32 => "int32",
            Self::Uint32 => "uint32",
            Self::Int64 => "int64",
            Self::Uint64 => "uint64",
            Self::Float32 => "float32",
            Self::Float64 => "float64",
            Self::String => "string",
            Self::WString => "wstring",
        }
    }

    /// Whether values of this type are integers.
    pub fn is_integer(self) -> bool {
        matches!(
            self,
            Self::Byte
                | Self::Char
                | Self::Int8
                | Self::Uint8
                | Self::Int16
                | Self::Uint16
                | Self::Int32
                | Self::Uint32
                | Self::Int64
                | Self::Uint64
        )
    }
}

/// The element type of a field: a primitive or another message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BaseType {
    /// A primitive; `string_bound` is `N` of `string<=N`.
    Primitive {
        /// which primitive
        primitive: Primitive,
        /// upper bound of a bounded string
        string_bound: Option<usize>,
    },
    /// A nested message `package/Name`.
    Message {
        /// ROS package of the nested type
        package: String,
        /// type name
        name: String,
    },
}

/// Array shape of a field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArrayKind {
    /// A single value.
    None,
    /// `T[]`
    Unbounded,
    /// `T[<=N]`
    Bounded(usize),
    /// `T[N]`
    Fixed(usize),
}

/// A field's full type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldType {
    /// element type
    pub base: BaseType,
    /// array shape
    pub array: ArrayKind,
}

/// A literal value from a constant or a default.
#[derive(Debug, Clone, PartialEq)]
pub enum Literal {
    /// `true` / `false`
    Bool(bool),
    /// an integer
    Int(i128),
    /// a floating-point number (kept as written, so generated code is exact)
    Float(String),
    /// a string
    Str(String),
    /// an array literal `[a, b, c]`
    Array(Vec<Literal>),
}

/// One field of a message.
#[derive(Debug, Clone, PartialEq)]
pub struct Field {
    /// field name as written
    pub name: String,
    /// field type
    pub ty: FieldType,
    /// default value, if the definition gives one
    pub default: Option<Literal>,
}

/// One constant of a message.
#[derive(Debug, Clone, PartialEq)]
pub struct Constant {
    /// constant name (upper case)
    pub name: String,
    /// a primitive type (constants cannot be arrays or messages)
    pub primitive: Primitive,
    /// the value
    pub value: Literal,
}

/// A parsed message definition.
#[derive(Debug, Clone, PartialEq)]
pub struct MessageSpec {
    /// ROS package
    pub package: String,
    /// type name (for services: `Name_Request` / `Name_Response`)
    pub name: String,
    /// fields in definition order
    pub fields: Vec<Field>,
    /// constants in definition order
    pub constants: Vec<Constant>,
    /// the definition text as written (comments included)
    pub text: String,
}

/// A parsed service definition.
#[derive(Debug, Clone, PartialEq)]
pub struct ServiceSpec {
    /// ROS package
    pub package: String,
    /// service name
    pub name: String,
    /// the request part
    pub request: MessageSpec,
    /// the response part
    pub response: MessageSpec,
}

impl fmt::Display for FieldType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.base {
            BaseType::Primitive {
                primitive,
                string_bound,
            } => {
                write!(f, "{}", primitive.msg_name())?;
                if let Some(n) = string_bound {
                    write!(f, "<={n}")?;
                }
            }
            BaseType::Message { package, name } => write!(f, "{package}/{name}")?,
        }
        match self.array {
            ArrayKind::None => Ok(()),
            ArrayKind::Unbounded => write!(f, "[]"),
            ArrayKind::Bounded(n) => write!(f, "[<={n}]"),
            ArrayKind::Fixed(n) => write!(f, "[{n}]"),
        }
    }
}

fn is_valid_field_name(name: &str) -> bool {
    // rosidl: lower case letter first, then lower case letters, digits and single
    // underscores, no trailing underscore.
    let mut chars = name.chars();
    matches!(chars.next(), Some('a'..='z'))
        && name
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
        && !name.ends_with('_')
        && !name.contains("__")
}

fn is_valid_constant_name(name: &str) -> bool {
    let mut chars = name.chars();
    matches!(chars.next(), Some('A'..='Z'))
        && name
            .chars()
            .all(|c| c.is_ascii_uppercase() || c.is_ascii_digit() || c == '_')
        && !name.ends_with('_')
        && !name.contains("__")
}

fn is_valid_type_name(name: &str) -> bool {
    let mut chars = name.chars();
    matches!(chars.next(), Some('A'..='Z')) && name.chars().all(|c| c.is_ascii_alphanumeric())
}

/// Package names follow the same rule as field names (REP 144).
fn is_valid_package_name(name: &str) -> bool {
    is_valid_field_name(name)
}

/// Removes a `#` comment unless the `#` sits inside a quoted string.
fn strip_comment(line: &str) -> &str {
    let mut quote: Option<char> = None;
    let mut escaped = false;
    for (i, c) in line.char_indices() {
        if escaped {
            escaped = false;
            continue;
        }
        match (quote, c) {
            (Some(_), '\\') => escaped = true,
            (Some(q), c) if c == q => quote = None,
            (None, '"') | (None, '\'') => quote = Some(c),
            (None, '#') => return &line[..i],
            _ => {}
        }
    }
    line
}

struct Ctx<'a> {
    file: &'a str,
    line: usize,
}

impl Ctx<'_> {
    fn err(&self, message: impl Into<String>) -> CodegenError {
        CodegenError::Parse {
            file: self.file.to_string(),
            line: self.line,
            message: message.into(),
        }
    }
}

fn parse_usize(ctx: &Ctx<'_>, s: &str, what: &str) -> Result<usize, CodegenError> {
    s.trim()
        .parse::<usize>()
        .map_err(|_| ctx.err(format!("invalid {what} `{s}`")))
}

fn parse_type(ctx: &Ctx<'_>, package: &str, spec: &str) -> Result<FieldType, CodegenError> {
    let (base_str, array) = match spec.find('[') {
        Some(open) => {
            if !spec.ends_with(']') {
                return Err(ctx.err(format!("unclosed array brackets in type `{spec}`")));
            }
            let inner = &spec[open + 1..spec.len() - 1];
            let array = if inner.is_empty() {
                ArrayKind::Unbounded
            } else if let Some(bound) = inner.strip_prefix("<=") {
                ArrayKind::Bounded(parse_usize(ctx, bound, "array bound")?)
            } else {
                let n = parse_usize(ctx, inner, "array size")?;
                if n == 0 {
                    return Err(ctx.err("fixed-size arrays must have at least one element"));
                }
                ArrayKind::Fixed(n)
            };
            (&spec[..open], array)
        }
        None => (spec, ArrayKind::None),
    };
    let (prim_name, string_bound) = match base_str.split_once("<=") {
        Some((p, bound)) => (p, Some(parse_usize(ctx, bound, "string bound")?)),
        None => (base_str, None),
    };
    if let Some(primitive) = Primitive::from_name(prim_name) {
        if string_bound.is_some() && !matches!(primitive, Primitive::String | Primitive::WString) {
            return Err(ctx.err(format!("only strings can be bounded, not `{prim_name}`")));
        }
        return Ok(FieldType {
            base: BaseType::Primitive {
                primitive,
                string_bound,
            },
            array,
        });
    }
    if string_bound.is_some() {
        return Err(ctx.err(format!("unknown bounded type `{base_str}`")));
    }
    let parts: Vec<&str> = base_str.split('/').collect();
    let (pkg, name) = match parts.as_slice() {
        [name] => (package.to_string(), name.to_string()),
        [pkg, name] => (pkg.to_string(), name.to_string()),
        [pkg, "msg", name] => (pkg.to_string(), name.to_string()),
        _ => return Err(ctx.err(format!("invalid type `{base_str}`"))),
    };
    if !is_valid_package_name(&pkg) {
        return Err(ctx.err(format!("invalid package name `{pkg}` in type `{base_str}`")));
    }
    if !is_valid_type_name(&name) {
        return Err(ctx.err(format!(
            "unknown type `{base_str}` (not a primitive, and `{name}` is not a valid message name)"
        )));
    }
    Ok(FieldType {
        base: BaseType::Message { package: pkg, name },
        array,
    })
}

fn parse_scalar_literal(
    ctx: &Ctx<'_>,
    primitive: Primitive,
    text: &str,
) -> Result<Literal, CodegenError> {
    let t = text.trim();
    match primitive {
        Primitive::Bool => match t {
            "true" | "True" | "1" => Ok(Literal::Bool(true)),
            "false" | "False" | "0" => Ok(Literal::Bool(false)),
            _ => Err(ctx.err(format!("invalid bool value `{t}`"))),
        },
        Primitive::String | Primitive::WString => Ok(Literal::Str(unquote(t))),
        Primitive::Float32 | Primitive::Float64 => {
            let v: f64 = t
                .parse()
                .map_err(|_| ctx.err(format!("invalid floating-point value `{t}`")))?;
            if !v.is_finite() {
                return Err(ctx.err(format!("non-finite value `{t}`")));
            }
            Ok(Literal::Float(t.to_string()))
        }
        p => {
            let v: i128 = if let Some(hex) = t.strip_prefix("0x") {
                i128::from_str_radix(hex, 16)
            } else {
                t.parse()
            }
            .map_err(|_| ctx.err(format!("invalid integer value `{t}`")))?;
            let (lo, hi): (i128, i128) = match p {
                Primitive::Int8 => (i8::MIN.into(), i8::MAX.into()),
                Primitive::Uint8 | Primitive::Byte | Primitive::Char => (0, u8::MAX.into()),
                Primitive::Int16 => (i16::MIN.into(), i16::MAX.into()),
                Primitive::Uint16 => (0, u16::MAX.into()),
                Primitive::Int32 => (i32::MIN.into(), i32::MAX.into()),
                Primitive::Uint32 => (0, u32::MAX.into()),
                Primitive::Int64 => (i64::MIN.into(), i64::MAX.into()),
                _ => (0, u64::MAX.into()),
            };
            if v < lo || v > hi {
                return Err(ctx.err(format!(
                    "value {v} out of range for {}",
                    primitive.msg_name()
                )));
            }
            Ok(Literal::Int(v))
        }
    }
}

fn unquote(t: &str) -> String {
    let t = t.trim();
    let quoted = t.len() >= 2
        && ((t.starts_with('"') && t.ends_with('"')) || (t.starts_with('\'') && t.ends_with('\'')));
    if !quoted {
        return t.to_string();
    }
    let inner = &t[1..t.len() - 1];
    let mut out = String::with_capacity(inner.len());
    let mut chars = inner.chars();
    while let Some(c) = chars.next() {
        if c == '\\' {
            match chars.next() {
                Some('n') => out.push('\n'),
                Some('t') => out.push('\t'),
                Some(other) => out.push(other),
                None => out.push('\\'),
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// Splits an array literal `[a, b, "c,d"]` into its element texts.
fn split_array_literal(ctx: &Ctx<'_>, text: &str) -> Result<Vec<String>, CodegenError> {
    let t = text.trim();
    let inner = t
        .strip_prefix('[')
        .and_then(|s| s.strip_suffix(']'))
        .ok_or_else(|| ctx.err(format!("array default must be `[...]`, got `{t}`")))?;
    let mut items = Vec::new();
    let mut current = String::new();
    let mut quote: Option<char> = None;
    for c in inner.chars() {
        match (quote, c) {
            (Some(q), c) if c == q => {
                quote = None;
                current.push(c);
            }
            (None, '"') | (None, '\'') => {
                quote = Some(c);
                current.push(c);
            }
            (None, ',') => items.push(std::mem::take(&mut current)),
            _ => current.push(c),
        }
    }
    if !current.trim().is_empty() || !items.is_empty() {
        items.push(current);
    }
    Ok(items.into_iter().map(|s| s.trim().to_string()).collect())
}

fn parse_default(ctx: &Ctx<'_>, ty: &FieldType, text: &str) -> Result<Literal, CodegenError> {
    let primitive = match &ty.base {
        BaseType::Primitive { primitive, .. } => *primitive,
        BaseType::Message { .. } => {
            return Err(ctx.err("nested message fields cannot have default values"))
        }
    };
    match ty.array {
        ArrayKind::None => parse_scalar_literal(ctx, primitive, text),
        kind => {
            let items = split_array_literal(ctx, text)?
                .iter()
                .map(|item| parse_scalar_literal(ctx, primitive, item))
                .collect::<Result<Vec<_>, _>>()?;
            match kind {
                ArrayKind::Fixed(n) if items.len() != n => Err(ctx.err(format!(
                    "default has {} elements, the array has {n}",
                    items.len()
                ))),
                ArrayKind::Bounded(n) if items.len() > n => Err(ctx.err(format!(
                    "default has {} elements, more than the bound {n}",
                    items.len()
                ))),
                _ => Ok(Literal::Array(items)),
            }
        }
    }
}

/// Parses the text of one `.msg` file (or one half of a `.srv`).
///
/// `file` is only used in error messages; `first_line` is the line number of the
/// first line of `text` within that file.
pub fn parse_message(
    file: &str,
    package: &str,
    name: &str,
    text: &str,
    first_line: usize,
) -> Result<MessageSpec, CodegenError> {
    let mut fields: Vec<Field> = Vec::new();
    let mut constants: Vec<Constant> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let ctx = Ctx {
            file,
            line: first_line + i,
        };
        let line = strip_comment(raw).trim();
        if line.is_empty() {
            continue;
        }
        let (type_str, rest) = line
            .split_once(char::is_whitespace)
            .ok_or_else(|| ctx.err(format!("expected `type name`, got `{line}`")))?;
        let rest = rest.trim();
        // A constant is `TYPE NAME=VALUE`; `=` may be surrounded by spaces.
        let const_split = rest.split_once('=').filter(|(lhs, _)| {
            let lhs = lhs.trim();
            !lhs.is_empty() && !lhs.contains(char::is_whitespace)
        });
        if let Some((cname, value)) = const_split {
            let cname = cname.trim();
            let ty = parse_type(&ctx, package, type_str)?;
            let primitive = match (&ty.base, ty.array) {
                (BaseType::Primitive { primitive, .. }, ArrayKind::None) => *primitive,
                _ => return Err(ctx.err("constants must have a primitive, non-array type")),
            };
            if !is_valid_constant_name(cname) {
                return Err(ctx.err(format!(
                    "invalid constant name `{cname}` (upper case letters, digits and `_`)"
                )));
            }
            if constants.iter().any(|c| c.name == cname) {
                return Err(ctx.err(format!("duplicate constant `{cname}`")));
            }
            let value = if matches!(primitive, Primitive::String | Primitive::WString) {
                // String constants keep the raw rest of the line (comments included by ROS
                // only when quoted, which strip_comment already honours).
                Literal::Str(unquote(value))
            } else {
                parse_scalar_literal(&ctx, primitive, value)?
            };
            constants.push(Constant {
                name: cname.to_string(),
                primitive,
                value,
            });
            continue;
        }
        let (fname, default_str) = match rest.split_once(char::is_whitespace) {
            Some((n, d)) => (n, Some(d.trim())),
            None => (rest, None),
        };
        if !is_valid_field_name(fname) {
            return Err(ctx.err(format!(
                "invalid field name `{fname}` (lower case letters, digits and single `_`, starting with a letter)"
            )));
        }
        if fields.iter().any(|f| f.name == fname) {
            return Err(ctx.err(format!("duplicate field `{fname}`")));
        }
        let ty = parse_type(&ctx, package, type_str)?;
        let default = default_str
            .map(|d| parse_default(&ctx, &ty, d))
            .transpose()?;
        fields.push(Field {
            name: fname.to_string(),
            ty,
            default,
        });
    }
    Ok(MessageSpec {
        package: package.to_string(),
        name: name.to_string(),
        fields,
        constants,
        text: text.to_string(),
    })
}

/// Parses the text of one `.srv` file.
pub fn parse_service(
    file: &str,
    package: &str,
    name: &str,
    text: &str,
) -> Result<ServiceSpec, CodegenError> {
    let lines: Vec<&str> = text.lines().collect();
    let separators: Vec<usize> = lines
        .iter()
        .enumerate()
        .filter(|(_, l)| strip_comment(l).trim() == "---")
        .map(|(i, _)| i)
        .collect();
    let sep = match separators.as_slice() {
        [sep] => *sep,
        [] => {
            return Err(CodegenError::Parse {
                file: file.to_string(),
                line: lines.len().max(1),
                message: "a service needs one `---` line between request and response".into(),
            })
        }
        [_, second, ..] => {
            return Err(CodegenError::Parse {
                file: file.to_string(),
                line: second + 1,
                message: "a service has exactly one `---` separator".into(),
            })
        }
    };
    let mut request_text = lines[..sep].join("\n");
    let mut response_text = lines[sep + 1..].join("\n");
    if !request_text.is_empty() {
        request_text.push('\n');
    }
    if !response_text.is_empty() {
        response_text.push('\n');
    }
    let request = parse_message(file, package, &format!("{name}_Request"), &request_text, 1)?;
    let response = parse_message(
        file,
        package,
        &format!("{name}_Response"),
        &response_text,
        sep + 2,
    )?;
    Ok(ServiceSpec {
        package: package.to_string(),
        name: name.to_string(),
        request,
        response,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg(text: &str) -> Result<MessageSpec, CodegenError> {
        parse_message("t.msg", "pkg", "T", text, 1)
    }

    #[test]
    fn parses_fields_arrays_constants_and_defaults() {
        let m = msg("# comment\nstd_msgs/Header header\nfloat64[36] covariance\nuint8[<=4] small\nstring<=8 label \"a#b\" # trailing\nbool ok true\nint32[] values [1, -2, 3]\nuint8 MODE_A=1\nstring NAME = \"x\"\nPoint p\n").unwrap();
        assert_eq!(m.fields.len(), 7);
        assert_eq!(m.fields[0].ty.to_string(), "std_msgs/Header");
        assert_eq!(m.fields[1].ty.array, ArrayKind::Fixed(36));
        assert_eq!(m.fields[2].ty.array, ArrayKind::Bounded(4));
        assert_eq!(m.fields[3].ty.to_string(), "string<=8");
        assert_eq!(m.fields[3].default, Some(Literal::Str("a#b".into())));
        assert_eq!(m.fields[4].default, Some(Literal::Bool(true)));
        assert_eq!(
            m.fields[5].default,
            Some(Literal::Array(vec![
                Literal::Int(1),
                Literal::Int(-2),
                Literal::Int(3)
            ]))
        );
        assert_eq!(m.fields[6].ty.to_string(), "pkg/Point");
        assert_eq!(m.constants.len(), 2);
        assert_eq!(m.constants[0].value, Literal::Int(1));
        assert_eq!(m.constants[1].value, Literal::Str("x".into()));
    }

    #[test]
    fn rejects_malformed_definitions_with_line_numbers() {
        let cases = [
            ("int32 a\nflot64 b\n", 2, "unknown type"),
            ("int32 Bad\n", 1, "invalid field name"),
            ("int32 a\nint32 a\n", 2, "duplicate field"),
            ("uint8 x 300\n", 1, "out of range"),
            ("int32[0] a\n", 1, "at least one"),
            ("int32[ a\n", 1, "unclosed"),
            ("int32\n", 1, "expected `type name`"),
            ("uint8 lower=1\n", 1, "invalid constant name"),
            ("float64[2] a [1.0]\n", 1, "elements"),
            ("int32 a_\n", 1, "invalid field name"),
        ];
        for (text, line, needle) in cases {
            match msg(text) {
                Err(CodegenError::Parse {
                    line: l, message, ..
                }) => {
                    assert_eq!(l, line, "{text:?}: {message}");
                    assert!(message.contains(needle), "{text:?}: {message}");
                }
                other => panic!("{text:?} should fail, got {other:?}"),
            }
        }
    }

    #[test]
    fn parses_services_and_reports_response_lines() {
        let s = parse_service(
            "S.srv",
            "pkg",
            "S",
            "int32 a\n---\nint32 sum\nbad line here x\n",
        );
        match s {
            Err(CodegenError::Parse { line, .. }) => assert_eq!(line, 4),
            other => panic!("{other:?}"),
        }
        let s = parse_service("S.srv", "pkg", "S", "int32 a\n---\nint32 sum\n").unwrap();
        assert_eq!(s.request.name, "S_Request");
        assert_eq!(s.response.fields[0].name, "sum");
        assert!(parse_service("S.srv", "pkg", "S", "int32 a\n").is_err());
        assert!(parse_service("S.srv", "pkg", "S", "---\n---\n").is_err());
    }
}
