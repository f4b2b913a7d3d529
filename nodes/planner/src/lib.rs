//! The agent_driver planner (the paper's agent), without DDS:
//!
//! - [`sync`]: keyframe assembly from odometry, mission goal and the four world topics,
//!   with a bounded wait and the list of what was missing;
//! - [`ego`]: the ego state from the odometry history (the reference's 9-vector, 2 s of
//!   history in the current frame, the goal one-hot) and the ego prompt;
//! - [`access`]: the tool and memory access traits, with in-process implementations;
//! - [`chain`]: the per-frame chain of stages with deadlines, trace and fallback;
//! - [`embedded`]: the embedded (rule-based, offline) reasoner;
//! - [`plan`], [`motion`]: the 31 driving plans and the six-waypoint motion plan, both
//!   parsed strictly; [`reflect`]: self-reflection; [`safety`]: the choice of a clear
//!   plan after it; [`output`]: the published messages.
//!
//! The `planner` binary wires this to ROS 2. For the memory builder, [`describe_keyframe`]
//! gives a keyframe's experience key and scenario text as the planner sees them, and
//! [`plan::DrivingPlan::label_future`] the plan label of a ground-truth future.

#![warn(missing_docs)]

pub mod access;
pub mod chain;
pub mod config;
pub mod ego;
pub mod embedded;
pub mod finetune;
pub mod frames;
pub mod motion;
#[cfg(feature = "openai")]
pub mod openai;
pub mod output;
pub mod plan;
pub mod prompts;
pub mod reflect;
pub mod safety;
pub mod sync;

pub use chain::{
    describe_keyframe, experience_key, plan_frame, ChainConfig, Degradation, EmbeddedReasoner,
    FrameInputs, FrameOutcome, Reasoner, Services, Source, StageDeadlines, StageSwitches,
};
pub use ego::{EgoState, EgoTracker, Goal, OdomSample};
pub use plan::DrivingPlan;
