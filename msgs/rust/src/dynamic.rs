//! Conversions by type name between JSON values and CDR bytes, for tools (echo,
//! bag inspection) and for the golden tests that compare with independent encoders.

use serde_json::Value;

use crate::{from_cdr, sample::Sample, to_cdr, RosMessage};

/// Why a dynamic conversion failed.
#[derive(Debug, thiserror::Error)]
pub enum DynamicError {
    /// No generated type has this name.
    #[error("unknown message type `{0}`")]
    UnknownType(String),
    /// The JSON value does not fit the type.
    #[error("JSON does not match {type_name}: {source}")]
    Json {
        /// the type
        type_name: &'static str,
        /// the cause
        source: serde_json::Error,
    },
    /// The CDR bytes do not fit the type.
    #[error("CDR does not match {type_name}: {source}")]
    Cdr {
        /// the type
        type_name: &'static str,
        /// the cause
        source: crate::CdrError,
    },
}

/// Conversion functions of one type.
#[derive(Clone, Copy)]
pub struct VTable {
    /// JSON value -> CDR payload (with encapsulation header)
    pub json_to_cdr: fn(Value) -> Result<Vec<u8>, DynamicError>,
    /// CDR payload -> JSON value
    pub cdr_to_json: fn(&[u8]) -> Result<Value, DynamicError>,
    /// a deterministic sample value (variant `k`) as JSON
    pub sample_json: fn(u32) -> Value,
}

impl VTable {
    /// The functions for `T`.
    pub const fn of<T: RosMessage + Sample>() -> Self {
        Self {
            json_to_cdr: json_to_cdr_of::<T>,
            cdr_to_json: cdr_to_json_of::<T>,
            sample_json: sample_json_of::<T>,
        }
    }
}

fn json_to_cdr_of<T: RosMessage>(value: Value) -> Result<Vec<u8>, DynamicError> {
    let msg: T = serde_json::from_value(value).map_err(|source| DynamicError::Json {
        type_name: T::TYPE_NAME,
        source,
    })?;
    to_cdr(&msg).map_err(|source| DynamicError::Cdr {
        type_name: T::TYPE_NAME,
        source,
    })
}

fn cdr_to_json_of<T: RosMessage>(bytes: &[u8]) -> Result<Value, DynamicError> {
    let msg: T = from_cdr(bytes).map_err(|source| DynamicError::Cdr {
        type_name: T::TYPE_NAME,
        source,
    })?;
    serde_json::to_value(&msg).map_err(|source| DynamicError::Json {
        type_name: T::TYPE_NAME,
        source,
    })
}

fn sample_json_of<T: RosMessage + Sample>(k: u32) -> Value {
    serde_json::to_value(T::sample(k)).unwrap_or(Value::Null)
}

fn lookup(type_name: &str) -> Result<&'static crate::TypeInfo, DynamicError> {
    crate::type_info(type_name).ok_or_else(|| DynamicError::UnknownType(type_name.to_string()))
}

/// Encodes a JSON value (field names as in the `.msg`) as the CDR payload of `type_name`.
pub fn json_to_cdr(type_name: &str, value: Value) -> Result<Vec<u8>, DynamicError> {
    (lookup(type_name)?.vtable.json_to_cdr)(value)
}

/// Decodes a CDR payload of `type_name` into JSON.
pub fn cdr_to_json(type_name: &str, bytes: &[u8]) -> Result<Value, DynamicError> {
    (lookup(type_name)?.vtable.cdr_to_json)(bytes)
}
