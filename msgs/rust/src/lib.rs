//! Rust types of every ROS 2 interface agent_driver uses, generated at build time from
//! the `.msg` / `.srv` files in `msgs/` (the single source of truth).
//!
//! Each message is a serde struct whose fields follow the definition order, so it
//! serialises to the exact CDR bytes of ROS 2 (checked against the Python `rosbags`
//! package by the golden tests). Each type also knows its ROS and DDS type names and
//! the `ros2msg` schema text that rosbag2 stores.
//!
//! ```
//! use agent_driver_interfaces::{from_cdr, to_cdr, std_msgs::msg::Header, RosMessage};
//!
//! let mut header = Header::default();
//! header.frame_id = "base_link".into();
//! let bytes = to_cdr(&header).unwrap();
//! assert_eq!(&bytes[..4], &[0, 1, 0, 0]); // CDR little-endian encapsulation
//! assert_eq!(from_cdr::<Header>(&bytes).unwrap(), header);
//! assert_eq!(Header::DDS_TYPE_NAME, "std_msgs::msg::dds_::Header_");
//! ```

#![allow(clippy::all, clippy::pedantic)]
#![allow(missing_docs)]

use std::fmt::Debug;

use serde::{de::DeserializeOwned, Serialize};

pub mod dynamic;
pub mod sample;
pub mod sync;
pub mod time;
pub mod topics;

include!(concat!(env!("OUT_DIR"), "/generated.rs"));

/// A ROS 2 message type (services' request and response halves included).
pub trait RosMessage:
    Serialize + DeserializeOwned + Clone + Default + Debug + PartialEq + Send + Sync + 'static
{
    /// ROS package, e.g. `std_msgs`.
    const PACKAGE: &'static str;
    /// Type name within the package, e.g. `Header` (services: `SetBool_Request`).
    const NAME: &'static str;
    /// Full ROS name, e.g. `std_msgs/msg/Header`.
    const TYPE_NAME: &'static str;
    /// DDS type name as rmw uses it, e.g. `std_msgs::msg::dds_::Header_`.
    const DDS_TYPE_NAME: &'static str;
    /// `ros2msg` schema text with the `====\nMSG: pkg/Type` blocks of its dependencies.
    const DEFINITION: &'static str;
}

/// A ROS 2 service type.
pub trait RosService {
    /// The request message.
    type Request: RosMessage;
    /// The response message.
    type Response: RosMessage;
    /// ROS package.
    const PACKAGE: &'static str;
    /// Service name within the package, e.g. `SetBool`.
    const NAME: &'static str;
    /// Full ROS name, e.g. `std_srvs/srv/SetBool`.
    const TYPE_NAME: &'static str;
}

/// Static facts about one generated message type, for lookups by name.
#[derive(Clone, Copy)]
pub struct TypeInfo {
    /// `pkg/msg/Type` (or `pkg/srv/Type_Request`)
    pub type_name: &'static str,
    /// `pkg::msg::dds_::Type_`
    pub dds_type_name: &'static str,
    /// `ros2msg` schema text
    pub definition: &'static str,
    /// conversions by type name (JSON <-> CDR), for tools and tests
    pub vtable: dynamic::VTable,
}

impl Debug for TypeInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TypeInfo")
            .field("type_name", &self.type_name)
            .field("dds_type_name", &self.dds_type_name)
            .finish_non_exhaustive()
    }
}

/// Looks a type up by its ROS name (`pkg/msg/Type`; `pkg/Type` is accepted too).
pub fn type_info(type_name: &str) -> Option<&'static TypeInfo> {
    let full = normalize_type_name(type_name);
    TYPES.iter().find(|t| t.type_name == full)
}

/// The `ros2msg` schema text of a type, by ROS name.
pub fn definition_of(type_name: &str) -> Option<&'static str> {
    type_info(type_name).map(|t| t.definition)
}

fn normalize_type_name(type_name: &str) -> String {
    let parts: Vec<&str> = type_name.split('/').collect();
    match parts.as_slice() {
        [pkg, name] => format!("{pkg}/msg/{name}"),
        _ => type_name.to_string(),
    }
}

/// Why CDR bytes could not be produced or read.
#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    /// The payload is shorter than the 4-byte encapsulation header.
    #[error("CDR payload of {0} bytes has no 4-byte encapsulation header")]
    MissingHeader(usize),
    /// The encapsulation is not plain CDR (XCDR2 or parameter lists are not ROS 2 messages).
    #[error("unsupported CDR encapsulation {0:02x} {1:02x}")]
    UnsupportedEncapsulation(u8, u8),
    /// The body does not match the type.
    #[error("CDR body does not match the type: {0}")]
    Encoding(#[from] cdr_encoding::Error),
}

/// Serialises a message as ROS 2 does on the wire and in bags: the 4-byte
/// encapsulation header `00 01 00 00` (CDR, little endian), then the CDR body.
pub fn to_cdr<T: Serialize>(msg: &T) -> Result<Vec<u8>, CdrError> {
    let body = cdr_encoding::to_vec::<T, byteorder::LittleEndian>(msg)?;
    let mut out = Vec::with_capacity(body.len() + 4);
    out.extend_from_slice(&[0, 1, 0, 0]);
    out.extend_from_slice(&body);
    Ok(out)
}

/// Reads a payload written by [`to_cdr`] or any ROS 2 peer (little or big endian).
pub fn from_cdr<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, CdrError> {
    if bytes.len() < 4 {
        return Err(CdrError::MissingHeader(bytes.len()));
    }
    let body = &bytes[4..];
    match (bytes[0], bytes[1]) {
        (0, 1) => Ok(cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body)?.0),
        (0, 0) => Ok(cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body)?.0),
        (a, b) => Err(CdrError::UnsupportedEncapsulation(a, b)),
    }
}
