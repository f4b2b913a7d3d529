//! Publishing and subscribing serialized messages as they are, without decoding them.
//!
//! ros2-client only offers typed endpoints (serde through its CDR adapter), so these
//! endpoints are made on the node's RustDDS participant with a pass-through adapter: the
//! writer sends the recorded CDR body unchanged after the encapsulation header, and the
//! reader hands back the received body with its header. Any ROS type can be carried,
//! including ones this crate has no Rust type for.
//!
//! One limit of RustDDS: the two option bytes of the encapsulation header are not passed
//! through (the writer always sends `00 00`, the reader does not expose what it got), so
//! the header is rebuilt as `00 0N 00 00` with the received representation id. Every
//! ROS 2 writer on a little-endian host sends `00 01 00 00` for plain CDR anyway.

use std::convert::Infallible;
use std::time::Duration;

use agent_driver_runtime::names::NameKind;
use agent_driver_runtime::RosNode;
use futures::{Stream, StreamExt};
use ros2_client::dds::rustdds::{
    self, bytes::Bytes, no_key, DomainParticipant, QosPolicies, QosPolicyBuilder,
    RepresentationIdentifier,
};
use ros2_client::{MessageTypeName, QosProfile};

/// Errors of the raw endpoints.
#[derive(Debug, thiserror::Error)]
pub enum RawError {
    /// The type name is not `pkg/msg/Type`.
    #[error("invalid ROS type name {0:?}: expected pkg/msg/Type")]
    TypeName(String),
    /// The topic name cannot be resolved (remapping, namespace).
    #[error("topic {topic}: {reason}")]
    Name {
        /// The topic as given.
        topic: String,
        /// Why.
        reason: String,
    },
    /// RustDDS refused to create an entity.
    #[error("DDS: {0}")]
    Dds(String),
    /// The payload is not plain little-endian CDR with its 4-byte header.
    #[error("payload of {len} bytes on {topic} is not little-endian CDR (header {head:02x?}); only 00 01 payloads can be replayed as they are")]
    Encapsulation {
        /// The topic.
        topic: String,
        /// Payload length.
        len: usize,
        /// The first bytes.
        head: Vec<u8>,
    },
    /// Writing a sample failed (for a reliable topic: no room in the send window in time).
    #[error("publishing on {topic} failed: {reason}")]
    Write {
        /// The topic.
        topic: String,
        /// What RustDDS said.
        reason: String,
    },
}

/// A serialized message: the CDR payload **including** its 4-byte encapsulation header,
/// as rosbag2 stores it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawCdr(pub Bytes);

/// The pass-through RustDDS adapter for [`RawCdr`].
pub struct RawAdapter;

impl no_key::SerializerAdapter<RawCdr> for RawAdapter {
    type Error = Infallible;

    fn output_encoding() -> RepresentationIdentifier {
        RepresentationIdentifier::CDR_LE
    }

    fn to_bytes(value: &RawCdr) -> Result<Bytes, Infallible> {
        // RustDDS writes the encapsulation header itself; callers checked it is `00 01`.
        Ok(value.0.slice(4.min(value.0.len())..))
    }
}

impl no_key::DeserializerAdapter<RawCdr> for RawAdapter {
    type Error = Infallible;
    type Decoded = RawCdr;

    fn supported_encodings() -> &'static [RepresentationIdentifier] {
        &[
            RepresentationIdentifier::CDR_LE,
            RepresentationIdentifier::CDR_BE,
        ]
    }

    fn transform_decoded(decoded: RawCdr) -> RawCdr {
        decoded
    }
}

/// Decoder of [`RawAdapter`]: prefixes the body with its encapsulation header.
#[derive(Clone, Copy)]
pub struct RawDecoder;

impl<'de> no_key::Decode<'de, RawCdr> for RawDecoder {
    type Error = Infallible;

    fn decode_bytes(
        self,
        input_bytes: &'de [u8],
        encoding: RepresentationIdentifier,
    ) -> Result<RawCdr, Infallible> {
        Ok(RawCdr(with_header(encoding.to_bytes(), input_bytes)))
    }
}

impl no_key::DefaultDecoder<RawCdr> for RawAdapter {
    type Decoder = RawDecoder;
    const DECODER: RawDecoder = RawDecoder;
}

/// `[representation id (2 bytes), 0, 0]` followed by `body`.
pub fn with_header(representation: [u8; 2], body: &[u8]) -> Bytes {
    let mut out = Vec::with_capacity(body.len() + 4);
    out.extend_from_slice(&representation);
    out.extend_from_slice(&[0, 0]);
    out.extend_from_slice(body);
    Bytes::from(out)
}

/// Whether `payload` can be sent as it is: plain little-endian CDR (`00 01`, any options).
pub fn is_cdr_le(payload: &[u8]) -> bool {
    payload.len() >= 4 && payload[0] == 0 && payload[1] == 1
}

/// `pkg::msg::dds_::Type_` for `pkg/msg/Type`.
pub fn dds_type_name(ros_type: &str) -> Result<String, RawError> {
    let (pkg, name) = split_type(ros_type)?;
    Ok(MessageTypeName::new(pkg, name).dds_msg_type())
}

/// `pkg/msg/Type` for the DDS type name `pkg::msg::dds_::Type_`; `None` for names that
/// are not ROS message types.
pub fn ros_type_from_dds(dds_type: &str) -> Option<String> {
    let parts: Vec<&str> = dds_type.split("::").collect();
    match parts.as_slice() {
        [pkg, kind, "dds_", name] if !pkg.is_empty() && name.len() > 1 && name.ends_with('_') => {
            Some(format!("{pkg}/{kind}/{}", &name[..name.len() - 1]))
        }
        _ => None,
    }
}

fn split_type(ros_type: &str) -> Result<(&str, &str), RawError> {
    let parts: Vec<&str> = ros_type.split('/').collect();
    match parts.as_slice() {
        [pkg, "msg", name] if !pkg.is_empty() && !name.is_empty() => Ok((pkg, name)),
        _ => Err(RawError::TypeName(ros_type.to_string())),
    }
}

/// `rt/a/b` for the ROS topic `/a/b`.
pub fn dds_topic_name(topic: &str) -> String {
    format!("rt/{}", topic.trim_start_matches('/'))
}

/// The ROS topic `/a/b` for the DDS topic `rt/a/b`; `None` for non-topic DDS names
/// (services, discovery).
pub fn ros_topic_from_dds(dds_topic: &str) -> Option<String> {
    dds_topic
        .strip_prefix("rt/")
        .filter(|rest| !rest.is_empty())
        .map(|rest| format!("/{rest}"))
}

/// Makes raw endpoints on a node's participant (one DDS publisher and subscriber shared
/// by all of them).
pub struct RawEndpoints {
    node: RosNode,
    participant: DomainParticipant,
    publisher: rustdds::Publisher,
    subscriber: rustdds::Subscriber,
}

fn dds_err(e: impl std::fmt::Display) -> RawError {
    RawError::Dds(e.to_string())
}

impl RawEndpoints {
    /// Endpoints of `node`.
    pub fn new(node: &RosNode) -> Result<Self, RawError> {
        let participant = node.context().ros2_context().domain_participant();
        let qos = QosPolicyBuilder::new().build();
        let publisher = participant.create_publisher(&qos).map_err(dds_err)?;
        let subscriber = participant.create_subscriber(&qos).map_err(dds_err)?;
        Ok(RawEndpoints {
            node: node.clone(),
            participant,
            publisher,
            subscriber,
        })
    }

    /// The node's participant.
    pub fn participant(&self) -> &DomainParticipant {
        &self.participant
    }

    fn topic(
        &self,
        topic: &str,
        ros_type: &str,
        qos: &QosProfile,
    ) -> Result<(String, rustdds::Topic), RawError> {
        let resolved = self
            .node
            .names()
            .resolve(topic, NameKind::Topic)
            .map_err(|e| RawError::Name {
                topic: topic.to_string(),
                reason: e.to_string(),
            })?;
        let (pkg, name) = split_type(ros_type)?;
        let dds_topic = self
            .node
            .context()
            .ros2_context()
            .create_topic(
                dds_topic_name(&resolved),
                MessageTypeName::new(pkg, name),
                qos,
            )
            .map_err(|e| RawError::Dds(format!("topic {resolved}: {e}")))?;
        Ok((resolved, dds_topic))
    }

    /// A writer for `ros_type` on `topic` (remapped like every name of the node).
    pub fn publisher(
        &self,
        topic: &str,
        ros_type: &str,
        qos: &QosProfile,
    ) -> Result<RawPublisher, RawError> {
        let (resolved, dds_topic) = self.topic(topic, ros_type, qos)?;
        let writer = self
            .publisher
            .create_datawriter_no_key::<RawCdr, RawAdapter>(
                &dds_topic,
                Some(QosPolicies::from(qos)),
            )
            .map_err(|e| RawError::Dds(format!("writer {resolved}: {e}")))?;
        Ok(RawPublisher {
            writer,
            participant: self.participant.clone(),
            dds_topic: dds_topic_name(&resolved),
            topic: resolved,
        })
    }

    /// A reader for `ros_type` on `topic`.
    pub fn subscription(
        &self,
        topic: &str,
        ros_type: &str,
        qos: &QosProfile,
    ) -> Result<RawSubscription, RawError> {
        let (resolved, dds_topic) = self.topic(topic, ros_type, qos)?;
        let reader = self
            .subscriber
            .create_simple_datareader_no_key::<RawCdr, RawAdapter>(
                &dds_topic,
                Some(QosPolicies::from(qos)),
            )
            .map_err(|e| RawError::Dds(format!("reader {resolved}: {e}")))?;
        Ok(RawSubscription {
            reader,
            topic: resolved,
        })
    }
}

/// A writer of serialized messages.
pub struct RawPublisher {
    writer: no_key::DataWriter<RawCdr, RawAdapter>,
    participant: DomainParticipant,
    topic: String,
    dds_topic: String,
}

impl RawPublisher {
    /// The resolved topic name.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// Sends `payload` (CDR with its header, which must be `00 01`).
    pub async fn publish(&self, payload: Bytes) -> Result<(), RawError> {
        if !is_cdr_le(&payload) {
            return Err(RawError::Encapsulation {
                topic: self.topic.clone(),
                len: payload.len(),
                head: payload.iter().take(4).copied().collect(),
            });
        }
        self.writer
            .async_write(RawCdr(payload), None)
            .await
            .map_err(|e| RawError::Write {
                topic: self.topic.clone(),
                reason: e.to_string(),
            })
    }

    /// Subscriptions of other participants discovered on this topic.
    pub fn subscription_count(&self) -> usize {
        self.participant
            .discovered_readers()
            .iter()
            .filter(|r| r.subscription_topic_data.topic_name == self.dds_topic)
            .count()
    }

    /// Waits until every sample written so far is acknowledged by the matched reliable
    /// readers, or `timeout` passes; true when they all acknowledged.
    pub async fn wait_for_acks(&self, timeout: Duration) -> bool {
        matches!(
            tokio::time::timeout(timeout, self.writer.async_wait_for_acknowledgments()).await,
            Ok(Ok(true))
        )
    }
}

/// A reader of serialized messages.
pub struct RawSubscription {
    reader: no_key::SimpleDataReader<RawCdr, RawAdapter>,
    topic: String,
}

impl RawSubscription {
    /// The resolved topic name.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// The samples as they arrive (a read error is one item, reading goes on).
    pub fn stream(&self) -> impl Stream<Item = Result<RawCdr, String>> + '_ {
        self.reader
            .as_async_stream()
            .map(|r| r.map(|dcc| dcc.into_value()).map_err(|e| e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ros2_client::dds::rustdds::no_key::{DeserializerAdapter, SerializerAdapter};

    #[test]
    fn adapter_passes_bytes_through() {
        let payload = Bytes::from_static(&[0, 1, 0, 0, 5, 0, 0, 0, b'h', b'e', b'l', b'l', b'o']);
        let body = RawAdapter::to_bytes(&RawCdr(payload.clone())).unwrap();
        assert_eq!(&body[..], &payload[4..]);
        let back = RawAdapter::from_bytes(&body, RepresentationIdentifier::CDR_LE).unwrap();
        assert_eq!(back.0, payload);
        let be = RawAdapter::from_bytes(&body, RepresentationIdentifier::CDR_BE).unwrap();
        assert_eq!(&be.0[..4], &[0, 0, 0, 0]);
    }

    #[test]
    fn names_map_both_ways() {
        assert_eq!(
            dds_type_name("nav_msgs/msg/Odometry").unwrap(),
            "nav_msgs::msg::dds_::Odometry_"
        );
        assert!(dds_type_name("nav_msgs/Odometry").is_err());
        assert_eq!(
            ros_type_from_dds("agent_driver_msgs::msg::dds_::OccupancyForecast_").as_deref(),
            Some("agent_driver_msgs/msg/OccupancyForecast")
        );
        assert_eq!(ros_type_from_dds("DCPSParticipant"), None);
        assert_eq!(dds_topic_name("/a/b"), "rt/a/b");
        assert_eq!(ros_topic_from_dds("rt/a/b").as_deref(), Some("/a/b"));
        assert_eq!(ros_topic_from_dds("rq/a/bRequest"), None);
        assert!(is_cdr_le(&[0, 1, 0, 0]));
        assert!(is_cdr_le(&[0, 1, 0, 3, 1]));
        assert!(!is_cdr_le(&[0, 0, 0, 0]));
        assert!(!is_cdr_le(&[0, 1]));
    }
}
