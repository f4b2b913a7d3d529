//! How the chain reaches the tool library and the memory: two small traits with an
//! in-process implementation here (the tool registry on a frame, the memory library) and
//! a DDS one in the node (CallTool / QueryMemory clients), so the same chain runs in a
//! bench and in the graph.

use std::future::Future;
use std::pin::Pin;

use agent_driver_interfaces::agent_driver_msgs::srv::{QueryMemoryRequest, QueryMemoryResponse};
use agent_driver_interfaces::builtin_interfaces::msg::Time;
use agent_driver_memory::Memory;
use agent_driver_tools::{Frame, Module, ToolRegistry};
use serde_json::Value;

/// A boxed future, so the traits stay object safe.
pub type BoxFuture<'a, T> = Pin<Box<dyn Future<Output = T> + Send + 'a>>;

/// Runs a future that never waits (the in-process tool library, a memory without
/// re-ranking) to completion, without a runtime.
pub fn poll_ready<F: Future>(f: F) -> F::Output {
    let mut f = std::pin::pin!(f);
    let mut cx = std::task::Context::from_waker(std::task::Waker::noop());
    loop {
        if let std::task::Poll::Ready(v) = f.as_mut().poll(&mut cx) {
            return v;
        }
        std::thread::yield_now();
    }
}

/// Why a service could not be used at all (as opposed to a tool saying no).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum AccessError {
    /// The stage's deadline had passed before the call.
    #[error("stage deadline passed")]
    DeadlinePassed,
    /// No answer within the time the stage had left.
    #[error("no answer within {0:?}")]
    Timeout(std::time::Duration),
    /// The service failed recently and is not asked again yet.
    #[error("{why} (not retried for {retry_after:?})")]
    Skipped {
        /// Its last failure.
        why: String,
        /// How long a failed service is skipped.
        retry_after: std::time::Duration,
    },
    /// The call failed: transport, the client's own timeout, a malformed answer.
    #[error("{0}")]
    Failed(String),
}

/// The answer of one tool call.
#[derive(Clone, Debug, PartialEq)]
pub struct ToolReply {
    /// Whether the function ran.
    pub ok: bool,
    /// Text for the LLM.
    pub text: String,
    /// The JSON result (`Value::Null` when not ok).
    pub json: Value,
    /// What went wrong, when not ok.
    pub error: String,
}

/// The tool library as the chain sees it.
pub trait ToolAccess: Send + Sync {
    /// Where the tools run, for trace notes ("in-process", "/agent_driver/call_tool").
    fn name(&self) -> &str;
    /// OpenAI tool schemas of `module` (all when `None`).
    fn list_tools(&self, module: Option<Module>) -> BoxFuture<'_, Result<Vec<Value>, AccessError>>;
    /// Calls `function` with JSON-object `arguments` on the frame of `stamp`.
    fn call_tool<'a>(
        &'a self,
        stamp: &'a Time,
        function: &'a str,
        arguments: &'a str,
    ) -> BoxFuture<'a, Result<ToolReply, AccessError>>;
}

/// The memory as the chain sees it.
pub trait MemoryAccess: Send + Sync {
    /// Where the memory is, for trace notes.
    fn name(&self) -> &str;
    /// One `QueryMemory`.
    fn query(
        &self,
        req: QueryMemoryRequest,
    ) -> BoxFuture<'_, Result<QueryMemoryResponse, AccessError>>;
}

/// The tool registry on one frame, in this process.
pub struct LocalTools<'a> {
    /// The registry (its parameters decide the text frame).
    pub registry: &'a ToolRegistry,
    /// The frame every call reads, whatever the stamp.
    pub frame: &'a Frame,
}

impl ToolAccess for LocalTools<'_> {
    fn name(&self) -> &str {
        "in-process tool library"
    }

    fn list_tools(&self, module: Option<Module>) -> BoxFuture<'_, Result<Vec<Value>, AccessError>> {
        let s = self.registry.schemas(module);
        Box::pin(async move { Ok(s) })
    }

    fn call_tool<'a>(
        &'a self,
        _stamp: &'a Time,
        function: &'a str,
        arguments: &'a str,
    ) -> BoxFuture<'a, Result<ToolReply, AccessError>> {
        let reply = match self.registry.call(self.frame, function, arguments) {
            Ok(out) => ToolReply {
                ok: true,
                text: out.text,
                json: out.json,
                error: String::new(),
            },
            Err(e) => ToolReply {
                ok: false,
                text: String::new(),
                json: Value::Null,
                error: e.to_string(),
            },
        };
        Box::pin(async move { Ok(reply) })
    }
}

/// The memory library in this process.
pub struct LocalMemory<'a>(pub &'a Memory);

impl MemoryAccess for LocalMemory<'_> {
    fn name(&self) -> &str {
        "in-process memory"
    }

    fn query(
        &self,
        req: QueryMemoryRequest,
    ) -> BoxFuture<'_, Result<QueryMemoryResponse, AccessError>> {
        Box::pin(async move { Ok(self.0.query(&req).await) })
    }
}

/// A memory with the reference's five traffic rules and no experiences: the last resort
/// when the memory service is down and no store is open in-process.
pub struct BuiltinRules;

/// The reference's five commonsense rules, in our wording.
pub const BUILTIN_RULES: &str = "*****Traffic Rules:*****\n\
- Avoid collision with other objects.\n\
- Always drive on drivable regions.\n\
- Avoid driving on occupied regions.\n\
- Pay attention to your ego-states and historical trajectory when planning.\n\
- Maintain a safe distance from the objects in front of you.\n";

impl MemoryAccess for BuiltinRules {
    fn name(&self) -> &str {
        "built-in traffic rules"
    }

    fn query(
        &self,
        _req: QueryMemoryRequest,
    ) -> BoxFuture<'_, Result<QueryMemoryResponse, AccessError>> {
        Box::pin(async move {
            Ok(QueryMemoryResponse {
                ok: true,
                commonsense: BUILTIN_RULES.into(),
                path: "builtin".into(),
                ..QueryMemoryResponse::default()
            })
        })
    }
}
