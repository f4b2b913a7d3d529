//! Node, topic and service names: expansion (`~`, relative, `{node}`), remapping and
//! validation, producing the absolute names that ros2-client needs.
//!
//! ros2-client builds DDS names itself but has no `~`, no remapping, and turns a
//! relative name on a node in `/` into `rt//x`. So every name goes through
//! [`NameResolver`] first and reaches ros2-client only as an absolute [`ros2_client::Name`].

use thiserror::Error;

use crate::args::{RemapKind, RemapRule, RosArgs};

/// An invalid node name, namespace, topic or service name.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum NameError {
    /// A topic or service name that is not valid after expansion.
    #[error("invalid name {name:?}: {reason}")]
    Invalid {
        /// The name as given (or as expanded, when that is what failed).
        name: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A node base name that is not `[A-Za-z_][A-Za-z0-9_]*`.
    #[error("invalid node name {name:?}: {reason}")]
    NodeName {
        /// The name.
        name: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A node namespace that is not absolute or has bad tokens.
    #[error("invalid namespace {namespace:?}: {reason}")]
    Namespace {
        /// The namespace.
        namespace: String,
        /// What is wrong with it.
        reason: String,
    },
}

/// Whether a name is a topic or a service (remap rules can be limited to one kind).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NameKind {
    /// A topic name.
    Topic,
    /// A service name.
    Service,
}

/// Checks a node base name (`planner`): `[A-Za-z_][A-Za-z0-9_]*`.
pub fn validate_node_name(name: &str) -> Result<(), NameError> {
    let bad = |reason: &str| NameError::NodeName {
        name: name.to_owned(),
        reason: reason.to_owned(),
    };
    let first = name.chars().next().ok_or_else(|| bad("it is empty"))?;
    if first.is_ascii_digit() {
        return Err(bad("it must not start with a digit"));
    }
    if let Some(c) = name
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_'))
    {
        return Err(bad(&format!(
            "it contains {c:?} (allowed: letters, digits, '_')"
        )));
    }
    Ok(())
}

/// Normalises and checks a namespace: `car` and `/car/` become `/car`; `/` stays `/`.
pub fn normalize_namespace(namespace: &str) -> Result<String, NameError> {
    let trimmed = namespace.trim_end_matches('/');
    if trimmed.is_empty() {
        return Ok("/".to_owned());
    }
    let abs = if trimmed.starts_with('/') {
        trimmed.to_owned()
    } else {
        format!("/{trimmed}")
    };
    validate_absolute_name(&abs).map_err(|reason| NameError::Namespace {
        namespace: namespace.to_owned(),
        reason,
    })?;
    Ok(abs)
}

/// Checks an absolute name (`/a/b_c/d`), returning the reason it is invalid. Besides
/// the ROS rules this rejects repeated underscores, which ros2-client refuses.
fn validate_absolute_name(name: &str) -> Result<(), String> {
    if !name.starts_with('/') {
        return Err("it is not absolute".into());
    }
    if name == "/" {
        return Err("it is empty".into());
    }
    if name.ends_with('/') {
        return Err("it must not end with '/'".into());
    }
    if name.contains("//") {
        return Err("it contains '//'".into());
    }
    for tok in name[1..].split('/') {
        if let Some(c) = tok
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || *c == '_'))
        {
            return Err(format!(
                "it contains {c:?} (allowed: letters, digits, '_', '/')"
            ));
        }
        if tok.starts_with(|c: char| c.is_ascii_digit()) {
            return Err(format!("its part {tok:?} starts with a digit"));
        }
        if tok.contains("__") {
            return Err(format!("its part {tok:?} contains '__'"));
        }
    }
    Ok(())
}

/// Turns an absolute, valid name into the [`ros2_client::Name`] ros2-client wants.
pub fn to_ros2_name(absolute: &str) -> Result<ros2_client::Name, NameError> {
    validate_absolute_name(absolute).map_err(|reason| NameError::Invalid {
        name: absolute.to_owned(),
        reason,
    })?;
    ros2_client::Name::parse(absolute).map_err(|e| NameError::Invalid {
        name: absolute.to_owned(),
        reason: e.to_string(),
    })
}

/// A node's final name and namespace plus the remap rules that apply to it.
#[derive(Clone, Debug)]
pub struct NameResolver {
    original_name: String,
    node_name: String,
    namespace: String,
    rules: Vec<RemapRule>,
}

impl NameResolver {
    /// Applies `__node` / `__ns` rules from `args` to the node's default name and
    /// namespace and keeps the other rules for [`NameResolver::resolve`].
    ///
    /// ```
    /// use agent_driver_runtime::{args::RosArgs, names::{NameKind, NameResolver}};
    /// let (args, _) = RosArgs::parse(["x", "--ros-args", "-r", "__ns:=/car", "-r", "odom:=/loc/odom"]).unwrap();
    /// let names = NameResolver::new("planner", "/", &args).unwrap();
    /// assert_eq!(names.fully_qualified_name(), "/car/planner");
    /// assert_eq!(names.resolve("~/status", NameKind::Topic).unwrap(), "/car/planner/status");
    /// assert_eq!(names.resolve("odom", NameKind::Topic).unwrap(), "/loc/odom");
    /// assert_eq!(names.resolve("/diagnostics", NameKind::Topic).unwrap(), "/diagnostics");
    /// ```
    pub fn new(
        default_name: &str,
        default_namespace: &str,
        args: &RosArgs,
    ) -> Result<Self, NameError> {
        validate_node_name(default_name)?;
        let mut node_name = default_name.to_owned();
        let mut namespace = normalize_namespace(default_namespace)?;
        let mut rules = Vec::new();
        let mut name_done = false;
        let mut ns_done = false;
        for r in &args.remaps {
            let for_us = r.node.as_deref().is_none_or(|n| n == default_name);
            match r.from.as_str() {
                // The first matching rule wins, as in rcl.
                "__node" | "__name" => {
                    if for_us && !name_done {
                        validate_node_name(&r.to)?;
                        node_name = r.to.clone();
                        name_done = true;
                    }
                }
                "__ns" => {
                    if for_us && !ns_done {
                        namespace = normalize_namespace(&r.to)?;
                        ns_done = true;
                    }
                }
                _ => rules.push(r.clone()),
            }
        }
        Ok(NameResolver {
            original_name: default_name.to_owned(),
            node_name,
            namespace,
            rules,
        })
    }

    /// The node's base name after `__node` remapping.
    pub fn node_name(&self) -> &str {
        &self.node_name
    }

    /// The node's namespace after `__ns` remapping (`/` or `/a/b`).
    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    /// `/namespace/name`.
    pub fn fully_qualified_name(&self) -> String {
        if self.namespace == "/" {
            format!("/{}", self.node_name)
        } else {
            format!("{}/{}", self.namespace, self.node_name)
        }
    }

    /// Expands a name without remapping: `{node}`, `{ns}`/`{namespace}`, `~` (the node's
    /// fully qualified name), relative names (under the namespace). Returns an absolute,
    /// validated name.
    pub fn expand(&self, name: &str) -> Result<String, NameError> {
        let invalid = |reason: String| NameError::Invalid {
            name: name.to_owned(),
            reason,
        };
        if name.is_empty() {
            return Err(invalid("it is empty".into()));
        }
        let ns_sub = if self.namespace == "/" {
            ""
        } else {
            self.namespace.as_str()
        };
        let mut s = name
            .replace("{node}", &self.node_name)
            .replace("{namespace}", ns_sub)
            .replace("{ns}", ns_sub);
        if s.contains('{') || s.contains('}') {
            return Err(invalid(
                "unknown substitution (only {node}, {ns}, {namespace})".into(),
            ));
        }
        if let Some(rest) = s.strip_prefix('~') {
            if !(rest.is_empty() || rest.starts_with('/')) {
                return Err(invalid("'~' must be followed by '/'".into()));
            }
            s = format!("{}{rest}", self.fully_qualified_name());
        } else if !s.starts_with('/') {
            s = format!("{ns_sub}/{s}");
        }
        validate_absolute_name(&s).map_err(invalid)?;
        Ok(s)
    }

    /// Expands `name` and applies the first remap rule that matches it. Returns the
    /// absolute name to use on the wire (without `rt/`).
    pub fn resolve(&self, name: &str, kind: NameKind) -> Result<String, NameError> {
        let expanded = self.expand(name)?;
        for r in &self.rules {
            let kind_ok = match r.kind {
                RemapKind::Any => true,
                RemapKind::Topic => kind == NameKind::Topic,
                RemapKind::Service => kind == NameKind::Service,
            };
            let node_ok = r
                .node
                .as_deref()
                .is_none_or(|n| n == self.node_name || n == self.original_name);
            if !(kind_ok && node_ok) {
                continue;
            }
            // A rule whose `from` does not expand cannot match anything; skip it.
            match self.expand(&r.from) {
                Ok(from) if from == expanded => return self.expand(&r.to),
                _ => {}
            }
        }
        Ok(expanded)
    }

    /// [`NameResolver::resolve`], then conversion to a [`ros2_client::Name`].
    pub fn ros2_name(&self, name: &str, kind: NameKind) -> Result<ros2_client::Name, NameError> {
        to_ros2_name(&self.resolve(name, kind)?)
    }

    /// The [`ros2_client::NodeName`] for this node.
    pub fn ros2_node_name(&self) -> Result<ros2_client::NodeName, NameError> {
        ros2_client::NodeName::new(&self.namespace, &self.node_name).map_err(|e| {
            NameError::NodeName {
                name: self.fully_qualified_name(),
                reason: e.to_string(),
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn resolver(default_ns: &str, rules: &[&str]) -> NameResolver {
        let mut argv = vec!["x", "--ros-args"];
        for r in rules {
            argv.push("-r");
            argv.push(r);
        }
        let (args, _) = RosArgs::parse(argv).unwrap();
        NameResolver::new("planner", default_ns, &args).unwrap()
    }

    #[test]
    fn relative_private_and_absolute_names_expand() {
        let root = resolver("/", &[]);
        assert_eq!(root.expand("chatter").unwrap(), "/chatter");
        assert_eq!(root.expand("a/b").unwrap(), "/a/b");
        assert_eq!(root.expand("~").unwrap(), "/planner");
        assert_eq!(
            root.expand("~/get_parameters").unwrap(),
            "/planner/get_parameters"
        );
        assert_eq!(root.expand("/abs/x").unwrap(), "/abs/x");
        assert_eq!(root.expand("{node}/out").unwrap(), "/planner/out");
        let car = resolver("/car", &[]);
        assert_eq!(car.expand("chatter").unwrap(), "/car/chatter");
        assert_eq!(car.expand("~/x").unwrap(), "/car/planner/x");
        assert_eq!(car.expand("{ns}/x").unwrap(), "/car/x");
        assert_eq!(car.expand("/x").unwrap(), "/x");
    }

    #[test]
    fn invalid_names_are_rejected_with_a_reason() {
        let r = resolver("/", &[]);
        for (bad, why) in [
            ("", "empty"),
            ("a//b", "'//'"),
            ("a/", "end with"),
            ("1abc", "digit"),
            ("a b", "' '"),
            ("~x", "'~'"),
            ("a__b", "'__'"),
            ("{foo}/x", "substitution"),
        ] {
            let e = r.expand(bad).unwrap_err();
            assert!(e.to_string().contains(why), "{bad}: {e}");
        }
    }

    #[test]
    fn node_and_namespace_remaps_apply_first_match() {
        let r = resolver("/", &["__node:=brain", "__ns:=car/", "__node:=ignored"]);
        assert_eq!(r.node_name(), "brain");
        assert_eq!(r.namespace(), "/car");
        assert_eq!(r.fully_qualified_name(), "/car/brain");
        let other = resolver("/", &["other:__node:=x", "planner:__ns:=/p"]);
        assert_eq!(other.node_name(), "planner");
        assert_eq!(other.namespace(), "/p");
        let (args, _) = RosArgs::parse(["x", "--ros-args", "-r", "__node:=1bad"]).unwrap();
        assert!(matches!(
            NameResolver::new("planner", "/", &args),
            Err(NameError::NodeName { .. })
        ));
        assert!(matches!(
            NameResolver::new("plan-ner", "/", &RosArgs::default()),
            Err(NameError::NodeName { .. })
        ));
    }

    #[test]
    fn topic_remaps_match_after_expansion() {
        let r = resolver(
            "/car",
            &[
                "odom:=/localization/kinematic_state",
                "/planning/out:=~/out",
                "other_node:plan:=/nope",
                "planner:plan:=/yes",
                "rosservice://call:=/svc/call",
            ],
        );
        // `odom` expands to /car/odom; the rule's `from` expands the same way.
        assert_eq!(
            r.resolve("odom", NameKind::Topic).unwrap(),
            "/localization/kinematic_state"
        );
        assert_eq!(
            r.resolve("/car/odom", NameKind::Topic).unwrap(),
            "/localization/kinematic_state"
        );
        assert_eq!(r.resolve("/odom", NameKind::Topic).unwrap(), "/odom");
        assert_eq!(
            r.resolve("/planning/out", NameKind::Topic).unwrap(),
            "/car/planner/out"
        );
        assert_eq!(r.resolve("plan", NameKind::Topic).unwrap(), "/yes");
        assert_eq!(r.resolve("call", NameKind::Topic).unwrap(), "/car/call");
        assert_eq!(r.resolve("call", NameKind::Service).unwrap(), "/svc/call");
    }

    #[test]
    fn ros2_names_are_absolute_so_no_double_slash() {
        let r = resolver("/", &[]);
        let node = r.ros2_node_name().unwrap();
        let n = r.ros2_name("chatter", NameKind::Topic).unwrap();
        assert!(n.is_absolute());
        assert_eq!(n.to_dds_name("rt", &node, ""), "rt/chatter");
        let n = r.ros2_name("~/list_parameters", NameKind::Service).unwrap();
        assert_eq!(
            n.to_dds_name("rq", &node, "Request"),
            "rq/planner/list_parametersRequest"
        );
        let car = resolver("/car", &[]);
        let n = car.ros2_name("a/b", NameKind::Topic).unwrap();
        assert_eq!(
            n.to_dds_name("rt", &car.ros2_node_name().unwrap(), ""),
            "rt/car/a/b"
        );
    }

    #[test]
    fn namespaces_normalise() {
        assert_eq!(normalize_namespace("").unwrap(), "/");
        assert_eq!(normalize_namespace("/").unwrap(), "/");
        assert_eq!(normalize_namespace("a/b/").unwrap(), "/a/b");
        assert!(normalize_namespace("/a//b").is_err());
        assert!(normalize_namespace("/a b").is_err());
    }
}
