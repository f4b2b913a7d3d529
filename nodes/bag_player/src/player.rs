//! The playback loop: open the bag, make one raw writer per topic, wait for subscribers,
//! publish keyframe by keyframe (timed or lockstep) with `/clock`, and count what happened.

use agent_driver_interfaces::topics;
use std::collections::HashSet;
use std::fmt;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use agent_driver_bag::{BagReader, Damage};
use agent_driver_interfaces::agent_driver_msgs::msg::PlanResult;
use agent_driver_interfaces::rosgraph_msgs::msg::Clock;
use agent_driver_runtime::node::time_from_nanos;
use agent_driver_runtime::{qos, RosNode, RosPublisher, RosSubscription};
use tokio::sync::{mpsc, Mutex};

use crate::raw::{RawEndpoints, RawPublisher};
use crate::schedule::{self, PlayGroup, PlayMessage, Selection, Stamp};

/// Everything the player needs to know (see [`crate::cli::PlayerArgs`] for the meaning).
#[derive(Debug, Clone)]
pub struct PlayerOptions {
    /// Bag directory, `.mcap` or `.db3` file.
    pub bag: PathBuf,
    /// Speed factor of the recorded timing.
    pub rate: f64,
    /// Wait for a PlanResult after each keyframe that has a lockstep-topic message.
    pub lockstep: bool,
    /// Bound of each lockstep wait.
    pub lockstep_timeout: Duration,
    /// Topic whose header stamp keys the wait.
    pub lockstep_topic: String,
    /// Topic of the planner's PlanResult.
    pub plan_topic: String,
    /// Log-time tolerance that still joins a message to its keyframe.
    pub keyframe_tolerance: Duration,
    /// How many times to play (`None`: until interrupted).
    pub loops: Option<u64>,
    /// Topics and start offset.
    pub selection: Selection,
    /// Bound of the wait for subscribers before the first keyframe.
    pub wait_timeout: Duration,
    /// Topics that need a subscriber before playing (empty: all played topics).
    pub wait_for: Vec<String>,
    /// Pause after the wait, so new peers finish matching.
    pub settle: Duration,
    /// Publish `/clock`.
    pub clock: bool,
    /// `/clock` rate between keyframes (0: once per keyframe).
    pub clock_hz: f64,
    /// Smallest writer queue depth.
    pub min_depth: usize,
    /// How long a reliable write may wait for window space.
    pub publish_timeout: Duration,
    /// Time between progress lines (zero: none).
    pub progress_interval: Duration,
}

/// What a run did; printed as the last line.
#[derive(Debug, Clone, Default)]
pub struct Summary {
    /// Keyframes published (over all loops).
    pub keyframes: u64,
    /// Keyframes in one pass of the bag.
    pub keyframes_per_loop: u64,
    /// Messages published.
    pub messages: u64,
    /// Bytes of payload published.
    pub bytes: u64,
    /// Lockstep waits started.
    pub lockstep_waits: u64,
    /// Waits that ended with the matching PlanResult.
    pub lockstep_matched: u64,
    /// Waits that ended by timeout.
    pub lockstep_timeouts: u64,
    /// Seconds from a keyframe's last message to its PlanResult, per matched wait: the
    /// whole graph's latency (adapters, planner, its service calls, DDS both ways).
    pub lockstep_latencies: Vec<f64>,
    /// Writes that failed (the message was not sent).
    pub publish_errors: u64,
    /// Complete passes over the bag.
    pub loops: u64,
    /// Topics that had no subscriber when playing started.
    pub topics_without_subscriber: Vec<String>,
    /// Whether SIGINT/SIGTERM ended the run early.
    pub interrupted: bool,
    /// What the reader could not read.
    pub damage: Vec<Damage>,
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "bag_player summary: keyframes={} messages={} bytes={} loops={} lockstep_waits={} \
             lockstep_matched={} lockstep_timeouts={} publish_errors={} damaged={}{}",
            self.keyframes,
            self.messages,
            self.bytes,
            self.loops,
            self.lockstep_waits,
            self.lockstep_matched,
            self.lockstep_timeouts,
            self.publish_errors,
            if self.damage.is_empty() { "no" } else { "yes" },
            if self.interrupted { " interrupted" } else { "" },
        )?;
        if !self.lockstep_latencies.is_empty() {
            let mut v = self.lockstep_latencies.clone();
            v.sort_by(f64::total_cmp);
            let rank = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
            write!(
                f,
                " lockstep_latency_ms_median={:.2} lockstep_latency_ms_p99={:.2}",
                rank(0.5) * 1e3,
                rank(0.99) * 1e3
            )?;
        }
        Ok(())
    }
}

/// Why the player could not run at all.
#[derive(Debug, thiserror::Error)]
pub enum PlayError {
    /// The bag cannot be opened (not a bag, unreadable, no readable storage file in it).
    #[error("cannot open bag: {0}")]
    Open(#[from] agent_driver_bag::BagError),
    /// Nothing to play after filtering.
    #[error("{0}: no readable messages on the selected topics")]
    Empty(PathBuf),
    /// A DDS entity could not be made.
    #[error(transparent)]
    Raw(#[from] crate::raw::RawError),
    /// The node refused an endpoint.
    #[error(transparent)]
    Node(#[from] agent_driver_runtime::NodeError),
}

struct Topic {
    name: String,
    publisher: RawPublisher,
}

/// Plays the bag on `node` and returns what happened. Damage in the bag does not stop the
/// run (everything readable is played; see [`Summary::damage`]).
pub async fn play(node: &RosNode, opts: &PlayerOptions) -> Result<Summary, PlayError> {
    let reader = BagReader::open(&opts.bag)?;
    let damage = reader.damage().to_vec();
    for d in &damage {
        tracing::error!("damaged bag: {d}");
        eprintln!("bag_player: damaged bag: {d}");
    }

    let endpoints = RawEndpoints::new(node)?;
    let mut topics: Vec<Topic> = Vec::new();
    let mut index_of = std::collections::HashMap::new();
    for info in reader.topics() {
        if !opts.selection.wants(&info.name) || info.message_count == 0 {
            continue;
        }
        if info.type_name.is_empty() {
            tracing::warn!("{}: no schema in the bag, not played", info.name);
            continue;
        }
        if let Some(e) = &info.qos_error {
            tracing::warn!(
                "{}: recorded QoS unreadable ({e}); offering ROS defaults",
                info.name
            );
        }
        let profile =
            schedule::offered_profile(&info.offered_qos, opts.min_depth, opts.publish_timeout);
        let publisher = endpoints.publisher(&info.name, &info.type_name, &profile)?;
        tracing::info!(
            "{} [{}] -> {} ({:?}, {:?})",
            info.name,
            info.type_name,
            publisher.topic(),
            profile.reliability,
            profile.durability
        );
        index_of.insert(info.name.clone(), topics.len());
        topics.push(Topic {
            name: info.name.clone(),
            publisher,
        });
    }
    let list = schedule::select(reader.into_messages(), &opts.selection, |t| {
        index_of.get(t).copied()
    });
    if list.is_empty() {
        if !damage.is_empty() {
            // Nothing readable: still a damaged-bag result, not a crash.
            return Ok(Summary {
                damage,
                ..Summary::default()
            });
        }
        return Err(PlayError::Empty(opts.bag.clone()));
    }
    let lockstep_index = index_of.get(&opts.lockstep_topic).copied();
    let frames = schedule::keyframes(&list, opts.keyframe_tolerance, lockstep_index);
    if opts.lockstep && lockstep_index.is_none() {
        tracing::warn!(
            "lockstep: the bag has no {} messages; keyframes are published without waiting",
            opts.lockstep_topic
        );
    }

    let clock = if opts.clock {
        Some(node.publisher::<Clock>(
            topics::CLOCK,
            qos::default().history(qos::History::KeepLast { depth: 1 }),
        )?)
    } else {
        None
    };
    let plans = if opts.lockstep {
        Some(PlanStamps::start(node.subscription::<PlanResult>(
            &opts.plan_topic,
            qos::frame_data(100),
        )?))
    } else {
        None
    };

    let mut summary = Summary {
        damage,
        keyframes_per_loop: frames.len() as u64,
        ..Summary::default()
    };
    summary.topics_without_subscriber = wait_for_peers(node, opts, &topics, plans.as_ref()).await;
    let mut run = Run {
        node,
        opts,
        topics: &topics,
        clock: clock.as_ref(),
        plans: plans.as_ref(),
        seen: HashSet::new(),
        summary,
        last_progress: Instant::now(),
    };
    loop {
        if run.play_once(&list, &frames).await {
            run.summary.interrupted = true;
            break;
        }
        run.summary.loops += 1;
        if opts.loops.is_some_and(|n| run.summary.loops >= n) {
            break;
        }
        run.seen.clear();
    }
    // Let reliable readers acknowledge the tail before the process (and its writers) go.
    let deadline = Instant::now() + Duration::from_secs(5);
    for t in &topics {
        let left = deadline.saturating_duration_since(Instant::now());
        if !t.publisher.wait_for_acks(left).await && !left.is_zero() {
            tracing::debug!("{}: not every sample acknowledged", t.name);
        }
    }
    Ok(run.summary)
}

/// Waits (bounded) until each topic to wait for has a subscriber and, in lockstep, the
/// plan topic a publisher; returns the topics still without one.
async fn wait_for_peers(
    node: &RosNode,
    opts: &PlayerOptions,
    topics: &[Topic],
    plans: Option<&PlanStamps>,
) -> Vec<String> {
    let wanted: Vec<&Topic> = topics
        .iter()
        .filter(|t| opts.wait_for.is_empty() || opts.wait_for.contains(&t.name))
        .collect();
    for w in &opts.wait_for {
        if !topics.iter().any(|t| &t.name == w) {
            tracing::warn!("--wait-for {w}: not a played topic, ignored");
        }
    }
    let deadline = tokio::time::Instant::now() + opts.wait_timeout;
    let missing = loop {
        let mut missing: Vec<String> = wanted
            .iter()
            .filter(|t| t.publisher.subscription_count() == 0)
            .map(|t| t.publisher.topic().to_string())
            .collect();
        if let Some(p) = plans {
            if p.publisher_count() == 0 {
                missing.push(format!("{} (PlanResult publisher)", p.topic));
            }
        }
        if missing.is_empty() || tokio::time::Instant::now() >= deadline {
            break missing;
        }
        let poll = tokio::time::sleep(Duration::from_millis(50));
        if node.until_shutdown(poll).await.is_none() {
            break missing;
        }
    };
    if missing.is_empty() {
        println!("bag_player: subscribers ready on {} topic(s)", wanted.len());
    } else {
        println!(
            "bag_player: still waiting after {:?} for: {}; playing anyway",
            opts.wait_timeout,
            missing.join(", ")
        );
    }
    node.until_shutdown(tokio::time::sleep(opts.settle)).await;
    missing
}

struct Run<'a> {
    node: &'a RosNode,
    opts: &'a PlayerOptions,
    topics: &'a [Topic],
    clock: Option<&'a RosPublisher<Clock>>,
    plans: Option<&'a PlanStamps>,
    seen: HashSet<Stamp>,
    summary: Summary,
    last_progress: Instant,
}

impl Run<'_> {
    /// One pass over the bag; true when interrupted.
    async fn play_once(&mut self, list: &[PlayMessage], frames: &[PlayGroup]) -> bool {
        let Some(first) = frames.first() else {
            return false;
        };
        let t0 = first.log_time;
        let start = tokio::time::Instant::now();
        for (i, frame) in frames.iter().enumerate() {
            if self.node.shutdown().is_triggered() {
                return true;
            }
            if !self.opts.lockstep {
                let offset = Duration::from_nanos(frame.log_time - t0).div_f64(self.opts.rate);
                if self.sleep_until(start + offset, t0, start).await {
                    return true;
                }
            }
            self.publish_clock(frame.log_time).await;
            for m in &list[frame.messages.clone()] {
                let t = &self.topics[m.topic];
                match t.publisher.publish(m.data.clone()).await {
                    Ok(()) => {
                        self.summary.messages += 1;
                        self.summary.bytes += m.data.len() as u64;
                    }
                    Err(e) => {
                        self.summary.publish_errors += 1;
                        tracing::error!("{e}");
                    }
                }
            }
            self.summary.keyframes += 1;
            if self.opts.lockstep {
                if let Some(stamp) = frame.lockstep_stamp {
                    if self.wait_for_plan(stamp, frame.log_time).await {
                        return true;
                    }
                }
            }
            self.progress(i + 1, frames.len(), frame.log_time - t0);
        }
        false
    }

    /// Sleeps until `until`, publishing `/clock` at `clock_hz` meanwhile; true when
    /// interrupted.
    async fn sleep_until(
        &mut self,
        until: tokio::time::Instant,
        t0: u64,
        start: tokio::time::Instant,
    ) -> bool {
        loop {
            let now = tokio::time::Instant::now();
            if now >= until {
                return false;
            }
            let step = if self.clock.is_some() && self.opts.clock_hz > 0.0 {
                Duration::from_secs_f64(1.0 / self.opts.clock_hz).min(until - now)
            } else {
                until - now
            };
            if self
                .node
                .until_shutdown(tokio::time::sleep(step))
                .await
                .is_none()
            {
                return true;
            }
            let now = tokio::time::Instant::now();
            if now < until && self.clock.is_some() && self.opts.clock_hz > 0.0 {
                let bag_elapsed = (now - start).mul_f64(self.opts.rate);
                let t = t0.saturating_add(bag_elapsed.as_nanos() as u64);
                self.publish_clock(t).await;
            }
        }
    }

    async fn publish_clock(&self, t: u64) {
        if let Some(c) = self.clock {
            let clock = Clock {
                clock: time_from_nanos(i64::try_from(t).unwrap_or(i64::MAX)),
            };
            if let Err(e) = c.publish(clock).await {
                tracing::warn!("/clock: {e}");
            }
        }
    }

    /// Waits for the PlanResult stamped `stamp`; true when interrupted.
    async fn wait_for_plan(&mut self, stamp: Stamp, log_time: u64) -> bool {
        let Some(plans) = self.plans else {
            return false;
        };
        let waited_from = tokio::time::Instant::now();
        let mut rx = plans.rx.lock().await;
        self.summary.lockstep_waits += 1;
        let deadline = tokio::time::Instant::now() + self.opts.lockstep_timeout;
        let mut clock_tick = tokio::time::interval(Duration::from_millis(500));
        clock_tick.tick().await;
        loop {
            if self.seen.remove(&stamp) {
                self.summary.lockstep_matched += 1;
                self.summary
                    .lockstep_latencies
                    .push(waited_from.elapsed().as_secs_f64());
                return false;
            }
            tokio::select! {
                _ = self.node.wait_for_shutdown() => return true,
                _ = tokio::time::sleep_until(deadline) => {
                    self.summary.lockstep_timeouts += 1;
                    tracing::warn!("lockstep: no PlanResult for stamp {stamp} within {:?}", self.opts.lockstep_timeout);
                    println!("bag_player: lockstep timeout for stamp {stamp}");
                    return false;
                }
                got = rx.recv() => {
                    let Some(s) = got else {
                        tracing::error!("lockstep: the PlanResult reader stopped");
                        return false;
                    };
                    if s != stamp {
                        tracing::debug!("lockstep: PlanResult for {s} while waiting for {stamp}");
                    }
                    self.seen.insert(s);
                }
                _ = clock_tick.tick() => self.publish_clock(log_time).await,
            }
        }
    }

    fn progress(&mut self, done: usize, total: usize, bag_elapsed_ns: u64) {
        let interval = self.opts.progress_interval;
        if interval.is_zero() || (self.last_progress.elapsed() < interval && done < total) {
            return;
        }
        self.last_progress = Instant::now();
        let s = &self.summary;
        println!(
            "bag_player: keyframe {done}/{total} (bag +{:.1} s), {} messages, lockstep {} matched / {} timeouts",
            bag_elapsed_ns as f64 / 1e9,
            s.messages,
            s.lockstep_matched,
            s.lockstep_timeouts
        );
    }
}

/// The stamps of arriving PlanResults. A task takes them from the reader all the time,
/// so none waits unread in DDS between two lockstep waits.
struct PlanStamps {
    topic: String,
    sub: std::sync::Arc<RosSubscription<PlanResult>>,
    rx: Mutex<mpsc::UnboundedReceiver<Stamp>>,
    task: tokio::task::JoinHandle<()>,
}

impl PlanStamps {
    fn start(sub: RosSubscription<PlanResult>) -> Self {
        let sub = std::sync::Arc::new(sub);
        let (tx, rx) = mpsc::unbounded_channel();
        let reader = sub.clone();
        let task = tokio::spawn(async move {
            loop {
                let (plan, _) = reader.recv().await;
                let s = Stamp {
                    sec: plan.header.stamp.sec,
                    nanosec: plan.header.stamp.nanosec,
                };
                if tx.send(s).is_err() {
                    break;
                }
            }
        });
        PlanStamps {
            topic: sub.topic().to_string(),
            sub,
            rx: Mutex::new(rx),
            task,
        }
    }

    fn publisher_count(&self) -> usize {
        self.sub.publisher_count()
    }
}

impl Drop for PlanStamps {
    fn drop(&mut self) {
        self.task.abort();
    }
}
