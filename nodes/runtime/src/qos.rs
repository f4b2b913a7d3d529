//! QoS presets named after ROS 2's, the one place these profiles are defined.
//!
//! ros2-client's own defaults differ from ROS (its subscription default is best-effort
//! with depth 1), so nodes always pass one of these.

use std::time::Duration;

pub use ros2_client::qos::{Durability, History, Reliability, WhenFull};
pub use ros2_client::QosProfile;

/// How long a reliable `publish` may wait for room in the send window (ROS's
/// `max_blocking_time` default).
pub const MAX_BLOCKING: Duration = Duration::from_millis(100);

fn reliable() -> Reliability {
    Reliability::Reliable {
        when_full: WhenFull::Wait(MAX_BLOCKING),
    }
}

/// `rmw_qos_profile_default`: reliable, volatile, keep-last 10.
pub fn default() -> QosProfile {
    QosProfile::subscription_default()
        .reliability(reliable())
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

/// `rmw_qos_profile_sensor_data`: best-effort, volatile, keep-last 5.
pub fn sensor_data() -> QosProfile {
    QosProfile::subscription_default()
        .reliability(Reliability::BestEffort)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 5 })
}

/// Latched topics (`/tf_static`, maps): reliable, transient-local, keep-last 1.
/// Subscribers must use it too to get the last message on joining.
pub fn latched() -> QosProfile {
    QosProfile::subscription_default()
        .reliability(reliable())
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 })
}

/// `rmw_qos_profile_services_default`: reliable, volatile, keep-last 10.
pub fn services() -> QosProfile {
    default()
}

/// `rmw_qos_profile_parameters`: reliable, volatile, keep-last 1000 (parameter services).
pub fn parameters() -> QosProfile {
    default().history(History::KeepLast { depth: 1000 })
}

/// `rmw_qos_profile_parameter_events`: reliable, volatile, keep-last 1000.
pub fn parameter_events() -> QosProfile {
    parameters()
}

/// `/rosout`: reliable, transient-local, keep-last 1000 (as rcl publishes it).
pub fn rosout() -> QosProfile {
    latched().history(History::KeepLast { depth: 1000 })
}

/// `/clock`: best-effort, keep-last 1, as rclcpp's time source subscribes.
pub fn clock() -> QosProfile {
    sensor_data().history(History::KeepLast { depth: 1 })
}

/// Per-frame data that must not be lost: reliable, volatile, keep-last `depth`.
///
/// Use a depth that holds a whole burst. KeepAll is not offered on purpose: RustDDS then
/// keeps only 64 untaken samples and drops the rest silently, whereas keep-last N also
/// raises that cache limit to N.
pub fn frame_data(depth: usize) -> QosProfile {
    default().history(History::KeepLast {
        depth: depth.max(1),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_match_ros() {
        let d = default();
        assert!(matches!(d.reliability, Reliability::Reliable { .. }));
        assert_eq!(d.durability, Durability::Volatile);
        assert_eq!(d.history, History::KeepLast { depth: 10 });
        let s = sensor_data();
        assert_eq!(s.reliability, Reliability::BestEffort);
        assert_eq!(s.history, History::KeepLast { depth: 5 });
        let l = latched();
        assert_eq!(l.durability, Durability::TransientLocal);
        assert!(matches!(l.reliability, Reliability::Reliable { .. }));
        assert_eq!(l.history, History::KeepLast { depth: 1 });
        assert_eq!(services(), default());
        assert_eq!(parameters().history, History::KeepLast { depth: 1000 });
        assert_eq!(frame_data(200).history, History::KeepLast { depth: 200 });
        assert_eq!(frame_data(0).history, History::KeepLast { depth: 1 });
        assert!(matches!(
            frame_data(3).reliability,
            Reliability::Reliable { .. }
        ));
        assert_eq!(rosout().durability, Durability::TransientLocal);
    }
}
