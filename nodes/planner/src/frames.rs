//! What happens to an assembled keyframe before the chain, without DDS: the bounded
//! queue in front of the planner (oldest dropped, or new frames skipped while busy), the
//! goal carried over from the last mission goal, and the standstill ego for a keyframe
//! without odometry. The `planner` node counts the outcomes on `/diagnostics`.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use agent_driver_interfaces::sync::LockExt;
use agent_driver_tools::frame::Vec2;

use crate::ego::{EgoState, Goal, OdomSample};
use crate::sync::Keyframe;

/// What the queue does with keyframes that arrive while one is being planned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QueuePolicy {
    /// Keep up to `size` keyframes; a full queue drops its oldest.
    Queue,
    /// Skip a keyframe that arrives while the planner is busy or frames are waiting.
    Skip,
}

impl QueuePolicy {
    /// `queue` or `skip`, as the `queue.policy` parameter spells it.
    pub fn parse(s: &str) -> Option<QueuePolicy> {
        match s {
            "queue" => Some(QueuePolicy::Queue),
            "skip" => Some(QueuePolicy::Skip),
            _ => None,
        }
    }
}

/// What [`KeyframeQueue::push`] did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Pushed {
    /// Queued; `dropped` holds the stamps (ns) of the oldest frames dropped for room.
    Queued {
        /// Stamps of the frames dropped because the queue was full, oldest first.
        dropped: Vec<i64>,
    },
    /// Not queued: the policy is skip and the planner was busy or frames were waiting.
    Skipped,
}

/// The keyframes waiting for the planner, with the instant each was queued.
pub struct KeyframeQueue {
    frames: Mutex<VecDeque<(Keyframe, Instant)>>,
    wake: tokio::sync::Notify,
    busy: AtomicBool,
    policy: QueuePolicy,
    size: usize,
}

impl KeyframeQueue {
    /// An empty queue of at most `size` frames (at least one).
    pub fn new(policy: QueuePolicy, size: usize) -> KeyframeQueue {
        KeyframeQueue {
            frames: Mutex::new(VecDeque::new()),
            wake: tokio::sync::Notify::new(),
            busy: AtomicBool::new(false),
            policy,
            size: size.max(1),
        }
    }

    /// Queues `k` (or skips it, by the policy) and wakes the planner.
    pub fn push(&self, k: Keyframe) -> Pushed {
        let mut q = self.frames.lock_or_recover();
        if self.policy == QueuePolicy::Skip && (self.is_busy() || !q.is_empty()) {
            tracing::warn!(
                "keyframe {}.{:09} skipped: planner busy (queue.policy skip)",
                k.stamp.sec,
                k.stamp.nanosec
            );
            return Pushed::Skipped;
        }
        let mut dropped = Vec::new();
        while q.len() >= self.size {
            if let Some((old, _)) = q.pop_front() {
                tracing::warn!(
                    "keyframe {}.{:09} dropped: queue full ({} frames)",
                    old.stamp.sec,
                    old.stamp.nanosec,
                    self.size
                );
                dropped.push(old.stamp_ns);
            }
        }
        q.push_back((k, Instant::now()));
        drop(q);
        self.wake.notify_one();
        Pushed::Queued { dropped }
    }

    /// The oldest waiting keyframe and when it was queued, if any.
    pub fn pop(&self) -> Option<(Keyframe, Instant)> {
        self.frames.lock_or_recover().pop_front()
    }

    /// The oldest keyframe, waiting for one to be pushed when none is queued.
    pub async fn next(&self) -> (Keyframe, Instant) {
        loop {
            // registered before the check, so a push in between is not missed
            let woken = self.wake.notified();
            if let Some(k) = self.pop() {
                return k;
            }
            woken.await;
        }
    }

    /// How many keyframes wait.
    pub fn len(&self) -> usize {
        self.frames.lock_or_recover().len()
    }

    /// Whether no keyframe waits.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Marks the planner busy with a frame (the skip policy skips while it is).
    pub fn set_busy(&self, busy: bool) {
        self.busy.store(busy, Ordering::SeqCst);
    }

    /// Whether the planner is busy with a frame.
    pub fn is_busy(&self) -> bool {
        self.busy.load(Ordering::SeqCst)
    }
}

/// The goal of each keyframe: its mission goal when it has a usable one, else the last
/// one seen (a mission goal holds until the next), [`Goal::Forward`] before any.
#[derive(Clone, Copy, Debug, Default)]
pub struct GoalCarry {
    last: Goal,
}

impl GoalCarry {
    /// Starts with [`Goal::Forward`].
    pub fn new() -> GoalCarry {
        GoalCarry::default()
    }

    /// The goal for a keyframe whose mission goal command is `command`.
    pub fn goal_for(&mut self, command: Option<u8>) -> Goal {
        let goal = command.and_then(Goal::from_command).unwrap_or(self.last);
        self.last = goal;
        goal
    }
}

/// The ego state the chain plans from: `tracked` when the tracker had odometry for the
/// keyframe, else a standstill at the origin of `base_link` (the second value is then
/// true, so the node can say so in the plan's reason).
pub fn ego_or_standstill(tracked: Option<EgoState>, stamp_ns: i64, goal: Goal) -> (EgoState, bool) {
    match tracked {
        Some(e) => (e, false),
        None => (standstill(stamp_ns, goal), true),
    }
}

/// The ego at rest at the origin, heading along `x`, at `stamp_ns`.
pub fn standstill(stamp_ns: i64, goal: Goal) -> EgoState {
    EgoState::from_sample(
        &OdomSample {
            stamp_ns,
            position: Vec2::default(),
            yaw: 0.0,
            velocity: Vec2::default(),
            yaw_rate: 0.0,
        },
        goal,
    )
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;
    use std::time::Duration;

    use agent_driver_interfaces::builtin_interfaces::msg::Time;
    use agent_driver_tools::frame::Frame;

    use super::*;

    fn frame(sec: i32) -> Keyframe {
        Keyframe {
            stamp: Time { sec, nanosec: 0 },
            stamp_ns: i64::from(sec) * 1_000_000_000,
            odometry: None,
            goal: None,
            acceleration: None,
            frame: Frame::default(),
            missing: Vec::new(),
            problems: Vec::new(),
            waited: Duration::ZERO,
        }
    }

    fn stamps(q: &KeyframeQueue) -> Vec<i32> {
        std::iter::from_fn(|| q.pop())
            .map(|(k, _)| k.stamp.sec)
            .collect()
    }

    #[test]
    fn a_full_queue_drops_its_oldest_frames() {
        let q = KeyframeQueue::new(QueuePolicy::Queue, 2);
        assert_eq!(q.push(frame(1)), Pushed::Queued { dropped: vec![] });
        assert_eq!(q.push(frame(2)), Pushed::Queued { dropped: vec![] });
        assert_eq!(
            q.push(frame(3)),
            Pushed::Queued {
                dropped: vec![1_000_000_000]
            }
        );
        assert_eq!(q.len(), 2);
        assert_eq!(stamps(&q), vec![2, 3]);
        assert!(q.is_empty());
    }

    #[test]
    fn busy_does_not_matter_to_the_queue_policy() {
        let q = KeyframeQueue::new(QueuePolicy::Queue, 4);
        q.set_busy(true);
        assert_eq!(q.push(frame(1)), Pushed::Queued { dropped: vec![] });
        assert_eq!(stamps(&q), vec![1]);
    }

    #[test]
    fn the_skip_policy_skips_while_busy_or_while_frames_wait() {
        let q = KeyframeQueue::new(QueuePolicy::Skip, 4);
        assert_eq!(q.push(frame(1)), Pushed::Queued { dropped: vec![] });
        // one waits: the next is skipped even though the planner is idle
        assert_eq!(q.push(frame(2)), Pushed::Skipped);
        assert_eq!(stamps(&q), vec![1]);
        q.set_busy(true);
        assert!(q.is_busy());
        assert_eq!(q.push(frame(3)), Pushed::Skipped);
        q.set_busy(false);
        assert_eq!(q.push(frame(4)), Pushed::Queued { dropped: vec![] });
        assert_eq!(stamps(&q), vec![4]);
    }

    #[test]
    fn a_size_of_zero_still_holds_one_frame() {
        let q = KeyframeQueue::new(QueuePolicy::Queue, 0);
        q.push(frame(1));
        assert_eq!(
            q.push(frame(2)),
            Pushed::Queued {
                dropped: vec![1_000_000_000]
            }
        );
        assert_eq!(stamps(&q), vec![2]);
    }

    #[test]
    fn policies_parse_as_the_parameter_spells_them() {
        assert_eq!(QueuePolicy::parse("queue"), Some(QueuePolicy::Queue));
        assert_eq!(QueuePolicy::parse("skip"), Some(QueuePolicy::Skip));
        assert_eq!(QueuePolicy::parse("Skip"), None);
    }

    #[tokio::test]
    async fn next_waits_for_a_push_from_another_task() {
        let q = Arc::new(KeyframeQueue::new(QueuePolicy::Queue, 4));
        let waiter = {
            let q = q.clone();
            tokio::spawn(async move { q.next().await.0.stamp.sec })
        };
        tokio::time::sleep(Duration::from_millis(20)).await;
        assert!(!waiter.is_finished());
        q.push(frame(7));
        let got = tokio::time::timeout(Duration::from_secs(5), waiter)
            .await
            .expect("next() woke up")
            .unwrap();
        assert_eq!(got, 7);
        // a frame pushed before next() is returned at once
        q.push(frame(8));
        assert_eq!(q.next().await.0.stamp.sec, 8);
    }

    #[test]
    fn the_goal_carries_over_until_the_next_usable_mission_goal() {
        // MissionGoal.command: 0 forward, 1 left, 2 right
        let mut g = GoalCarry::new();
        assert_eq!(g.goal_for(None), Goal::Forward);
        assert_eq!(g.goal_for(Some(1)), Goal::Left);
        assert_eq!(g.goal_for(None), Goal::Left);
        // an unusable command keeps the last goal too
        assert_eq!(g.goal_for(Some(9)), Goal::Left);
        assert_eq!(g.goal_for(Some(2)), Goal::Right);
        assert_eq!(g.goal_for(Some(0)), Goal::Forward);
        assert_eq!(g.goal_for(None), Goal::Forward);
    }

    #[test]
    fn without_odometry_the_ego_is_at_rest_at_the_origin() {
        let (ego, standstill_used) = ego_or_standstill(None, 5_000_000_000, Goal::Forward);
        assert!(standstill_used);
        assert_eq!(ego.speed(), 0.0);
        assert_eq!(ego, standstill(5_000_000_000, Goal::Forward));
        let tracked = EgoState::from_sample(
            &OdomSample {
                stamp_ns: 5_000_000_000,
                position: Vec2::new(3.0, 4.0),
                yaw: 0.5,
                velocity: Vec2::new(6.0, 0.0),
                yaw_rate: 0.1,
            },
            Goal::Forward,
        );
        let (ego, standstill_used) = ego_or_standstill(Some(tracked.clone()), 0, Goal::Forward);
        assert!(!standstill_used);
        assert_eq!(ego, tracked);
        assert!(ego.speed() > 5.0);
    }
}
