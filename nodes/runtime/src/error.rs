//! Errors of the DDS-facing half of the runtime.

use std::time::Duration;

use thiserror::Error;

use crate::{args::ArgsError, env::EnvError, names::NameError, params::ParamError};

/// Why a node or one of its endpoints could not be created.
#[derive(Debug, Error)]
pub enum NodeError {
    /// Bad `--ros-args`.
    #[error(transparent)]
    Args(#[from] ArgsError),
    /// Bad environment variable.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// Bad node, topic or service name.
    #[error(transparent)]
    Name(#[from] NameError),
    /// Bad parameter value or schema.
    #[error(transparent)]
    Param(#[from] ParamError),
    /// The DDS layer refused (participant, topic, reader or writer creation).
    #[error("DDS: {0}")]
    Dds(String),
    /// The node was built outside a tokio runtime (it spawns its background tasks there).
    #[error("a RosNode must be built inside a tokio runtime")]
    NoRuntime,
}

/// Why a service call failed.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum CallError {
    /// No response within the timeout.
    #[error("service {service}: no response within {after:?}")]
    Timeout {
        /// The resolved service name.
        service: String,
        /// The timeout that passed.
        after: Duration,
    },
    /// No server appeared within the wait.
    #[error("service {service}: no server available after {waited:?}")]
    NotAvailable {
        /// The resolved service name.
        service: String,
        /// How long we waited.
        waited: Duration,
    },
    /// The request could not be written or the response not read.
    #[error("service {service}: DDS: {reason}")]
    Dds {
        /// The resolved service name.
        service: String,
        /// What the DDS layer said.
        reason: String,
    },
}

/// Why a message could not be published.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum PublishError {
    /// The DDS writer refused, e.g. `WouldBlock` when the reliable window stayed full.
    #[error("publish on {topic}: {reason}")]
    Dds {
        /// The resolved topic name.
        topic: String,
        /// What the DDS layer said.
        reason: String,
    },
}

/// Why a service server could not receive a request or send a response.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum ServeError {
    /// The DDS layer failed.
    #[error("service {service}: DDS: {reason}")]
    Dds {
        /// The resolved service name.
        service: String,
        /// What the DDS layer said.
        reason: String,
    },
}
