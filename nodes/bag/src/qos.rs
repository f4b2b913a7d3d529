//! QoS profiles as rosbag2 stores them in `offered_qos_profiles`.
//!
//! rosbag2 parses that YAML according to the bag's metadata version: up to version 8 the
//! enums are the rmw integers, from version 9 on they are lower-case names. We write the
//! integer form (see the crate docs) and read both.

use serde_yaml::Value;

macro_rules! qos_enum {
    ($(#[$doc:meta])* $name:ident { $($(#[$vdoc:meta])* $variant:ident = $int:literal, $text:literal;)+ } unknown = $unknown:ident) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum $name {
            $($(#[$vdoc])* $variant,)+
        }

        impl $name {
            /// The rmw integer used by metadata versions up to 8.
            pub fn as_int(self) -> u8 {
                match self { $($name::$variant => $int,)+ }
            }

            /// The lower-case ROS name used by metadata version 9 and later.
            pub fn ros_name(self) -> &'static str {
                match self { $($name::$variant => $text,)+ }
            }

            /// Maps an rmw integer; values rmw does not define become `Unknown`.
            pub fn from_int(value: i64) -> Self {
                match value { $($int => $name::$variant,)+ _ => $name::$unknown }
            }

            /// Maps a ROS name, case-insensitively; `None` if it is not one.
            pub fn from_ros_name(name: &str) -> Option<Self> {
                let lower = name.trim().to_ascii_lowercase();
                match lower.as_str() { $($text => Some($name::$variant),)+ _ => None }
            }
        }

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.ros_name())
            }
        }
    };
}

qos_enum! {
    /// Whether samples are retransmitted (`reliable`) or may be lost (`best_effort`).
    Reliability {
        /// Let the middleware choose.
        SystemDefault = 0, "system_default";
        /// Retransmit until acknowledged.
        Reliable = 1, "reliable";
        /// Send once.
        BestEffort = 2, "best_effort";
        /// Not known (what rosbag2 records when discovery did not say).
        Unknown = 3, "unknown";
        /// Match whatever the peers offer (Iron and later).
        BestAvailable = 4, "best_available";
    } unknown = Unknown
}

qos_enum! {
    /// Whether late joiners get the last samples (`transient_local`, "latched") or not.
    Durability {
        /// Let the middleware choose.
        SystemDefault = 0, "system_default";
        /// Keep samples for late-joining subscribers.
        TransientLocal = 1, "transient_local";
        /// Only subscribers present at publication get the sample.
        Volatile = 2, "volatile";
        /// Not known.
        Unknown = 3, "unknown";
        /// Match whatever the peers offer (Iron and later).
        BestAvailable = 4, "best_available";
    } unknown = Unknown
}

qos_enum! {
    /// How many samples the queue keeps.
    History {
        /// Let the middleware choose.
        SystemDefault = 0, "system_default";
        /// Keep the last `depth` samples.
        KeepLast = 1, "keep_last";
        /// Keep everything (bounded by resource limits).
        KeepAll = 2, "keep_all";
        /// Not known (what rosbag2 records for discovered publishers).
        Unknown = 3, "unknown";
    } unknown = Unknown
}

qos_enum! {
    /// How a publisher shows that it is alive.
    Liveliness {
        /// Let the middleware choose.
        SystemDefault = 0, "system_default";
        /// The middleware asserts liveliness.
        Automatic = 1, "automatic";
        /// Deprecated in rmw; kept so old bags parse.
        ManualByNode = 2, "manual_by_node";
        /// The application asserts liveliness per topic.
        ManualByTopic = 3, "manual_by_topic";
        /// Not known.
        Unknown = 4, "unknown";
        /// Match whatever the peers offer (Iron and later).
        BestAvailable = 5, "best_available";
    } unknown = Unknown
}

/// A duration in a QoS profile, as rosbag2 stores it (`{sec, nsec}`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct QosTime {
    /// Whole seconds.
    pub sec: u64,
    /// Nanoseconds.
    pub nsec: u64,
}

impl QosTime {
    /// What rosbag2 (Humble and later) records for "no limit": `RMW_DURATION_INFINITE`.
    pub const INFINITE: QosTime = QosTime {
        sec: 9_223_372_036,
        nsec: 854_775_807,
    };
    /// "Use the default", which for these policies also means no limit.
    pub const ZERO: QosTime = QosTime { sec: 0, nsec: 0 };

    /// True for the encodings of "no limit": zero, the current infinite value, and the one
    /// Foxy/Galactic wrote (`2147483647 s, 4294967295 ns`).
    pub fn is_unlimited(self) -> bool {
        self == Self::ZERO
            || self == Self::INFINITE
            || (self.sec == 2_147_483_647 && self.nsec == 4_294_967_295)
    }
}

/// One QoS profile as stored in a bag: the four policies that matter for matching, plus the
/// rest rosbag2 records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Qos {
    /// `keep_last` / `keep_all`.
    pub history: History,
    /// Queue depth for `keep_last`.
    pub depth: u32,
    /// `reliable` / `best_effort`.
    pub reliability: Reliability,
    /// `transient_local` / `volatile`.
    pub durability: Durability,
    /// Deadline policy.
    pub deadline: QosTime,
    /// Lifespan policy.
    pub lifespan: QosTime,
    /// Liveliness kind.
    pub liveliness: Liveliness,
    /// Liveliness lease duration.
    pub liveliness_lease_duration: QosTime,
    /// ROS's `avoid_ros_namespace_conventions` flag.
    pub avoid_ros_namespace_conventions: bool,
}

impl Default for Qos {
    /// ROS 2's default profile: reliable, volatile, keep last 10.
    fn default() -> Self {
        Qos {
            history: History::KeepLast,
            depth: 10,
            reliability: Reliability::Reliable,
            durability: Durability::Volatile,
            deadline: QosTime::INFINITE,
            lifespan: QosTime::INFINITE,
            liveliness: Liveliness::Automatic,
            liveliness_lease_duration: QosTime::INFINITE,
            avoid_ros_namespace_conventions: false,
        }
    }
}

impl Qos {
    /// Reliable, volatile, keep last `depth`.
    pub fn reliable(depth: u32) -> Self {
        Qos {
            depth,
            ..Qos::default()
        }
    }

    /// Best effort, volatile, keep last `depth` (ROS's sensor-data profile uses depth 5).
    pub fn best_effort(depth: u32) -> Self {
        Qos {
            depth,
            reliability: Reliability::BestEffort,
            ..Qos::default()
        }
    }

    /// Reliable, transient local, keep last `depth`: a "latched" topic such as a map.
    pub fn transient_local(depth: u32) -> Self {
        Qos {
            depth,
            durability: Durability::TransientLocal,
            ..Qos::default()
        }
    }

    /// Renders profiles the way metadata version 8 stores them: a YAML list with integer
    /// enums. No profiles give the empty string, as rosbag2 and `rosbags` write it.
    pub fn profiles_to_yaml_v8(profiles: &[Qos]) -> String {
        let mut out = String::new();
        for q in profiles {
            let time = |out: &mut String, key: &str, t: QosTime| {
                out.push_str(&format!(
                    "  {key}:\n    sec: {}\n    nsec: {}\n",
                    t.sec, t.nsec
                ));
            };
            out.push_str(&format!("- history: {}\n", q.history.as_int()));
            out.push_str(&format!("  depth: {}\n", q.depth));
            out.push_str(&format!("  reliability: {}\n", q.reliability.as_int()));
            out.push_str(&format!("  durability: {}\n", q.durability.as_int()));
            time(&mut out, "deadline", q.deadline);
            time(&mut out, "lifespan", q.lifespan);
            out.push_str(&format!("  liveliness: {}\n", q.liveliness.as_int()));
            time(
                &mut out,
                "liveliness_lease_duration",
                q.liveliness_lease_duration,
            );
            out.push_str(&format!(
                "  avoid_ros_namespace_conventions: {}\n",
                q.avoid_ros_namespace_conventions
            ));
        }
        // rosbag2 writes no trailing newline; keep the text identical in both places it goes.
        while out.ends_with('\n') {
            out.pop();
        }
        out
    }

    /// Parses an `offered_qos_profiles` YAML text in either form (integer enums as in
    /// version <= 8, or names as in version >= 9). The empty string is no profiles.
    pub fn parse_profiles(text: &str) -> Result<Vec<Qos>, String> {
        if text.trim().is_empty() {
            return Ok(Vec::new());
        }
        let value: Value = serde_yaml::from_str(text).map_err(|e| e.to_string())?;
        Self::profiles_from_list(&value)
    }

    /// Parses profiles from an already-parsed YAML value: a list of maps, or a string that
    /// holds such a list (metadata.yaml of version 9 stores the list inline, older versions
    /// a string).
    pub fn profiles_from_value(value: &Value) -> Result<Vec<Qos>, String> {
        match value {
            Value::String(text) => Self::parse_profiles(text),
            other => Self::profiles_from_list(other),
        }
    }

    /// A list of profile maps (a string holding YAML is not accepted again here, so a
    /// string that parses to a string cannot recurse).
    fn profiles_from_list(value: &Value) -> Result<Vec<Qos>, String> {
        match value {
            Value::Null => Ok(Vec::new()),
            Value::Sequence(items) => items.iter().map(Self::from_value).collect(),
            other => Err(format!(
                "offered_qos_profiles must be a list, got {}",
                kind(other)
            )),
        }
    }

    fn from_value(value: &Value) -> Result<Qos, String> {
        let map = value
            .as_mapping()
            .ok_or_else(|| format!("a QoS profile must be a map, got {}", kind(value)))?;
        let get = |key: &str| map.get(Value::String(key.to_string()));
        let mut q = Qos::default();
        if let Some(v) = get("history") {
            q.history = enum_value(v, "history", History::from_int, History::from_ros_name)?;
        }
        if let Some(v) = get("depth") {
            q.depth = v
                .as_u64()
                .and_then(|d| u32::try_from(d).ok())
                .ok_or_else(|| format!("depth must be a non-negative integer, got {v:?}"))?;
        }
        if let Some(v) = get("reliability") {
            q.reliability = enum_value(
                v,
                "reliability",
                Reliability::from_int,
                Reliability::from_ros_name,
            )?;
        }
        if let Some(v) = get("durability") {
            q.durability = enum_value(
                v,
                "durability",
                Durability::from_int,
                Durability::from_ros_name,
            )?;
        }
        if let Some(v) = get("liveliness") {
            q.liveliness = enum_value(
                v,
                "liveliness",
                Liveliness::from_int,
                Liveliness::from_ros_name,
            )?;
        }
        if let Some(v) = get("deadline") {
            q.deadline = time_value(v, "deadline")?;
        }
        if let Some(v) = get("lifespan") {
            q.lifespan = time_value(v, "lifespan")?;
        }
        if let Some(v) = get("liveliness_lease_duration") {
            q.liveliness_lease_duration = time_value(v, "liveliness_lease_duration")?;
        }
        if let Some(v) = get("avoid_ros_namespace_conventions") {
            q.avoid_ros_namespace_conventions = v.as_bool().ok_or_else(|| {
                format!("avoid_ros_namespace_conventions must be a bool, got {v:?}")
            })?;
        }
        Ok(q)
    }
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a bool",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Sequence(_) => "a list",
        Value::Mapping(_) => "a map",
        Value::Tagged(_) => "a tagged value",
    }
}

fn enum_value<T>(
    v: &Value,
    key: &str,
    from_int: fn(i64) -> T,
    from_name: fn(&str) -> Option<T>,
) -> Result<T, String> {
    if let Some(i) = v.as_i64() {
        return Ok(from_int(i));
    }
    if let Some(s) = v.as_str() {
        return from_name(s).ok_or_else(|| format!("{key}: unknown value {s:?}"));
    }
    Err(format!(
        "{key} must be an integer or a name, got {}",
        kind(v)
    ))
}

fn time_value(v: &Value, key: &str) -> Result<QosTime, String> {
    let map = v
        .as_mapping()
        .ok_or_else(|| format!("{key} must be a map with sec and nsec, got {}", kind(v)))?;
    let field = |name: &str| -> Result<u64, String> {
        match map.get(Value::String(name.to_string())) {
            None => Ok(0),
            Some(x) => x
                .as_u64()
                .ok_or_else(|| format!("{key}.{name} must be a non-negative integer")),
        }
    };
    Ok(QosTime {
        sec: field("sec")?,
        nsec: field("nsec")?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn v8_yaml_round_trips_and_uses_integers() {
        let profiles = [Qos::transient_local(1), Qos::best_effort(5)];
        let text = Qos::profiles_to_yaml_v8(&profiles);
        assert!(text.starts_with("- history: 1\n  depth: 1\n  reliability: 1\n  durability: 1\n"));
        assert!(text.contains("reliability: 2"));
        assert!(!text.ends_with('\n'));
        assert_eq!(Qos::parse_profiles(&text).unwrap(), profiles);
    }

    #[test]
    fn empty_profiles_are_the_empty_string() {
        assert_eq!(Qos::profiles_to_yaml_v8(&[]), "");
        assert_eq!(Qos::parse_profiles("").unwrap(), vec![]);
    }

    #[test]
    fn parses_the_string_form_of_version_9() {
        let text = "- history: keep_last\n  depth: 7\n  reliability: best_effort\n  durability: TRANSIENT_LOCAL\n  deadline: {sec: 0, nsec: 0}\n  lifespan: {sec: 0, nsec: 0}\n  liveliness: automatic\n  liveliness_lease_duration: {sec: 0, nsec: 0}\n  avoid_ros_namespace_conventions: false\n";
        let q = &Qos::parse_profiles(text).unwrap()[0];
        assert_eq!(q.history, History::KeepLast);
        assert_eq!(q.depth, 7);
        assert_eq!(q.reliability, Reliability::BestEffort);
        assert_eq!(q.durability, Durability::TransientLocal);
        assert!(q.deadline.is_unlimited());
    }

    #[test]
    fn recorder_style_unknown_history_parses() {
        // What `ros2 bag record` writes for a discovered publisher: history 3 (unknown), depth 0.
        let text = "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n";
        let q = &Qos::parse_profiles(text).unwrap()[0];
        assert_eq!(q.history, History::Unknown);
        assert_eq!(q.depth, 0);
        assert_eq!(Reliability::from_int(99), Reliability::Unknown);
    }

    #[test]
    fn bad_qos_is_an_error_not_a_panic() {
        assert!(Qos::parse_profiles("- history: sometimes").is_err());
        assert!(Qos::parse_profiles("just a string").is_err());
        assert!(Qos::parse_profiles("- depth: -3").is_err());
        assert!(Qos::parse_profiles("[unclosed").is_err());
    }
}
