//! What to publish when: the bag's messages grouped into keyframes, the stamp a lockstep
//! wait matches on, and the QoS each topic is offered with. No DDS here.

use std::collections::BTreeSet;
use std::ops::Range;
use std::time::Duration;

use agent_driver_bag::{BagMessage, Durability, History, Qos, Reliability};
use ros2_client::dds::rustdds::bytes::Bytes;
use ros2_client::qos::{
    Durability as DdsDurability, History as DdsHistory, Reliability as DdsReliability, WhenFull,
};
use ros2_client::QosProfile;

/// A `builtin_interfaces/Time` value, the key lockstep matches plans on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Stamp {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds.
    pub nanosec: u32,
}

impl std::fmt::Display for Stamp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}.{:09}", self.sec, self.nanosec)
    }
}

/// The `header.stamp` of a message whose first field is a `std_msgs/Header` (Odometry and
/// every stamped type), read straight from its CDR payload (either byte order). `None`
/// when the payload is too short or not plain CDR.
pub fn header_stamp(cdr: &[u8]) -> Option<Stamp> {
    if cdr.len() < 12 || cdr[0] != 0 {
        return None;
    }
    let word = |at: usize| -> [u8; 4] { [cdr[at], cdr[at + 1], cdr[at + 2], cdr[at + 3]] };
    // The body starts 4-aligned right after the encapsulation header: sec, then nanosec.
    match cdr[1] {
        1 => Some(Stamp {
            sec: i32::from_le_bytes(word(4)),
            nanosec: u32::from_le_bytes(word(8)),
        }),
        0 => Some(Stamp {
            sec: i32::from_be_bytes(word(4)),
            nanosec: u32::from_be_bytes(word(8)),
        }),
        _ => None,
    }
}

/// One message ready to publish.
#[derive(Debug, Clone)]
pub struct PlayMessage {
    /// Index of the topic in the player's topic list.
    pub topic: usize,
    /// The bag's log time (ns since the epoch).
    pub log_time: u64,
    /// CDR payload with its encapsulation header.
    pub data: Bytes,
}

/// Consecutive messages that share a log time (within a tolerance), played as one step
/// (one keyframe in a scenario bag; the planner's `sync::Keyframe` is what it becomes).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PlayGroup {
    /// Log time of its first message.
    pub log_time: u64,
    /// Its messages, as a range of the message list.
    pub messages: Range<usize>,
    /// The header stamp of its message on the lockstep topic, if it has one.
    pub lockstep_stamp: Option<Stamp>,
}

/// Topic selection and start offset for [`select`].
#[derive(Debug, Clone, Default)]
pub struct Selection {
    /// Only these topics (empty: all).
    pub topics: BTreeSet<String>,
    /// Never these.
    pub exclude: BTreeSet<String>,
    /// Skip what was logged earlier than this after the bag's first message.
    pub start_offset: Duration,
}

impl Selection {
    /// Whether a topic is played.
    pub fn wants(&self, topic: &str) -> bool {
        (self.topics.is_empty() || self.topics.contains(topic)) && !self.exclude.contains(topic)
    }
}

/// Turns the bag's messages (log-time order) into the play list: selected topics only,
/// from the start offset on (measured from the bag's first message, as `ros2 bag play`
/// does). `topic_index` maps a bag topic name to the player's topic index (`None`: not
/// played).
pub fn select(
    messages: Vec<BagMessage>,
    selection: &Selection,
    topic_index: impl Fn(&str) -> Option<usize>,
) -> Vec<PlayMessage> {
    let start = messages
        .first()
        .map(|m| m.log_time)
        .unwrap_or(0)
        .saturating_add(u64::try_from(selection.start_offset.as_nanos()).unwrap_or(u64::MAX));
    messages
        .into_iter()
        .filter(|m| m.log_time >= start && selection.wants(&m.topic))
        .filter_map(|m| {
            topic_index(&m.topic).map(|topic| PlayMessage {
                topic,
                log_time: m.log_time,
                data: Bytes::from(m.data),
            })
        })
        .collect()
}

/// Groups the play list into keyframes: a keyframe is a run of messages whose log times
/// are within `tolerance` of its first message (docs/bags.md: all messages of a keyframe
/// share one log time, so the default tolerance is zero). `lockstep_topic` is the player
/// topic index whose header stamp a lockstep wait matches.
pub fn keyframes(
    messages: &[PlayMessage],
    tolerance: Duration,
    lockstep_topic: Option<usize>,
) -> Vec<PlayGroup> {
    let tol = u64::try_from(tolerance.as_nanos()).unwrap_or(u64::MAX);
    let mut out: Vec<PlayGroup> = Vec::new();
    for (i, m) in messages.iter().enumerate() {
        let joins = out
            .last()
            .is_some_and(|k| m.log_time.saturating_sub(k.log_time) <= tol);
        if !joins {
            out.push(PlayGroup {
                log_time: m.log_time,
                messages: i..i,
                lockstep_stamp: None,
            });
        }
        if let Some(k) = out.last_mut() {
            k.messages.end = i + 1;
            if k.lockstep_stamp.is_none() && Some(m.topic) == lockstep_topic {
                k.lockstep_stamp = header_stamp(&m.data);
            }
        }
    }
    out
}

/// The QoS the player offers for a topic recorded with `offered`: reliability and
/// durability as recorded (best effort if any recorded publisher was best effort, transient
/// local only if all were, like rosbag2's player), keep-last with at least `min_depth`
/// (the depth only sizes the writer's queue; it plays no part in matching). A reliable
/// write waits up to `block` for room in the send window.
pub fn offered_profile(offered: &[Qos], min_depth: usize, block: Duration) -> QosProfile {
    let best_effort = offered
        .iter()
        .any(|q| q.reliability == Reliability::BestEffort);
    let transient = !offered.is_empty()
        && offered
            .iter()
            .all(|q| q.durability == Durability::TransientLocal);
    let depth = offered
        .iter()
        .filter(|q| q.history == History::KeepLast)
        .map(|q| q.depth as usize)
        .max()
        .unwrap_or(0)
        .max(min_depth)
        .max(1);
    QosProfile::publisher_default()
        .reliability(if best_effort {
            DdsReliability::BestEffort
        } else {
            DdsReliability::Reliable {
                when_full: WhenFull::Wait(block),
            }
        })
        .durability(if transient {
            DdsDurability::TransientLocal
        } else {
            DdsDurability::Volatile
        })
        .history(DdsHistory::KeepLast { depth })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    fn msg(topic: &str, t: u64, data: Vec<u8>) -> BagMessage {
        BagMessage {
            topic: Arc::from(topic),
            type_name: Arc::from("x/msg/Y"),
            topic_index: 0,
            log_time: t,
            publish_time: t,
            sequence: 0,
            data,
        }
    }

    fn stamped(sec: i32, nanosec: u32) -> Vec<u8> {
        let mut v = vec![0, 1, 0, 0];
        v.extend_from_slice(&sec.to_le_bytes());
        v.extend_from_slice(&nanosec.to_le_bytes());
        v.extend_from_slice(&[4, 0, 0, 0, b'm', b'a', b'p', 0]);
        v
    }

    #[test]
    fn header_stamp_reads_both_byte_orders() {
        assert_eq!(
            header_stamp(&stamped(17, 500_000_000)),
            Some(Stamp {
                sec: 17,
                nanosec: 500_000_000
            })
        );
        let mut be = vec![0, 0, 0, 0];
        be.extend_from_slice(&(-3i32).to_be_bytes());
        be.extend_from_slice(&9u32.to_be_bytes());
        assert_eq!(
            header_stamp(&be),
            Some(Stamp {
                sec: -3,
                nanosec: 9
            })
        );
        assert_eq!(header_stamp(&[0, 1, 0, 0, 1, 2]), None);
        assert_eq!(header_stamp(&[0, 7, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8]), None);
    }

    #[test]
    fn keyframes_group_equal_log_times_and_find_the_odometry_stamp() {
        let bag = vec![
            msg("/odom", 1_000, stamped(1, 0)),
            msg("/grid", 1_000, vec![0, 1, 0, 0]),
            msg("/scene", 1_000, vec![0, 1, 0, 0]),
            msg("/grid", 2_000, vec![0, 1, 0, 0]),
            msg("/odom", 3_000, stamped(3, 5)),
            msg("/scene", 3_010, vec![0, 1, 0, 0]),
        ];
        let topics = ["/odom", "/grid", "/scene"];
        let index = |t: &str| topics.iter().position(|x| *x == t);
        let list = select(bag.clone(), &Selection::default(), index);
        assert_eq!(list.len(), 6);
        let k = keyframes(&list, Duration::ZERO, Some(0));
        assert_eq!(k.len(), 4);
        assert_eq!(k[0].messages, 0..3);
        assert_eq!(k[0].lockstep_stamp, Some(Stamp { sec: 1, nanosec: 0 }));
        assert_eq!(k[1].lockstep_stamp, None);
        assert_eq!(k[2].messages, 4..5);
        assert_eq!(k[3].messages, 5..6);
        // A tolerance merges receive-time jitter of a recorded bag.
        let k = keyframes(&list, Duration::from_nanos(20), Some(0));
        assert_eq!(k.len(), 3);
        assert_eq!(k[2].messages, 4..6);
        assert_eq!(k[2].lockstep_stamp, Some(Stamp { sec: 3, nanosec: 5 }));

        // Topic filter and start offset.
        let sel = Selection {
            topics: ["/odom".to_string(), "/grid".to_string()].into(),
            exclude: ["/grid".to_string()].into(),
            start_offset: Duration::from_nanos(1_500),
        };
        let list = select(bag, &sel, index);
        assert_eq!(list.len(), 1);
        assert_eq!(list[0].log_time, 3_000);
        assert_eq!(list[0].topic, 0);
    }

    #[test]
    fn offered_profile_follows_the_recorded_qos() {
        let block = Duration::from_secs(1);
        let p = offered_profile(&[Qos::transient_local(1)], 10, block);
        assert_eq!(p.durability, DdsDurability::TransientLocal);
        assert!(matches!(p.reliability, DdsReliability::Reliable { .. }));
        assert_eq!(p.history, DdsHistory::KeepLast { depth: 10 });
        let p = offered_profile(&[Qos::best_effort(50)], 10, block);
        assert_eq!(p.reliability, DdsReliability::BestEffort);
        assert_eq!(p.durability, DdsDurability::Volatile);
        assert_eq!(p.history, DdsHistory::KeepLast { depth: 50 });
        let p = offered_profile(&[Qos::transient_local(1), Qos::best_effort(5)], 1, block);
        assert_eq!(p.reliability, DdsReliability::BestEffort);
        assert_eq!(p.durability, DdsDurability::Volatile);
        let p = offered_profile(&[], 0, block);
        assert!(matches!(p.reliability, DdsReliability::Reliable { .. }));
        assert_eq!(p.history, DdsHistory::KeepLast { depth: 1 });
    }
}
