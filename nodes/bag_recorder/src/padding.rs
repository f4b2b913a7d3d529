//! Telling a message's own bytes from the RTPS padding behind them.
//!
//! RTPS pads every DATA submessage to a multiple of 4 bytes. A writer may say how many
//! padding bytes it added in the two option bytes of the encapsulation header, but
//! RustDDS neither sets them nor passes them to readers, so a received payload can carry
//! up to 3 zero bytes that the sender never serialized. To record messages exactly as the
//! sender serialized them, the recorder walks the CDR against the type's `ros2msg` schema
//! (the text that goes into the bag anyway), finds where the message ends, and drops only
//! trailing zeros that lie past that end and complete a multiple of 4. When the walk does
//! not succeed (an unsupported field type, bytes that do not fit the schema) the payload is
//! kept exactly as received.

use std::collections::HashMap;

/// A field type in a schema.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Base {
    /// A primitive of this size (and alignment) in bytes.
    Prim(usize),
    /// `string` / `string<=N`.
    Str,
    /// A nested message, by full name `pkg/Type`.
    Msg(String),
}

#[derive(Debug, Clone, PartialEq, Eq)]
enum Shape {
    Single,
    Fixed(usize),
    Sequence,
}

#[derive(Debug, Clone, PartialEq, Eq)]
struct Field {
    base: Base,
    shape: Shape,
}

/// A parsed `ros2msg` schema: the root type and every dependency block.
#[derive(Debug, Clone)]
pub struct Schema {
    root: String,
    types: HashMap<String, Vec<Field>>,
}

/// Why a schema or payload could not be walked.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WalkError {
    /// A field type the walker does not handle (e.g. `wstring`).
    #[error("unsupported field type {0:?}")]
    Unsupported(String),
    /// A field refers to a type with no block in the schema.
    #[error("schema has no definition of {0}")]
    Missing(String),
    /// The payload ends before the schema says it should.
    #[error("payload ends early")]
    Short,
    /// Not plain CDR (`00 00` or `00 01`).
    #[error("not a plain CDR payload")]
    Encapsulation,
    /// Nesting deeper than any sane message (a cyclic schema).
    #[error("schema nests too deeply")]
    TooDeep,
}

fn primitive(name: &str) -> Option<Base> {
    Some(match name {
        "bool" | "byte" | "char" | "int8" | "uint8" => Base::Prim(1),
        "int16" | "uint16" => Base::Prim(2),
        "int32" | "uint32" | "float32" => Base::Prim(4),
        "int64" | "uint64" | "float64" => Base::Prim(8),
        "string" => Base::Str,
        _ if name.starts_with("string<=") => Base::Str,
        _ => return None,
    })
}

/// `pkg/msg/Type` or `pkg/Type` -> `pkg/Type`.
fn short_name(full: &str) -> String {
    full.replace("/msg/", "/")
}

fn parse_field(
    type_token: &str,
    package: &str,
    types_seen: &mut Vec<String>,
) -> Result<Field, WalkError> {
    let (base_text, shape) = match type_token.find('[') {
        None => (type_token, Shape::Single),
        Some(i) => {
            let inner = type_token[i + 1..]
                .strip_suffix(']')
                .ok_or_else(|| WalkError::Unsupported(type_token.to_string()))?;
            let shape = if inner.is_empty() || inner.starts_with("<=") {
                Shape::Sequence
            } else {
                Shape::Fixed(
                    inner
                        .parse()
                        .map_err(|_| WalkError::Unsupported(type_token.to_string()))?,
                )
            };
            (&type_token[..i], shape)
        }
    };
    let base = match primitive(base_text) {
        Some(b) => b,
        None if base_text.starts_with("wstring") => {
            return Err(WalkError::Unsupported(base_text.to_string()))
        }
        None => {
            let full = match base_text {
                "time" => "builtin_interfaces/Time".to_string(),
                "duration" => "builtin_interfaces/Duration".to_string(),
                "Header" if package != "std_msgs" => "std_msgs/Header".to_string(),
                t if t.contains('/') => short_name(t),
                t => format!("{package}/{t}"),
            };
            types_seen.push(full.clone());
            Base::Msg(full)
        }
    };
    Ok(Field { base, shape })
}

fn parse_block(text: &str, package: &str, seen: &mut Vec<String>) -> Result<Vec<Field>, WalkError> {
    let mut fields = Vec::new();
    for line in text.lines() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let mut tokens = line.split_whitespace();
        let (Some(ty), Some(name)) = (tokens.next(), tokens.next()) else {
            continue;
        };
        // Constants: `TYPE NAME=VALUE` (or with spaces around `=`).
        if name.contains('=') || tokens.next().is_some_and(|t| t.starts_with('=')) {
            continue;
        }
        fields.push(parse_field(ty, package, seen)?);
    }
    Ok(fields)
}

impl Schema {
    /// Parses the schema text of `type_name` (`pkg/msg/Type`) as rosbag2 stores it.
    pub fn parse(type_name: &str, definition: &str) -> Result<Schema, WalkError> {
        let root = short_name(type_name);
        let mut types = HashMap::new();
        let mut seen = Vec::new();
        let separator = "=".repeat(80);
        let mut blocks: Vec<(String, String)> = Vec::new();
        let mut current = (root.clone(), String::new());
        for line in definition.lines() {
            if line.trim() == separator {
                blocks.push(std::mem::take(&mut current));
                continue;
            }
            if let Some(name) = line.strip_prefix("MSG: ") {
                current.0 = short_name(name.trim());
                continue;
            }
            current.1.push_str(line);
            current.1.push('\n');
        }
        blocks.push(current);
        for (name, text) in blocks {
            if name.is_empty() {
                continue;
            }
            let package = name.split('/').next().unwrap_or("").to_string();
            let fields = parse_block(&text, &package, &mut seen)?;
            types.entry(name).or_insert(fields);
        }
        if let Some(missing) = seen.iter().find(|t| !types.contains_key(*t)) {
            return Err(WalkError::Missing(missing.clone()));
        }
        Ok(Schema { root, types })
    }

    /// Where the message ends in `payload` (which includes the 4-byte header), in bytes
    /// from the payload's start.
    pub fn message_end(&self, payload: &[u8]) -> Result<usize, WalkError> {
        if payload.len() < 4 || payload[0] != 0 || payload[1] > 1 {
            return Err(WalkError::Encapsulation);
        }
        let mut w = Walker {
            body: &payload[4..],
            pos: 0,
            little: payload[1] == 1,
            schema: self,
        };
        w.message(&self.root, 0)?;
        Ok(4 + w.pos)
    }

    /// `payload` without RTPS padding: trailing zero bytes past the message's end (at
    /// most 3, completing a multiple of 4) are dropped. Anything else is returned as is.
    pub fn strip_padding<'a>(&self, payload: &'a [u8]) -> &'a [u8] {
        let n = payload.len();
        if n % 4 != 0 {
            return payload;
        }
        match self.message_end(payload) {
            Ok(end) if end < n && n - end < 4 && payload[end..].iter().all(|b| *b == 0) => {
                &payload[..end]
            }
            _ => payload,
        }
    }
}

struct Walker<'a> {
    body: &'a [u8],
    pos: usize,
    little: bool,
    schema: &'a Schema,
}

impl Walker<'_> {
    fn align(&mut self, n: usize) {
        self.pos = self.pos.div_ceil(n) * n;
    }

    fn skip(&mut self, n: usize) -> Result<(), WalkError> {
        let end = self.pos.checked_add(n).ok_or(WalkError::Short)?;
        if end > self.body.len() {
            return Err(WalkError::Short);
        }
        self.pos = end;
        Ok(())
    }

    fn u32(&mut self) -> Result<usize, WalkError> {
        self.align(4);
        let at = self.pos;
        self.skip(4)?;
        let b = [
            self.body[at],
            self.body[at + 1],
            self.body[at + 2],
            self.body[at + 3],
        ];
        Ok(if self.little {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        } as usize)
    }

    fn message(&mut self, name: &str, depth: usize) -> Result<(), WalkError> {
        if depth > 64 {
            return Err(WalkError::TooDeep);
        }
        let fields = self
            .schema
            .types
            .get(name)
            .ok_or_else(|| WalkError::Missing(name.to_string()))?;
        if fields.is_empty() {
            // rosidl gives empty messages one uint8 member.
            return self.skip(1);
        }
        for f in fields {
            let count = match f.shape {
                Shape::Single => 1,
                Shape::Fixed(n) => n,
                Shape::Sequence => self.u32()?,
            };
            match &f.base {
                Base::Prim(size) => {
                    if count > 0 {
                        self.align(*size);
                        self.skip(size.checked_mul(count).ok_or(WalkError::Short)?)?;
                    }
                }
                Base::Str => {
                    for _ in 0..count {
                        let len = self.u32()?;
                        self.skip(len)?;
                    }
                }
                Base::Msg(inner) => {
                    for _ in 0..count {
                        self.message(inner, depth + 1)?;
                    }
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_generated_type_walks_to_its_exact_length() {
        let mut walked = 0;
        for info in agent_driver_interfaces::TYPES {
            let schema = Schema::parse(info.type_name, info.definition)
                .unwrap_or_else(|e| panic!("{}: {e}", info.type_name));
            for k in 0..6 {
                let json = (info.vtable.sample_json)(k);
                let cdr = (info.vtable.json_to_cdr)(json).unwrap();
                assert_eq!(
                    schema.message_end(&cdr),
                    Ok(cdr.len()),
                    "{} sample {k}",
                    info.type_name
                );
                let mut padded = cdr.clone();
                padded.resize(cdr.len().div_ceil(4) * 4, 0);
                assert_eq!(
                    schema.strip_padding(&padded),
                    &cdr[..],
                    "{}",
                    info.type_name
                );
                walked += 1;
            }
        }
        assert!(walked > 100);
    }

    #[test]
    fn real_trailing_bytes_are_never_dropped() {
        // std_msgs/String "ab": 4 + 4 + 3 = 11 bytes; one padding byte makes 12.
        let s = Schema::parse("std_msgs/msg/String", "string data\n").unwrap();
        let cdr = [0, 1, 0, 0, 3, 0, 0, 0, b'a', b'b', 0];
        assert_eq!(s.message_end(&cdr), Ok(11));
        let mut padded = cdr.to_vec();
        padded.push(0);
        assert_eq!(s.strip_padding(&padded), &cdr[..]);
        // Not zeros past the end: kept.
        let mut odd = cdr.to_vec();
        odd.push(7);
        assert_eq!(s.strip_padding(&odd), &odd[..]);
        // Too short for the schema: kept.
        assert_eq!(s.strip_padding(&cdr[..8]), &cdr[..8]);
        // A bool array whose last element is a real zero is exactly 4-aligned: kept.
        let b = Schema::parse("x/msg/B", "bool[3] flags\n").unwrap();
        let cdr = [0, 1, 0, 0, 1, 0, 0, 0];
        assert_eq!(b.message_end(&cdr), Ok(7));
        assert_eq!(b.strip_padding(&cdr), &cdr[..7]);
        let b4 = Schema::parse("x/msg/B", "bool[4] flags\n").unwrap();
        assert_eq!(b4.strip_padding(&cdr), &cdr[..]);
    }

    #[test]
    fn schema_errors_are_reported() {
        assert!(matches!(
            Schema::parse("x/msg/W", "wstring w\n"),
            Err(WalkError::Unsupported(_))
        ));
        assert!(matches!(
            Schema::parse("x/msg/N", "other_pkg/Thing t\n"),
            Err(WalkError::Missing(_))
        ));
        let c = Schema::parse("x/msg/C", "uint8 A=1\nstring S = \"x\"\nint32 v 5\n").unwrap();
        assert_eq!(c.message_end(&[0, 1, 0, 0, 1, 2, 3, 4]), Ok(8));
        let e = Schema::parse("x/msg/E", "# nothing\n").unwrap();
        assert_eq!(e.message_end(&[0, 1, 0, 0, 0, 0, 0, 0]), Ok(5));
        assert_eq!(
            e.message_end(&[0, 7, 0, 0, 0]),
            Err(WalkError::Encapsulation)
        );
    }
}
