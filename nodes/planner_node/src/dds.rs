//! The DDS implementations of the chain's access traits: `CallTool` / `ListTools` to the
//! tool server and `QueryMemory` to the memory service, each call with a timeout. After
//! a failure a service is skipped for `retry_after`, so a dead service costs one
//! timeout, not one per call.

use agent_driver_interfaces::sync::LockExt;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use agent_driver_interfaces::agent_driver_msgs::srv::{
    CallTool, CallToolRequest, ListTools, ListToolsRequest, QueryMemory, QueryMemoryRequest,
    QueryMemoryResponse,
};
use agent_driver_interfaces::builtin_interfaces::msg::Time;
use agent_driver_planner::access::{AccessError, BoxFuture, MemoryAccess, ToolAccess, ToolReply};
use agent_driver_runtime::RosServiceClient;
use agent_driver_tools::Module;
use serde_json::Value;

/// Remembers the last failure of a service.
struct Breaker {
    retry_after: Duration,
    failed: Mutex<Option<(Instant, String)>>,
}

impl Breaker {
    fn new(retry_after: Duration) -> Breaker {
        Breaker {
            retry_after,
            failed: Mutex::new(None),
        }
    }

    fn open(&self) -> Option<AccessError> {
        let g = self.failed.lock_or_recover();
        match &*g {
            Some((t, why)) if t.elapsed() < self.retry_after => Some(AccessError::Skipped {
                why: why.clone(),
                retry_after: self.retry_after,
            }),
            _ => None,
        }
    }

    fn record(&self, r: Result<(), String>) {
        let mut g = self.failed.lock_or_recover();
        *g = r.err().map(|why| (Instant::now(), why));
    }
}

/// The tool server over DDS.
pub struct DdsTools {
    call: RosServiceClient<CallTool>,
    list: RosServiceClient<ListTools>,
    timeout: Duration,
    breaker: Breaker,
    name: String,
}

impl DdsTools {
    /// Clients for the two services, with a per-call timeout.
    pub fn new(
        call: RosServiceClient<CallTool>,
        list: RosServiceClient<ListTools>,
        timeout: Duration,
        retry_after: Duration,
    ) -> DdsTools {
        let name = call.service().to_string();
        DdsTools {
            call,
            list,
            timeout,
            breaker: Breaker::new(retry_after),
            name,
        }
    }
}

impl ToolAccess for DdsTools {
    fn name(&self) -> &str {
        &self.name
    }

    fn list_tools(&self, module: Option<Module>) -> BoxFuture<'_, Result<Vec<Value>, AccessError>> {
        Box::pin(async move {
            if let Some(skipped) = self.breaker.open() {
                return Err(skipped);
            }
            let req = ListToolsRequest {
                module: module.map(|m| m.name().to_string()).unwrap_or_default(),
            };
            let r = self.list.call(req, self.timeout).await;
            let r = r.map_err(|e| e.to_string()).and_then(|resp| {
                serde_json::from_str::<Vec<Value>>(&resp.tools_json).map_err(|e| {
                    format!(
                        "{}: tools_json is not a JSON array: {e}",
                        self.list.service()
                    )
                })
            });
            self.breaker
                .record(r.as_ref().map(|_| ()).map_err(Clone::clone));
            r.map_err(AccessError::Failed)
        })
    }

    fn call_tool<'a>(
        &'a self,
        stamp: &'a Time,
        function: &'a str,
        arguments: &'a str,
    ) -> BoxFuture<'a, Result<ToolReply, AccessError>> {
        Box::pin(async move {
            if let Some(skipped) = self.breaker.open() {
                return Err(skipped);
            }
            let req = CallToolRequest {
                frame_stamp: stamp.clone(),
                function_name: function.to_string(),
                arguments_json: arguments.to_string(),
            };
            match self.call.call(req, self.timeout).await {
                Ok(resp) => {
                    self.breaker.record(Ok(()));
                    let json = if resp.ok {
                        serde_json::from_str(&resp.result_json).unwrap_or(Value::Null)
                    } else {
                        Value::Null
                    };
                    Ok(ToolReply {
                        ok: resp.ok,
                        text: resp.text,
                        json,
                        error: resp.error,
                    })
                }
                Err(e) => {
                    self.breaker.record(Err(e.to_string()));
                    Err(AccessError::Failed(e.to_string()))
                }
            }
        })
    }
}

/// The memory service over DDS.
pub struct DdsMemory {
    query: RosServiceClient<QueryMemory>,
    timeout: Duration,
    breaker: Breaker,
    name: String,
}

impl DdsMemory {
    /// A client with a per-call timeout.
    pub fn new(
        query: RosServiceClient<QueryMemory>,
        timeout: Duration,
        retry_after: Duration,
    ) -> DdsMemory {
        let name = query.service().to_string();
        DdsMemory {
            query,
            timeout,
            breaker: Breaker::new(retry_after),
            name,
        }
    }
}

impl MemoryAccess for DdsMemory {
    fn name(&self) -> &str {
        &self.name
    }

    fn query(
        &self,
        req: QueryMemoryRequest,
    ) -> BoxFuture<'_, Result<QueryMemoryResponse, AccessError>> {
        Box::pin(async move {
            if let Some(skipped) = self.breaker.open() {
                return Err(skipped);
            }
            let r = self.query.call(req, self.timeout).await;
            self.breaker
                .record(r.as_ref().map(|_| ()).map_err(|e| e.to_string()));
            r.map_err(|e| AccessError::Failed(e.to_string()))
        })
    }
}
