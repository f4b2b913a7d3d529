//! The loop every perception adapter runs: take a message, normalise it, publish the
//! result, and count what was converted and what was dropped (per reason) on
//! `/diagnostics`. Kept here so the adapters only hold their conversion.

use std::collections::BTreeMap;
use std::time::Duration;

use agent_driver_interfaces::RosMessage;

use crate::diagnostics::{Diagnostics, Level};
use crate::{qos, NodeError, RosNode};

/// Items left out of one message, counted per reason.
pub type Drops = BTreeMap<&'static str, u64>;

/// Normalises every `In` arriving on `input` with `normalise` and publishes the result
/// on `output`, until the node shuts down. `/diagnostics` (component `normalise`)
/// reports `converted` and one `dropped_<reason>` counter per reason, once a second.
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
    let publisher = node.publisher::<Out>(output, qos::default())?;
    let diagnostics = Diagnostics::new(node, "normalise")?;
    let converted = diagnostics.counter("converted");
    let builder = diagnostics.builder().clone();
    diagnostics.spawn_periodic(Duration::from_secs(1), || (Level::Ok, "running".into()));
    tracing::info!("{}: {} -> {}", node.name(), sub.topic(), publisher.topic());
    loop {
        let msg = tokio::select! {
            _ = node.wait_for_shutdown() => break,
            (msg, _info) = sub.recv() => msg,
        };
        let (out, drops) = normalise(&msg);
        for (reason, n) in &drops {
            builder.counter(&format!("dropped_{reason}")).add(*n);
            tracing::warn!("dropped {n} item(s): {reason}");
        }
        converted.inc();
        if let Err(e) = publisher.publish(out).await {
            tracing::warn!("publish on {}: {e}", publisher.topic());
        }
    }
    Ok(())
}
