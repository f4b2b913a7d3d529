//! `bag_recorder` executable: discovers publishers, subscribes the selected topics with
//! pass-through (raw CDR) readers and writes what arrives into the bag. Exit status 0 when
//! the bag was finished (signal, `--stop-after-messages`, `--max-duration`), 1 on error.

use std::collections::{HashMap, HashSet};
use std::process::ExitCode;
use std::time::{SystemTime, UNIX_EPOCH};

use agent_driver_bag_player::raw::{ros_topic_from_dds, ros_type_from_dds, RawCdr, RawEndpoints};
use agent_driver_bag_recorder::cli::RecorderArgs;
use agent_driver_bag_recorder::{recorded_qos, Recording, TopicSelector};
use agent_driver_runtime::{logging, RosArgs, RosNode};
use anyhow::Context as _;
use clap::Parser as _;
use futures::StreamExt as _;
use ros2_client::dds::rustdds::policy;
use ros2_client::qos::{Durability, History, Reliability, WhenFull};
use ros2_client::QosProfile;
use tokio::sync::mpsc;

#[tokio::main]
async fn main() -> ExitCode {
    match run().await {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("bag_recorder: error: {e:#}");
            ExitCode::from(1)
        }
    }
}

type Received = (usize, RawCdr, u64);

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
        .unwrap_or(0)
}

async fn run() -> anyhow::Result<()> {
    let (ros_args, own) = RosArgs::from_env().context("bad command line")?;
    let args = RecorderArgs::parse_from(own);
    logging::try_init(&ros_args);
    let selector = args.selector()?;
    let node = RosNode::builder("bag_recorder")
        .args(ros_args)
        .build()
        .context("cannot start bag_recorder")?;
    let mut rec = Recording::create(
        &args.output,
        args.writer_options(),
        args.stop_rules()?,
        args.flush_interval()?,
    )
    .with_context(|| format!("cannot create bag {}", args.output.display()))?;
    let endpoints = RawEndpoints::new(&node)?;
    println!("bag_recorder: recording to {}", args.output.display());

    let (tx, mut rx) = mpsc::channel::<Received>(4096);
    let mut subscribed: HashMap<String, usize> = HashMap::new();
    let mut warned: HashSet<String> = HashSet::new();
    let mut discovery = tokio::time::interval(args.discovery_interval()?);
    let reason = loop {
        tokio::select! {
            _ = node.wait_for_shutdown() => break "signal",
            got = rx.recv() => {
                let Some((topic, raw, t)) = got else { break "all readers ended" };
                if rec.write(topic, t, &raw.0)? {
                    break "--stop-after-messages reached";
                }
            }
            _ = discovery.tick() => {
                discover(&endpoints, &selector, &args, &mut rec, &mut subscribed, &mut warned, &tx)?;
                if rec.tick()? {
                    break "--max-duration reached";
                }
            }
        }
    };
    // Keep what already arrived, unless the message limit says otherwise.
    if reason != "--stop-after-messages reached" {
        while let Ok((topic, raw, t)) = rx.try_recv() {
            if rec.write(topic, t, &raw.0)? {
                break;
            }
        }
    }
    let (messages, topics, path) = (rec.message_count(), rec.topic_count(), rec.path());
    rec.finish()
        .with_context(|| format!("cannot finish bag {}", path.display()))?;
    println!(
        "bag_recorder: finished {}: {messages} messages on {topics} topics ({reason})",
        path.display()
    );
    Ok(())
}

/// Subscribes every newly discovered publisher's topic that the selector wants.
fn discover(
    endpoints: &RawEndpoints,
    selector: &TopicSelector,
    args: &RecorderArgs,
    rec: &mut Recording,
    subscribed: &mut HashMap<String, usize>,
    warned: &mut HashSet<String>,
    tx: &mpsc::Sender<Received>,
) -> anyhow::Result<()> {
    for w in endpoints.participant().discovered_writers() {
        let data = &w.publication_topic_data;
        let Some(topic) = ros_topic_from_dds(&data.topic_name) else {
            continue;
        };
        if subscribed.contains_key(&topic) || !selector.wants(&topic) {
            continue;
        }
        let Some(type_name) = ros_type_from_dds(&data.type_name) else {
            continue;
        };
        let Some(definition) = agent_driver_interfaces::definition_of(&type_name) else {
            if warned.insert(topic.clone()) {
                println!("bag_recorder: {topic}: type {type_name} is unknown here, not recorded");
            }
            continue;
        };
        // DDS defaults when the offer does not say: a writer is reliable and volatile.
        let reliable = !matches!(data.reliability, Some(policy::Reliability::BestEffort));
        let transient = matches!(
            data.durability,
            Some(
                policy::Durability::TransientLocal
                    | policy::Durability::Transient
                    | policy::Durability::Persistent
            )
        );
        let qos = QosProfile::subscription_default()
            .reliability(if reliable {
                Reliability::Reliable {
                    when_full: WhenFull::DEFAULT,
                }
            } else {
                Reliability::BestEffort
            })
            .durability(if transient {
                Durability::TransientLocal
            } else {
                Durability::Volatile
            })
            .history(History::KeepLast {
                depth: args.depth.max(1),
            });
        let index = rec.add_topic(
            &topic,
            &type_name,
            definition,
            &[recorded_qos(reliable, transient)],
        )?;
        let sub = endpoints.subscription(&topic, &type_name, &qos)?;
        subscribed.insert(topic.clone(), index);
        println!(
            "bag_recorder: subscribed {topic} [{type_name}] ({}, {})",
            if reliable { "reliable" } else { "best_effort" },
            if transient {
                "transient_local"
            } else {
                "volatile"
            }
        );
        let tx = tx.clone();
        tokio::spawn(async move {
            let stream = sub.stream();
            futures::pin_mut!(stream);
            while let Some(r) = stream.next().await {
                match r {
                    Ok(raw) => {
                        if tx.send((index, raw, now_ns())).await.is_err() {
                            break;
                        }
                    }
                    Err(e) => tracing::warn!("{}: {e}", sub.topic()),
                }
            }
        });
    }
    Ok(())
}
