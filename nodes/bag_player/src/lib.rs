//! `bag_player`: publishes a rosbag2 bag onto ROS 2 topics.
//!
//! * **Timed** (default): each keyframe at its recorded log time, scaled by `--rate`.
//! * **Lockstep** (`--lockstep`, docs/bags.md): publish one keyframe, then wait until a
//!   `PlanResult` on `/agent_driver/plan` carries that keyframe's odometry stamp, or the
//!   timeout passes; so a replay drops no frame however slow the planner is.
//!
//! Messages go out **byte for byte** as recorded: the [`raw`] endpoints hand the bag's
//! CDR bytes to RustDDS without decoding them, so any type in the bag can be played.
//! Each topic is offered with the QoS recorded in the bag (`offered_qos_profiles`).
//! `rosgraph_msgs/Clock` goes out on `/clock` with the bag time. Before the first
//! keyframe the player waits (bounded) for subscribers, so nothing is lost at start.
//!
//! A damaged or truncated bag is played as far as it is readable; the damage (file,
//! byte offset, what) is reported and the process exits 2. The pieces:
//! [`schedule`] (keyframes, lockstep stamps, QoS; no DDS), [`player`] (the loop),
//! [`cli`] (flags and parameters), [`raw`] (pass-through DDS endpoints, also used by
//! `bag_recorder`).

#![warn(missing_docs)]

pub mod cli;
pub mod player;
pub mod raw;
pub mod schedule;

pub use cli::PlayerArgs;
pub use player::{play, PlayError, PlayerOptions, Summary};

/// Exit status for a bag that was damaged (everything readable was played).
pub const EXIT_DAMAGED: u8 = 2;
