//! The loop every perception adapter runs: take a message, normalise it, publish the
//! result, and count what was converted and what was dropped (per reason) on
//! `/diagnostics`. Kept here so the adapters only hold their conversion.

use std::collections::BTreeMap;
use std::time::Duration;

use agent_driver_interfaces::RosMessage;

use crate::diagnostics::{Counter, Diagnostics, Level, StatusBuilder};
use crate::{qos, NodeError, RosNode, RosPublisher};

/// Items left out of one message, counted per reason.
pub type Drops = BTreeMap<&'static str, u64>;

/// The output side of a perception adapter: publishes normalised messages on one topic
/// and counts them on `/diagnostics` (component `normalise`): `converted` and one
/// `dropped_<reason>` counter per reason, reported once a second.
pub struct Relay<Out: RosMessage> {
    publisher: RosPublisher<Out>,
    converted: Counter,
    builder: StatusBuilder,
}

impl<Out: RosMessage> Relay<Out> {
    /// A publisher on `output` and the `normalise` diagnostics of `node`.
    pub fn new(node: &RosNode, output: &str) -> Result<Relay<Out>, NodeError> {
        let publisher = node.publisher::<Out>(output, qos::default())?;
        let diagnostics = Diagnostics::new(node, "normalise")?;
        let converted = diagnostics.counter("converted");
        let builder = diagnostics.builder().clone();
        diagnostics.spawn_periodic(Duration::from_secs(1), || (Level::Ok, "running".into()));
        Ok(Relay {
            publisher,
            converted,
            builder,
        })
    }

    /// The resolved output topic.
    pub fn topic(&self) -> &str {
        self.publisher.topic()
    }

    /// A counter of this relay's diagnostics (for what only one adapter counts).
    pub fn counter(&self, name: &str) -> Counter {
        self.builder.counter(name)
    }

    /// Counts `drops` per reason and one converted message, and publishes `out`
    /// (a failed publish is logged: the next message is not held up by it).
    pub async fn send(&self, out: Out, drops: &Drops) {
        for (reason, n) in drops {
            self.builder.counter(&format!("dropped_{reason}")).add(*n);
            tracing::warn!("dropped {n} item(s): {reason}");
        }
        self.converted.inc();
        if let Err(e) = self.publisher.publish(out).await {
            tracing::warn!("publish on {}: {e}", self.publisher.topic());
        }
    }
}

/// Normalises every `In` arriving on `input` with `normalise` and publishes the result
/// on `output` through a [`Relay`], until the node shuts down.
pub async fn run_normaliser<In, Out, F>(
    node: &RosNode,
    input: &str,
    output: &str,
    mut normalise: F,
) -> Result<(), NodeError>
where
    In: RosMessage,
    Out: RosMessage,
    F: FnMut(&In) -> (Out, Drops),
{
    let sub = node.subscription::<In>(input, qos::default())?;
    let relay = Relay::<Out>::new(node, output)?;
    tracing::info!("{}: {} -> {}", node.name(), sub.topic(), relay.topic());
    while let Some((msg, _info)) = sub.recv_until_shutdown().await {
        let (out, drops) = normalise(&msg);
        relay.send(out, &drops).await;
    }
    Ok(())
}
