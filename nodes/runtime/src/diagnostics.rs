//! Health on `/diagnostics` (`diagnostic_msgs/DiagnosticArray`): a status line plus
//! named counters (dropped items, lost frames, fallbacks...) that any task can bump.

use agent_driver_interfaces::sync::LockExt;
use agent_driver_interfaces::topics;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use agent_driver_interfaces::diagnostic_msgs::msg::{DiagnosticArray, DiagnosticStatus, KeyValue};
use agent_driver_interfaces::std_msgs::msg::Header;

use crate::error::{NodeError, PublishError};
use crate::node::{RosNode, RosPublisher};
use crate::qos;

/// A shared counter; clones count into the same value.
#[derive(Clone, Debug, Default)]
pub struct Counter(Arc<AtomicU64>);

impl Counter {
    /// Adds one.
    pub fn inc(&self) {
        self.add(1);
    }

    /// Adds `n`.
    pub fn add(&self, n: u64) {
        self.0.fetch_add(n, Ordering::Relaxed);
    }

    /// The current value.
    pub fn get(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }
}

/// Diagnostic level (`diagnostic_msgs/DiagnosticStatus` constants).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    /// `OK`
    Ok,
    /// `WARN`
    Warn,
    /// `ERROR`
    Error,
    /// `STALE`
    Stale,
}

impl Level {
    /// The wire value.
    pub fn code(self) -> u8 {
        match self {
            Level::Ok => DiagnosticStatus::OK,
            Level::Warn => DiagnosticStatus::WARN,
            Level::Error => DiagnosticStatus::ERROR,
            Level::Stale => DiagnosticStatus::STALE,
        }
    }
}

/// Builds [`DiagnosticStatus`] values for one component; publishing is separate so the
/// building is testable without DDS.
#[derive(Clone, Debug)]
pub struct StatusBuilder {
    name: String,
    hardware_id: String,
    counters: Arc<Mutex<Vec<(String, Counter)>>>,
}

impl StatusBuilder {
    /// Status name `"<node>: <component>"`, as diagnostic_updater names them.
    pub fn new(node_name: &str, component: &str) -> Self {
        StatusBuilder {
            name: format!("{node_name}: {component}"),
            hardware_id: String::new(),
            counters: Arc::default(),
        }
    }

    /// The counter `key` (created at zero on first use); it is reported in every status.
    pub fn counter(&self, key: &str) -> Counter {
        let mut c = self.counters.lock_or_recover();
        if let Some((_, counter)) = c.iter().find(|(k, _)| k == key) {
            return counter.clone();
        }
        let counter = Counter::default();
        c.push((key.to_owned(), counter.clone()));
        counter
    }

    /// One status: `level`, `message`, then every counter, then `extra` key/values.
    pub fn status(
        &self,
        level: Level,
        message: &str,
        extra: &[(&str, String)],
    ) -> DiagnosticStatus {
        let counters = self.counters.lock_or_recover();
        let values = counters
            .iter()
            .map(|(k, c)| KeyValue {
                key: k.clone(),
                value: c.get().to_string(),
            })
            .chain(extra.iter().map(|(k, v)| KeyValue {
                key: (*k).to_owned(),
                value: v.clone(),
            }))
            .collect();
        DiagnosticStatus {
            level: level.code(),
            name: self.name.clone(),
            message: message.to_owned(),
            hardware_id: self.hardware_id.clone(),
            values,
        }
    }
}

/// A `/diagnostics` publisher for one component of a node.
pub struct Diagnostics {
    builder: StatusBuilder,
    publisher: RosPublisher<DiagnosticArray>,
    node: RosNode,
}

impl Diagnostics {
    /// Publishes on `/diagnostics` (remappable) for `component` of `node`.
    pub fn new(node: &RosNode, component: &str) -> Result<Self, NodeError> {
        Ok(Diagnostics {
            builder: StatusBuilder::new(node.name(), component),
            publisher: node.publisher(topics::DIAGNOSTICS, qos::default())?,
            node: node.clone(),
        })
    }

    /// The counter `key`, reported with every status.
    pub fn counter(&self, key: &str) -> Counter {
        self.builder.counter(key)
    }

    /// The status builder (for tests or custom arrays).
    pub fn builder(&self) -> &StatusBuilder {
        &self.builder
    }

    /// Publishes one status now, stamped with [`RosNode::now`].
    pub fn publish(
        &self,
        level: Level,
        message: &str,
        extra: &[(&str, String)],
    ) -> Result<(), PublishError> {
        self.publisher.try_publish(DiagnosticArray {
            header: Header {
                stamp: self.node.now(),
                frame_id: String::new(),
            },
            status: vec![self.builder.status(level, message, extra)],
        })
    }

    /// Publishes `report()` every `period` until the node stops.
    pub fn spawn_periodic<F>(self, period: Duration, mut report: F) -> tokio::task::JoinHandle<()>
    where
        F: FnMut() -> (Level, String) + Send + 'static,
    {
        let stop = self.node.shutdown().clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(period);
            loop {
                tokio::select! {
                    _ = stop.wait() => break,
                    _ = tick.tick() => {
                        let (level, msg) = report();
                        if let Err(e) = self.publish(level, &msg, &[]) {
                            tracing::warn!("{e}");
                        }
                    }
                }
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_reports_counters_then_extras() {
        let b = StatusBuilder::new("planner", "frames");
        let dropped = b.counter("dropped_frames");
        dropped.inc();
        b.counter("dropped_frames").add(2);
        b.counter("fallbacks");
        let s = b.status(Level::Warn, "slow", &[("latency_ms", "812".into())]);
        assert_eq!(s.level, DiagnosticStatus::WARN);
        assert_eq!(s.name, "planner: frames");
        let kv: Vec<(&str, &str)> = s
            .values
            .iter()
            .map(|k| (k.key.as_str(), k.value.as_str()))
            .collect();
        assert_eq!(
            kv,
            [
                ("dropped_frames", "3"),
                ("fallbacks", "0"),
                ("latency_ms", "812")
            ]
        );
        assert_eq!(dropped.get(), 3);
    }
}
