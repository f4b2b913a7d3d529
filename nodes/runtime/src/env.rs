//! The ROS 2 environment variables a node honours: `ROS_DOMAIN_ID`,
//! `ROS_LOCALHOST_ONLY` / `ROS_AUTOMATIC_DISCOVERY_RANGE`, and `RMW_IMPLEMENTATION`
//! (which decides the service wire mapping, since services must match the peers' RMW).

use ros2_client::ServiceMapping;
use thiserror::Error;

/// An environment variable with a value ROS would refuse.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum EnvError {
    /// `ROS_DOMAIN_ID` that is not an integer in 0..=232.
    #[error("ROS_DOMAIN_ID={value:?} is invalid: expected an integer from 0 to 232")]
    DomainId {
        /// The value.
        value: String,
    },
    /// A service mapping name that is not auto, enhanced, cyclone or basic.
    #[error("service mapping {value:?} is invalid: expected auto, enhanced, cyclone or basic")]
    ServiceMapping {
        /// The value.
        value: String,
    },
}

/// Highest domain id ROS 2 allows (ports must stay below 65535).
pub const MAX_DOMAIN_ID: u16 = 232;

/// What the environment says about the DDS setup.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RosEnv {
    /// DDS domain (`ROS_DOMAIN_ID`, default 0).
    pub domain_id: u16,
    /// Restrict discovery and traffic to 127.0.0.1.
    pub localhost_only: bool,
    /// `RMW_IMPLEMENTATION`, if set and not empty.
    pub rmw_implementation: Option<String>,
    /// The service mapping that `RMW_IMPLEMENTATION` implies.
    pub service_mapping: ServiceMapping,
    /// Things worth a warning (deprecated or unsupported settings), already worded.
    pub warnings: Vec<String>,
}

impl Default for RosEnv {
    fn default() -> Self {
        RosEnv {
            domain_id: 0,
            localhost_only: false,
            rmw_implementation: None,
            service_mapping: ServiceMapping::Enhanced,
            warnings: Vec::new(),
        }
    }
}

impl RosEnv {
    /// Reads the process environment.
    pub fn from_env() -> Result<RosEnv, EnvError> {
        Self::from_lookup(|k| std::env::var(k).ok())
    }

    /// Reads variables through `lookup` (for tests and for launchers that pass an env).
    ///
    /// ```
    /// use agent_driver_runtime::env::RosEnv;
    /// use ros2_client::ServiceMapping;
    /// let env = RosEnv::from_lookup(|k| match k {
    ///     "ROS_DOMAIN_ID" => Some("7".into()),
    ///     "RMW_IMPLEMENTATION" => Some("rmw_cyclonedds_cpp".into()),
    ///     "ROS_AUTOMATIC_DISCOVERY_RANGE" => Some("LOCALHOST".into()),
    ///     _ => None,
    /// }).unwrap();
    /// assert_eq!(env.domain_id, 7);
    /// assert!(env.localhost_only);
    /// assert_eq!(env.service_mapping, ServiceMapping::Cyclone);
    /// ```
    pub fn from_lookup(lookup: impl Fn(&str) -> Option<String>) -> Result<RosEnv, EnvError> {
        let mut env = RosEnv::default();
        if let Some(v) = lookup("ROS_DOMAIN_ID") {
            let t = v.trim();
            if !t.is_empty() {
                env.domain_id = t
                    .parse::<u16>()
                    .ok()
                    .filter(|d| *d <= MAX_DOMAIN_ID)
                    .ok_or(EnvError::DomainId { value: v.clone() })?;
            }
        }
        let range = lookup("ROS_AUTOMATIC_DISCOVERY_RANGE")
            .map(|s| s.trim().to_ascii_uppercase())
            .filter(|s| !s.is_empty());
        match range.as_deref() {
            Some("LOCALHOST") => env.localhost_only = true,
            Some("OFF") => {
                env.localhost_only = true;
                env.warnings.push(
                    "ROS_AUTOMATIC_DISCOVERY_RANGE=OFF is not supported by RustDDS; using LOCALHOST"
                        .into(),
                );
            }
            Some("SUBNET") | Some("SYSTEM_DEFAULT") | None => {}
            Some(other) => env.warnings.push(format!(
                "ROS_AUTOMATIC_DISCOVERY_RANGE={other} is unknown; using SUBNET"
            )),
        }
        if range.is_none() && lookup("ROS_LOCALHOST_ONLY").as_deref().map(str::trim) == Some("1") {
            env.localhost_only = true;
        }
        if lookup("ROS_STATIC_PEERS").is_some_and(|s| !s.trim().is_empty()) {
            env.warnings
                .push("ROS_STATIC_PEERS is not supported by RustDDS and is ignored".into());
        }
        env.rmw_implementation = lookup("RMW_IMPLEMENTATION")
            .map(|s| s.trim().to_owned())
            .filter(|s| !s.is_empty());
        let (mapping, warning) = mapping_for_rmw(
            env.rmw_implementation.as_deref(),
            lookup("RMW_CONNEXT_REQUEST_REPLY_MAPPING").as_deref(),
        );
        env.service_mapping = mapping;
        env.warnings.extend(warning);
        Ok(env)
    }

    /// The mapping to use given the `service_mapping` parameter (`auto` or empty = the
    /// one `RMW_IMPLEMENTATION` implies).
    pub fn service_mapping_with(&self, param: &str) -> Result<ServiceMapping, EnvError> {
        match parse_service_mapping(param)? {
            Some(m) => Ok(m),
            None => Ok(self.service_mapping),
        }
    }
}

/// The service mapping of an RMW: `rmw_cyclonedds_cpp` puts a request header in the
/// payload (`Cyclone`), Fast DDS and Connext's default put it in inline QoS (`Enhanced`).
pub fn mapping_for_rmw(
    rmw: Option<&str>,
    connext_mapping: Option<&str>,
) -> (ServiceMapping, Option<String>) {
    match rmw {
        None | Some("rmw_fastrtps_cpp") | Some("rmw_fastrtps_dynamic_cpp") => {
            (ServiceMapping::Enhanced, None)
        }
        Some("rmw_cyclonedds_cpp") => (ServiceMapping::Cyclone, None),
        Some("rmw_connextdds") | Some("rmw_connextdds_cpp") => {
            match connext_mapping.map(str::trim) {
                Some("basic") => (ServiceMapping::Basic, None),
                _ => (ServiceMapping::Enhanced, None),
            }
        }
        Some(other) => (
            ServiceMapping::Enhanced,
            Some(format!(
                "RMW_IMPLEMENTATION={other} is not a DDS RMW this runtime knows; services use the Fast DDS mapping"
            )),
        ),
    }
}

/// Parses a `service_mapping` parameter: `None` for `auto` / empty.
pub fn parse_service_mapping(s: &str) -> Result<Option<ServiceMapping>, EnvError> {
    Ok(match s.trim().to_ascii_lowercase().as_str() {
        "" | "auto" => None,
        "enhanced" | "fastdds" | "fastrtps" => Some(ServiceMapping::Enhanced),
        "cyclone" | "cyclonedds" => Some(ServiceMapping::Cyclone),
        "basic" => Some(ServiceMapping::Basic),
        _ => {
            return Err(EnvError::ServiceMapping {
                value: s.to_owned(),
            })
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn env(vars: &[(&str, &str)]) -> Result<RosEnv, EnvError> {
        let m: HashMap<String, String> = vars
            .iter()
            .map(|(k, v)| ((*k).to_owned(), (*v).to_owned()))
            .collect();
        RosEnv::from_lookup(|k| m.get(k).cloned())
    }

    #[test]
    fn defaults_match_ros() {
        let e = env(&[]).unwrap();
        assert_eq!(e.domain_id, 0);
        assert!(!e.localhost_only);
        assert_eq!(e.service_mapping, ServiceMapping::Enhanced);
        assert!(e.warnings.is_empty());
    }

    #[test]
    fn domain_id_is_validated() {
        assert_eq!(env(&[("ROS_DOMAIN_ID", "232")]).unwrap().domain_id, 232);
        assert_eq!(env(&[("ROS_DOMAIN_ID", " 5 ")]).unwrap().domain_id, 5);
        assert_eq!(env(&[("ROS_DOMAIN_ID", "")]).unwrap().domain_id, 0);
        for bad in ["233", "-1", "abc", "1.5", "70000"] {
            let e = env(&[("ROS_DOMAIN_ID", bad)]).unwrap_err();
            assert!(e.to_string().contains("0 to 232"), "{e}");
        }
    }

    #[test]
    fn localhost_only_from_either_variable() {
        assert!(env(&[("ROS_LOCALHOST_ONLY", "1")]).unwrap().localhost_only);
        assert!(!env(&[("ROS_LOCALHOST_ONLY", "0")]).unwrap().localhost_only);
        assert!(
            env(&[("ROS_AUTOMATIC_DISCOVERY_RANGE", "localhost")])
                .unwrap()
                .localhost_only
        );
        // The newer variable wins over the deprecated one.
        assert!(
            !env(&[
                ("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET"),
                ("ROS_LOCALHOST_ONLY", "1")
            ])
            .unwrap()
            .localhost_only
        );
        let e = env(&[("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")]).unwrap();
        assert!(e.localhost_only && !e.warnings.is_empty());
    }

    #[test]
    fn rmw_decides_the_service_mapping() {
        let m = |rmw: &str| env(&[("RMW_IMPLEMENTATION", rmw)]).unwrap().service_mapping;
        assert_eq!(m("rmw_cyclonedds_cpp"), ServiceMapping::Cyclone);
        assert_eq!(m("rmw_fastrtps_cpp"), ServiceMapping::Enhanced);
        assert_eq!(m("rmw_connextdds"), ServiceMapping::Enhanced);
        assert_eq!(
            env(&[
                ("RMW_IMPLEMENTATION", "rmw_connextdds"),
                ("RMW_CONNEXT_REQUEST_REPLY_MAPPING", "basic")
            ])
            .unwrap()
            .service_mapping,
            ServiceMapping::Basic
        );
        let e = env(&[("RMW_IMPLEMENTATION", "rmw_zenoh_cpp")]).unwrap();
        assert_eq!(e.service_mapping, ServiceMapping::Enhanced);
        assert_eq!(e.warnings.len(), 1);
    }

    #[test]
    fn the_parameter_overrides_the_environment() {
        let e = env(&[("RMW_IMPLEMENTATION", "rmw_cyclonedds_cpp")]).unwrap();
        assert_eq!(
            e.service_mapping_with("auto").unwrap(),
            ServiceMapping::Cyclone
        );
        assert_eq!(
            e.service_mapping_with("Enhanced").unwrap(),
            ServiceMapping::Enhanced
        );
        assert!(e.service_mapping_with("zenoh").is_err());
    }
}
