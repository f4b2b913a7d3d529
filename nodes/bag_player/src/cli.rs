//! The command line of `bag_player`, and the ROS parameters that mirror its main flags.
//!
//! A flag given on the command line wins; otherwise the parameter (`--ros-args -p
//! rate:=2.0`, a params file); otherwise the default, which is the same for both.

use agent_driver_interfaces::topics;
use std::path::PathBuf;
use std::time::Duration;

use agent_driver_params::{doc, Doc, NodeParams};
use agent_driver_runtime::{ParamSchema, RosNode};
use serde::{Deserialize, Serialize};

use crate::player::PlayerOptions;
use crate::schedule::Selection;

/// `bag_player BAG [flags]`.
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "bag_player",
    about = "Publish a rosbag2 bag with its recorded timing, or in lockstep with the planner",
    after_help = "ROS arguments go after --ros-args (remaps, -p name:=value for the parameters \
                  bag, rate, lockstep, lockstep_timeout, loop, start_offset, \
                  wait_for_subscribers_timeout, clock)."
)]
pub struct PlayerArgs {
    /// Bag directory, .mcap or .db3 file (or the `bag` parameter).
    pub bag: Option<PathBuf>,
    /// Speed factor of the recorded timing (2.0 plays twice as fast) [default: 1].
    #[arg(long)]
    pub rate: Option<f64>,
    /// Publish one keyframe, then wait for the planner's PlanResult with that keyframe's
    /// odometry stamp (or the timeout) before the next.
    #[arg(long)]
    pub lockstep: bool,
    /// Seconds to wait for each PlanResult in lockstep [default: 60].
    #[arg(long, value_name = "SEC")]
    pub lockstep_timeout: Option<f64>,
    /// The topic whose header stamp a keyframe's PlanResult must carry.
    #[arg(long, default_value = topics::ODOMETRY)]
    pub lockstep_topic: String,
    /// Where the planner publishes its PlanResult.
    #[arg(long, default_value = topics::PLAN)]
    pub plan_topic: String,
    /// Messages whose log times are within this many seconds of a keyframe's first
    /// message belong to that keyframe (0: equal log times only, as generated bags have).
    #[arg(long, value_name = "SEC", default_value_t = 0.0)]
    pub keyframe_tolerance: f64,
    /// Play the bag again and again until interrupted.
    #[arg(long = "loop")]
    pub loop_forever: bool,
    /// Play the bag this many times.
    #[arg(long, value_name = "N", conflicts_with = "loop_forever")]
    pub loops: Option<u64>,
    /// Start this many seconds after the bag's first message [default: 0].
    #[arg(long, value_name = "SEC")]
    pub start_offset: Option<f64>,
    /// Only these topics (repeat the flag or separate with commas).
    #[arg(long, value_delimiter = ',', value_name = "TOPIC")]
    pub topics: Vec<String>,
    /// Leave these topics out.
    #[arg(long, value_delimiter = ',', value_name = "TOPIC")]
    pub exclude: Vec<String>,
    /// Before the first keyframe, wait at most this many seconds for a subscriber on each
    /// topic of --wait-for (and, in lockstep, for a PlanResult publisher) [default: 10].
    #[arg(long, value_name = "SEC")]
    pub wait_for_subscribers: Option<f64>,
    /// Topics that need a subscriber before playing starts (default: every played topic).
    #[arg(long, value_delimiter = ',', value_name = "TOPIC")]
    pub wait_for: Vec<String>,
    /// Seconds to let new peers finish discovery after they appeared, before publishing.
    #[arg(long, value_name = "SEC", default_value_t = 0.5)]
    pub settle: f64,
    /// Do not publish rosgraph_msgs/Clock on /clock.
    #[arg(long)]
    pub no_clock: bool,
    /// How often /clock is published between keyframes (0: once per keyframe only).
    #[arg(long, value_name = "HZ", default_value_t = 20.0)]
    pub clock_hz: f64,
    /// Smallest writer queue depth offered, whatever the bag recorded.
    #[arg(long, value_name = "N", default_value_t = 10)]
    pub min_depth: usize,
    /// Seconds a reliable publish may wait for room in the send window.
    #[arg(long, value_name = "SEC", default_value_t = 5.0)]
    pub publish_timeout: f64,
    /// Seconds between progress lines (0: none).
    #[arg(long, value_name = "SEC", default_value_t = 5.0)]
    pub progress_interval: f64,
}

/// Default of `--rate`.
pub const DEFAULT_RATE: f64 = 1.0;
/// Default of `--lockstep-timeout`, seconds (an LLM planner may need tens of seconds).
pub const DEFAULT_LOCKSTEP_TIMEOUT: f64 = 60.0;
/// Default of `--wait-for-subscribers`, seconds.
pub const DEFAULT_WAIT: f64 = 10.0;

/// The parameters that mirror the main flags (a flag, when given, wins): this struct's
/// `Default` is their one source.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BagPlayerParams {
    /// Bag directory, `.mcap` or `.db3` file.
    pub bag: String,
    /// Speed factor of the recorded timing.
    pub rate: f64,
    /// Wait for a PlanResult per keyframe.
    pub lockstep: bool,
    /// Seconds to wait for each PlanResult.
    pub lockstep_timeout: f64,
    /// Replay until interrupted.
    pub r#loop: bool,
    /// Seconds after the bag's first message to start at.
    pub start_offset: f64,
    /// Seconds to wait for subscribers before the first keyframe.
    pub wait_for_subscribers_timeout: f64,
    /// Publish `rosgraph_msgs/Clock` on `/clock`.
    pub clock: bool,
}

impl Default for BagPlayerParams {
    fn default() -> Self {
        BagPlayerParams {
            bag: String::new(),
            rate: DEFAULT_RATE,
            lockstep: false,
            lockstep_timeout: DEFAULT_LOCKSTEP_TIMEOUT,
            r#loop: false,
            start_offset: 0.0,
            wait_for_subscribers_timeout: DEFAULT_WAIT,
            clock: true,
        }
    }
}

impl NodeParams for BagPlayerParams {
    const NODE: &'static str = "bag_player";

    fn docs() -> Vec<Doc> {
        vec![
            doc("bag", "bag directory, .mcap or .db3 file"),
            doc("rate", "speed factor of the recorded timing").range_f64(1e-3, 1e3),
            doc("lockstep", "wait for a PlanResult per keyframe"),
            doc("lockstep_timeout", "seconds to wait for each PlanResult").range_f64(0.0, 86_400.0),
            doc("loop", "replay until interrupted"),
            doc(
                "start_offset",
                "seconds after the bag's first message to start at",
            )
            .range_f64(0.0, 1e9),
            doc(
                "wait_for_subscribers_timeout",
                "seconds to wait for subscribers before the first keyframe",
            )
            .range_f64(0.0, 86_400.0),
            doc("clock", "publish rosgraph_msgs/Clock on /clock"),
        ]
    }
}

/// The declarations of [`BagPlayerParams`].
pub fn param_schema() -> ParamSchema {
    ParamSchema::of::<BagPlayerParams>().expect("BagPlayerParams is a valid schema")
}

fn secs(name: &str, v: f64) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(v).map_err(|_| anyhow::anyhow!("{name}: {v} is not a duration"))
}

impl PlayerArgs {
    /// Resolves flags and parameters into the player's options.
    pub fn resolve(&self, node: &RosNode) -> anyhow::Result<PlayerOptions> {
        let bag = match &self.bag {
            Some(b) => b.clone(),
            None => {
                let p: String = node.param("bag")?;
                anyhow::ensure!(!p.is_empty(), "no bag given (argument BAG or -p bag:=DIR)");
                PathBuf::from(p)
            }
        };
        let rate = match self.rate {
            Some(r) => r,
            None => node.param("rate")?,
        };
        anyhow::ensure!(
            rate.is_finite() && rate > 0.0,
            "--rate must be a positive number, got {rate}"
        );
        let lockstep = self.lockstep || node.param::<bool>("lockstep")?;
        let lockstep_timeout = match self.lockstep_timeout {
            Some(t) => t,
            None => node.param("lockstep_timeout")?,
        };
        let loops = if self.loop_forever || node.param::<bool>("loop")? {
            None
        } else {
            Some(self.loops.unwrap_or(1).max(1))
        };
        let start_offset = match self.start_offset {
            Some(s) => s,
            None => node.param("start_offset")?,
        };
        let wait = match self.wait_for_subscribers {
            Some(w) => w,
            None => node.param("wait_for_subscribers_timeout")?,
        };
        let clock = !self.no_clock && node.param::<bool>("clock")?;
        anyhow::ensure!(
            self.clock_hz.is_finite() && self.clock_hz >= 0.0,
            "--clock-hz must be >= 0"
        );
        Ok(PlayerOptions {
            bag,
            rate,
            lockstep,
            lockstep_timeout: secs("--lockstep-timeout", lockstep_timeout)?,
            lockstep_topic: self.lockstep_topic.clone(),
            plan_topic: self.plan_topic.clone(),
            keyframe_tolerance: secs("--keyframe-tolerance", self.keyframe_tolerance)?,
            loops,
            selection: Selection {
                topics: self.topics.iter().cloned().collect(),
                exclude: self.exclude.iter().cloned().collect(),
                start_offset: secs("--start-offset", start_offset)?,
            },
            wait_timeout: secs("--wait-for-subscribers", wait)?,
            wait_for: self.wait_for.clone(),
            settle: secs("--settle", self.settle)?,
            clock,
            clock_hz: self.clock_hz,
            min_depth: self.min_depth,
            publish_timeout: secs("--publish-timeout", self.publish_timeout)?,
            progress_interval: secs("--progress-interval", self.progress_interval)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[test]
    fn the_parameters_keep_their_names_and_defaults() {
        let s = agent_driver_params::Schema::of::<BagPlayerParams>().unwrap();
        let names: Vec<&str> = s.params.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "bag",
                "clock",
                "lockstep",
                "lockstep_timeout",
                "loop",
                "rate",
                "start_offset",
                "wait_for_subscribers_timeout"
            ]
        );
        let default = |n: &str| s.param(n).unwrap().default.clone();
        assert_eq!(
            default("rate"),
            agent_driver_params::serde_json::json!(DEFAULT_RATE)
        );
        assert_eq!(
            default("lockstep_timeout"),
            agent_driver_params::serde_json::json!(60.0)
        );
        assert_eq!(
            default("clock"),
            agent_driver_params::serde_json::json!(true)
        );
        assert_eq!(
            default("loop"),
            agent_driver_params::serde_json::json!(false)
        );
    }

    #[test]
    fn common_flags_parse() {
        let a = PlayerArgs::try_parse_from([
            "bag_player",
            "bags/val",
            "--lockstep",
            "--topics",
            "/a,/b",
            "--topics",
            "/c",
            "--start-offset",
            "2.5",
            "--loops",
            "3",
        ])
        .unwrap();
        assert_eq!(a.bag.as_deref(), Some(std::path::Path::new("bags/val")));
        assert!(a.lockstep);
        assert_eq!(a.topics, ["/a", "/b", "/c"]);
        assert_eq!(a.start_offset, Some(2.5));
        assert_eq!(a.loops, Some(3));
        assert_eq!(a.lockstep_topic, "/localization/kinematic_state");
        assert!(PlayerArgs::try_parse_from(["bag_player", "b", "--loop", "--loops", "2"]).is_err());
        assert!(PlayerArgs::try_parse_from(["bag_player", "b", "--rate", "x"]).is_err());
    }
}
