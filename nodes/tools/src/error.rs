//! Typed errors of a tool call, worded so that the LLM can correct its next call.

use thiserror::Error;

/// Why a tool call was refused.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ToolError {
    /// No function of that name.
    #[error("unknown function '{name}'; available functions: {known}")]
    UnknownFunction {
        /// the name asked for
        name: String,
        /// comma-separated names of the functions that exist
        known: String,
    },
    /// The arguments are not a JSON object.
    #[error("arguments of {function} are not a valid JSON object: {detail}")]
    BadJson {
        /// function called
        function: String,
        /// parser message
        detail: String,
    },
    /// A required argument is absent.
    #[error("{function} needs the argument '{argument}' ({expected})")]
    MissingArgument {
        /// function called
        function: String,
        /// argument name
        argument: String,
        /// what it must be
        expected: String,
    },
    /// An argument that the function does not take.
    #[error("{function} has no argument '{argument}'; its arguments are: {known}")]
    UnknownArgument {
        /// function called
        function: String,
        /// the extra argument
        argument: String,
        /// the arguments it takes
        known: String,
    },
    /// An argument of the wrong JSON type.
    #[error("argument '{argument}' of {function} must be {expected}, got {got}")]
    WrongType {
        /// function called
        function: String,
        /// argument name (with index for list items)
        argument: String,
        /// what it must be
        expected: String,
        /// the JSON it got
        got: String,
    },
    /// A number outside its bounds.
    #[error(
        "argument '{argument}' of {function} is {value}, outside the allowed range {min} to {max}"
    )]
    OutOfRange {
        /// function called
        function: String,
        /// argument name
        argument: String,
        /// value given
        value: String,
        /// lower bound
        min: String,
        /// upper bound
        max: String,
    },
    /// Too many locations, ids or waypoints in one call.
    #[error("argument '{argument}' of {function} has {count} items, at most {max} are allowed; split the call")]
    TooMany {
        /// function called
        function: String,
        /// argument name
        argument: String,
        /// items given
        count: usize,
        /// cap
        max: usize,
    },
}
