//! The DDS node wrapper: one [`RosNode`] per ROS node, built from `--ros-args` and the
//! environment, with typed publishers, subscriptions, service servers and clients whose
//! names go through remapping.

use agent_driver_interfaces::sync::LockExt;
use agent_driver_interfaces::topics;
use std::collections::HashSet;
use std::future::Future;
use std::net::{IpAddr, Ipv4Addr};
use std::sync::atomic::{AtomicBool, AtomicI64, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, OnceLock, Weak};
use std::time::Duration;

use agent_driver_interfaces::{
    builtin_interfaces::msg::Time, rcl_interfaces::msg::Log, rosgraph_msgs::msg::Clock, RosMessage,
    RosService,
};
use futures::StreamExt;
use ros2_client::{
    dds::rustdds::{DomainParticipant, DomainParticipantBuilder, RTPSEntity},
    MessageTypeName, NodeOptions, ServiceMapping, ServiceTypeName,
};
use serde::{de::DeserializeOwned, Deserialize, Serialize};

use crate::{
    args::RosArgs,
    env::RosEnv,
    error::{CallError, NodeError, PublishError, ServeError},
    logging,
    names::{NameKind, NameResolver},
    param_services,
    params::{FromParam, ParamError, ParamSchema, ParamSpec, Params},
    paths::PackageDirs,
    qos::{self, QosProfile},
    shutdown::Shutdown,
};

pub use ros2_client::{MessageInfo, RmwRequestId as RequestId};

/// Name of the built-in parameter that switches [`RosNode::now`] to `/clock`.
pub const USE_SIM_TIME: &str = "use_sim_time";
/// Name of the built-in parameter that overrides the service wire mapping.
pub const SERVICE_MAPPING: &str = "service_mapping";

/// Serde-transparent wrapper: ros2-client wants its own `Message` marker trait on
/// service payloads, which the orphan rule forbids implementing for generated types.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(transparent)]
pub(crate) struct Wire<T>(pub T);

impl<T: Serialize + DeserializeOwned> ros2_client::Message for Wire<T> {}

fn dds_err(e: impl std::fmt::Display) -> NodeError {
    NodeError::Dds(e.to_string())
}

/// One DDS participant. Nodes built without one get their own; several nodes may share.
#[derive(Clone)]
pub struct RosContext {
    inner: ros2_client::Context,
}

impl RosContext {
    /// Creates the participant on `env.domain_id`, restricted to 127.0.0.1 when
    /// `env.localhost_only`.
    pub fn new(env: &RosEnv) -> Result<RosContext, NodeError> {
        let mut b = DomainParticipantBuilder::new(env.domain_id);
        if env.localhost_only {
            b = b.with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)]);
        }
        let dp = b.build().map_err(|e| {
            NodeError::Dds(format!(
                "cannot create a DDS participant on domain {}: {e}",
                env.domain_id
            ))
        })?;
        let inner = ros2_client::Context::from_domain_participant(dp).map_err(dds_err)?;
        Ok(RosContext { inner })
    }

    /// The DDS domain.
    pub fn domain_id(&self) -> u16 {
        self.inner.domain_id()
    }

    /// The underlying ros2-client context (escape hatch).
    pub fn ros2_context(&self) -> &ros2_client::Context {
        &self.inner
    }
}

/// Builds a [`RosNode`]. See the crate docs for an example.
pub struct RosNodeBuilder {
    name: String,
    namespace: String,
    schema: ParamSchema,
    args: Option<RosArgs>,
    env: Option<RosEnv>,
    context: Option<RosContext>,
    shutdown: Option<Shutdown>,
    signals: bool,
    dirs: Option<PackageDirs>,
}

impl RosNodeBuilder {
    /// A node called `name` (before `__node` remapping) in namespace `/`.
    pub fn new(name: &str) -> Self {
        RosNodeBuilder {
            name: name.to_owned(),
            namespace: "/".to_owned(),
            schema: ParamSchema::new(),
            args: None,
            env: None,
            context: None,
            shutdown: None,
            signals: true,
            dirs: None,
        }
    }

    /// The default namespace (before `__ns` remapping).
    pub fn namespace(mut self, ns: &str) -> Self {
        self.namespace = ns.to_owned();
        self
    }

    /// The node's parameters.
    pub fn schema(mut self, schema: ParamSchema) -> Self {
        self.schema = schema;
        self
    }

    /// Parsed `--ros-args` (default: parse this process's command line).
    pub fn args(mut self, args: RosArgs) -> Self {
        self.args = Some(args);
        self
    }

    /// The environment (default: [`RosEnv::from_env`]).
    pub fn env(mut self, env: RosEnv) -> Self {
        self.env = Some(env);
        self
    }

    /// Share a participant with other nodes of this process.
    pub fn context(mut self, context: &RosContext) -> Self {
        self.context = Some(context.clone());
        self
    }

    /// Use this shutdown token (e.g. one shared by several nodes).
    pub fn shutdown(mut self, shutdown: Shutdown) -> Self {
        self.shutdown = Some(shutdown);
        self
    }

    /// Where path parameter defaults resolve (default: [`PackageDirs::from_env`]).
    pub fn package_dirs(mut self, dirs: PackageDirs) -> Self {
        self.dirs = Some(dirs);
        self
    }

    /// Whether to trigger shutdown on SIGINT / SIGTERM (default true).
    pub fn handle_signals(mut self, on: bool) -> Self {
        self.signals = on;
        self
    }

    /// Creates the node: parses names and parameters (failing on bad values), creates
    /// the DDS node, and starts the parameter services and, if asked, the
    /// `/clock` listener and `/rosout` forwarding. Must run inside a tokio runtime.
    pub fn build(self) -> Result<RosNode, NodeError> {
        tokio::runtime::Handle::try_current().map_err(|_| NodeError::NoRuntime)?;
        let args = match self.args {
            Some(a) => a,
            None => RosArgs::from_env()?.0,
        };
        let env = match self.env {
            Some(e) => e,
            None => RosEnv::from_env()?,
        };
        logging::try_init(&args);
        for ignored in &args.ignored {
            tracing::warn!("ignoring unsupported ROS argument {ignored:?}");
        }
        for w in &env.warnings {
            tracing::warn!("{w}");
        }
        let names = NameResolver::new(&self.name, &self.namespace, &args)?;
        let fqn = names.fully_qualified_name();
        let schema = self
            .schema
            .param_if_absent(
                ParamSpec::new(USE_SIM_TIME, false)
                    .description("use the time published on /clock (rosgraph_msgs/Clock)"),
            )
            .param_if_absent(
                ParamSpec::new(SERVICE_MAPPING, "auto")
                    .description(
                        "service wire mapping: auto (from RMW_IMPLEMENTATION), enhanced (Fast DDS), cyclone, basic",
                    )
                    .one_of(&["auto", "enhanced", "cyclone", "basic"])
                    .read_only(),
            );
        let given = args.params_for(&fqn);
        let schema = if schema.has_path_defaults() {
            let dirs = self.dirs.unwrap_or_else(PackageDirs::from_env);
            schema.resolve_path_defaults(&given, &dirs)?
        } else {
            schema
        };
        let params = Params::new(schema, &given)?;
        let mapping = env.service_mapping_with(&params.get::<String>(SERVICE_MAPPING)?)?;
        let context = match self.context {
            Some(c) => c,
            None => RosContext::new(&env)?,
        };
        // No ros2-client Spinner on purpose: everything it would serve is done here
        // instead (parameter services with the right mapping, rosgraph_msgs/Clock,
        // discovery-based waits), and its spin loop would subscribe to /clock as
        // builtin_interfaces/Time, showing every node with a wrongly typed reader.
        // `ros_discovery_info` (for `ros2 node list`) is published by the Context.
        let node = context
            .inner
            .new_node(
                names.ros2_node_name()?,
                NodeOptions::new()
                    .start_parameter_services(false)
                    .enable_rosout(false),
            )
            .map_err(dds_err)?;
        let shutdown = self.shutdown.unwrap_or_default();
        if self.signals {
            shutdown.install_signal_handlers();
        }
        tracing::info!(
            node = %fqn,
            domain = context.domain_id(),
            localhost_only = env.localhost_only,
            service_mapping = ?mapping,
            "node started"
        );
        let inner = Arc::new(Inner {
            node: Mutex::new(node),
            names,
            params,
            mapping,
            context,
            shutdown,
            closed: Shutdown::new(),
            sim_nanos: Arc::new(AtomicI64::new(NO_SIM_TIME)),
            clock_started: AtomicBool::new(false),
        });
        let node = RosNode { inner };
        param_services::start(&node)?;
        node.start_clock_watch();
        if args.rosout_logs {
            node.start_rosout()?;
        }
        Ok(node)
    }
}

const NO_SIM_TIME: i64 = i64::MIN;

struct Inner {
    node: Mutex<ros2_client::Node>,
    names: NameResolver,
    params: Params,
    mapping: ServiceMapping,
    context: RosContext,
    shutdown: Shutdown,
    /// Triggered when the node is dropped, so its background tasks end too.
    closed: Shutdown,
    sim_nanos: Arc<AtomicI64>,
    clock_started: AtomicBool,
}

impl Drop for Inner {
    fn drop(&mut self) {
        self.closed.trigger();
    }
}

/// A running ROS 2 node. Cheap to clone; the DDS node lives until the last clone drops.
#[derive(Clone)]
pub struct RosNode {
    inner: Arc<Inner>,
}

/// A [`RosNode`] reference that does not keep the node alive.
#[derive(Clone)]
pub struct WeakRosNode(Weak<Inner>);

impl WeakRosNode {
    /// The node, if it still exists.
    pub fn upgrade(&self) -> Option<RosNode> {
        self.0.upgrade().map(|inner| RosNode { inner })
    }
}

impl RosNode {
    /// A reference that does not keep the node alive (for background tasks).
    pub fn downgrade(&self) -> WeakRosNode {
        WeakRosNode(Arc::downgrade(&self.inner))
    }

    /// Starts building a node called `name`.
    pub fn builder(name: &str) -> RosNodeBuilder {
        RosNodeBuilder::new(name)
    }

    fn lock(&self) -> MutexGuard<'_, ros2_client::Node> {
        // The ros2-client node stays consistent even if a holder panicked.
        self.inner.node.lock_or_recover()
    }

    /// The base name after remapping.
    pub fn name(&self) -> &str {
        self.inner.names.node_name()
    }

    /// The namespace after remapping.
    pub fn namespace(&self) -> &str {
        self.inner.names.namespace()
    }

    /// `/namespace/name`.
    pub fn fully_qualified_name(&self) -> String {
        self.inner.names.fully_qualified_name()
    }

    /// The name resolver (for names this runtime does not create endpoints for).
    pub fn names(&self) -> &NameResolver {
        &self.inner.names
    }

    /// The node's parameters.
    pub fn params(&self) -> &Params {
        &self.inner.params
    }

    /// Shortcut for `params().get::<T>(name)`.
    pub fn param<T: FromParam>(&self, name: &str) -> Result<T, ParamError> {
        self.inner.params.get(name)
    }

    /// The service wire mapping every service of this node uses.
    pub fn service_mapping(&self) -> ServiceMapping {
        self.inner.mapping
    }

    /// The node's participant.
    pub fn context(&self) -> &RosContext {
        &self.inner.context
    }

    fn participant(&self) -> DomainParticipant {
        self.inner.context.inner.domain_participant()
    }

    /// The shutdown token (SIGINT / SIGTERM trigger it unless disabled).
    pub fn shutdown(&self) -> &Shutdown {
        &self.inner.shutdown
    }

    /// Waits until shutdown is triggered.
    pub async fn wait_for_shutdown(&self) {
        self.inner.shutdown.wait().await
    }

    /// Runs `work` unless the node shuts down first ([`Shutdown::until`]): `None` on
    /// shutdown, so a loop reads `let Some(x) = node.until_shutdown(work).await else { break };`.
    pub async fn until_shutdown<F: Future>(&self, work: F) -> Option<F::Output> {
        self.inner.shutdown.until(work).await
    }

    /// Resolves when the node is dropped or shutdown is triggered (for background tasks).
    pub(crate) fn stopped(&self) -> impl Future<Output = ()> + Send + 'static {
        let a = self.inner.shutdown.clone();
        let b = self.inner.closed.clone();
        async move {
            tokio::select! {
                _ = a.wait() => {}
                _ = b.wait() => {}
            }
        }
    }

    /// ROS time: the last `/clock` when `use_sim_time` is true (zero before the first
    /// one, as in rclcpp), the system clock otherwise.
    pub fn now(&self) -> Time {
        time_from_nanos(self.now_nanos())
    }

    /// [`RosNode::now`] as nanoseconds since the epoch.
    pub fn now_nanos(&self) -> i64 {
        if self.is_sim_time() {
            match self.inner.sim_nanos.load(Ordering::Acquire) {
                NO_SIM_TIME => 0,
                n => n,
            }
        } else {
            system_nanos()
        }
    }

    /// Whether `use_sim_time` is on.
    pub fn is_sim_time(&self) -> bool {
        self.inner.params.get::<bool>(USE_SIM_TIME).unwrap_or(false)
    }

    /// Whether a `/clock` message has arrived.
    pub fn sim_time_received(&self) -> bool {
        self.inner.sim_nanos.load(Ordering::Acquire) != NO_SIM_TIME
    }

    fn topic_for<T: RosMessage>(
        &self,
        name: &str,
        kind: NameKind,
        qos: &QosProfile,
    ) -> Result<(String, ros2_client::dds::rustdds::Topic), NodeError> {
        let resolved = self.inner.names.resolve(name, kind)?;
        let ros_name = crate::names::to_ros2_name(&resolved)?;
        let type_name = MessageTypeName::new(T::PACKAGE, T::NAME);
        debug_assert_eq!(type_name.dds_msg_type(), T::DDS_TYPE_NAME);
        let topic = self
            .lock()
            .create_topic(&ros_name, type_name, qos)
            .map_err(|e| NodeError::Dds(format!("topic {resolved}: {e}")))?;
        Ok((resolved, topic))
    }

    /// A publisher on `name` (remapped, `~` and relative names resolved).
    pub fn publisher<T: RosMessage>(
        &self,
        name: &str,
        qos: QosProfile,
    ) -> Result<RosPublisher<T>, NodeError> {
        let (topic_name, topic) = self.topic_for::<T>(name, NameKind::Topic, &qos)?;
        let inner = self
            .lock()
            .create_publisher::<T>(&topic, Some(qos))
            .map_err(|e| NodeError::Dds(format!("publisher {topic_name}: {e}")))?;
        Ok(RosPublisher {
            inner,
            node: self.clone(),
            topic: topic_name,
            first_wait: None,
            settle: Duration::ZERO,
            first_done: AtomicBool::new(false),
        })
    }

    /// A publisher for per-frame data: reliable keep-last `depth` ([`qos::frame_data`]),
    /// whose first [`RosPublisher::publish`] waits up to `wait` for a subscriber and,
    /// if one matched during that wait, `settle` more so the peer can process the
    /// discovery before data arrives (Cyclone readers otherwise skip early samples).
    pub fn frame_publisher<T: RosMessage>(
        &self,
        name: &str,
        depth: usize,
        wait: Duration,
        settle: Duration,
    ) -> Result<RosPublisher<T>, NodeError> {
        let mut p = self.publisher::<T>(name, qos::frame_data(depth))?;
        p.first_wait = Some(wait);
        p.settle = settle;
        Ok(p)
    }

    /// A subscription on `name` (remapped).
    pub fn subscription<T: RosMessage>(
        &self,
        name: &str,
        qos: QosProfile,
    ) -> Result<RosSubscription<T>, NodeError> {
        let (topic_name, topic) = self.topic_for::<T>(name, NameKind::Topic, &qos)?;
        let inner = self
            .lock()
            .create_subscription::<T>(&topic, Some(qos))
            .map_err(|e| NodeError::Dds(format!("subscription {topic_name}: {e}")))?;
        Ok(RosSubscription {
            inner,
            node: self.clone(),
            topic: topic_name,
            decode_errors: AtomicU64::new(0),
        })
    }

    /// Subscribes `name` (remapped) and hands every message to `on_message` on a task of
    /// its own, until the node shuts down (the task then ends).
    pub fn spawn_subscriber<T: RosMessage>(
        &self,
        name: &str,
        qos: QosProfile,
        mut on_message: impl FnMut(T) + Send + 'static,
    ) -> Result<tokio::task::JoinHandle<()>, NodeError> {
        let sub = self.subscription::<T>(name, qos)?;
        Ok(tokio::spawn(async move {
            while let Some((msg, _info)) = sub.recv_until_shutdown().await {
                on_message(msg);
            }
        }))
    }

    /// A service server on `name` with the node's service mapping and services QoS.
    pub fn service_server<S: RosService>(
        &self,
        name: &str,
    ) -> Result<RosServiceServer<S>, NodeError> {
        self.service_server_with_qos(name, qos::services())
    }

    /// [`RosNode::service_server`] with another QoS.
    pub fn service_server_with_qos<S: RosService>(
        &self,
        name: &str,
        qos: QosProfile,
    ) -> Result<RosServiceServer<S>, NodeError> {
        let service = self.inner.names.resolve(name, NameKind::Service)?;
        let ros_name = crate::names::to_ros2_name(&service)?;
        let inner = self
            .lock()
            .create_server::<Wire<S::Request>, Wire<S::Response>>(
                self.inner.mapping,
                &ros_name,
                &ServiceTypeName::new(S::PACKAGE, S::NAME),
                qos.clone(),
                qos,
            )
            .map_err(|e| NodeError::Dds(format!("service server {service}: {e}")))?;
        let participant = self.participant();
        let (request_topic, reply_topic) = dds_service_topics(&service);
        let key = (participant.guid().to_bytes(), request_topic);
        local_servers().lock_or_recover().insert(key.clone());
        Ok(RosServiceServer {
            inner,
            service,
            reply_topic,
            participant,
            local_key: key,
            answered: Mutex::default(),
        })
    }

    /// A service client for `name` with the node's service mapping and services QoS.
    pub fn service_client<S: RosService>(
        &self,
        name: &str,
    ) -> Result<RosServiceClient<S>, NodeError> {
        let service = self.inner.names.resolve(name, NameKind::Service)?;
        let ros_name = crate::names::to_ros2_name(&service)?;
        let qos = qos::services();
        let inner = self
            .lock()
            .create_client::<Wire<S::Request>, Wire<S::Response>>(
                self.inner.mapping,
                &ros_name,
                &ServiceTypeName::new(S::PACKAGE, S::NAME),
                qos.clone(),
                qos,
            )
            .map_err(|e| NodeError::Dds(format!("service client {service}: {e}")))?;
        let (request_topic, reply_topic) = dds_service_topics(&service);
        Ok(RosServiceClient {
            inner,
            request_topic,
            reply_topic,
            service,
            participant: self.participant(),
            available_since: Mutex::new(None),
            one_at_a_time: tokio::sync::Mutex::new(()),
        })
    }

    /// Starts the `/clock` listener now if `use_sim_time` is on, and again whenever a
    /// parameter change turns it on.
    fn start_clock_watch(&self) {
        if self.is_sim_time() {
            self.start_clock();
        }
        let weak: Weak<Inner> = Arc::downgrade(&self.inner);
        let mut changes = self.inner.params.subscribe();
        let stopped = self.stopped();
        tokio::spawn(async move {
            tokio::pin!(stopped);
            loop {
                tokio::select! {
                    _ = &mut stopped => break,
                    r = changes.changed() => if r.is_err() { break },
                }
                let Some(inner) = weak.upgrade() else { break };
                let node = RosNode { inner };
                if node.is_sim_time() {
                    node.start_clock();
                }
            }
        });
    }

    fn start_clock(&self) {
        if self.inner.clock_started.swap(true, Ordering::AcqRel) {
            return;
        }
        let sub = match self.subscription::<Clock>(topics::CLOCK, qos::clock()) {
            Ok(s) => s,
            Err(e) => {
                tracing::error!("cannot subscribe to /clock, sim time stays at zero: {e}");
                return;
            }
        };
        let sim = Arc::clone(&self.inner.sim_nanos);
        let stopped = self.stopped();
        // The task must not keep the node alive, so it keeps the raw subscription only,
        // plus the participant, declared first so that it is dropped after the reader.
        let RosSubscription { inner: raw, .. } = sub;
        let ctx = self.inner.context.clone();
        tokio::spawn(async move {
            let _ctx = ctx;
            let raw = raw;
            let stream = raw.async_stream();
            futures::pin_mut!(stream);
            tokio::pin!(stopped);
            loop {
                tokio::select! {
                    _ = &mut stopped => break,
                    m = stream.next() => match m {
                        Some(Ok((clock, _))) => {
                            sim.store(nanos_from_time(&clock.clock), Ordering::Release);
                        }
                        Some(Err(e)) => tracing::warn!("bad /clock message: {e}"),
                        None => break,
                    }
                }
            }
        });
        tracing::info!("use_sim_time: following /clock");
    }

    fn start_rosout(&self) -> Result<(), NodeError> {
        let publisher = self.publisher::<Log>(topics::ROSOUT, qos::rosout())?;
        let (tx, mut rx) = tokio::sync::mpsc::channel::<logging::LogRecord>(256);
        if !logging::set_rosout_sink(tx) {
            // Another node of this process forwards the logs already.
            return Ok(());
        }
        let logger = self
            .fully_qualified_name()
            .trim_start_matches('/')
            .replace('/', ".");
        let RosPublisher { inner: raw, .. } = publisher;
        let sim = Arc::clone(&self.inner.sim_nanos);
        let params = self.inner.params.clone();
        let stopped = self.stopped();
        let ctx = self.inner.context.clone();
        tokio::spawn(async move {
            // Dropped in reverse order: the writer before the participant.
            let _ctx = ctx;
            let raw = raw;
            tokio::pin!(stopped);
            let mut failed_once = false;
            loop {
                let rec = tokio::select! {
                    _ = &mut stopped => break,
                    r = rx.recv() => match r { Some(r) => r, None => break },
                };
                let sim_time = params.get::<bool>(USE_SIM_TIME).unwrap_or(false);
                let stamp = if sim_time {
                    time_from_nanos(sim.load(Ordering::Acquire).max(0))
                } else {
                    time_from_nanos(system_nanos())
                };
                let msg = Log {
                    stamp,
                    level: rec.level,
                    name: logger.clone(),
                    msg: rec.msg,
                    file: rec.file,
                    function: rec.function,
                    line: rec.line,
                };
                if let Err(e) = raw.publish(msg) {
                    if !failed_once {
                        failed_once = true;
                        eprintln!("cannot publish to /rosout: {e}");
                    }
                }
            }
        });
        Ok(())
    }
}

pub(crate) fn system_nanos() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
        .unwrap_or(0)
}

/// The stamp conversions, re-exported where the nodes have always found them.
pub use agent_driver_interfaces::time::{nanos_from_time, time_from_nanos};

/// A typed publisher.
pub struct RosPublisher<T: RosMessage> {
    inner: ros2_client::Publisher<T>,
    node: RosNode,
    topic: String,
    first_wait: Option<Duration>,
    settle: Duration,
    first_done: AtomicBool,
}

impl<T: RosMessage> RosPublisher<T> {
    /// The raw ros2-client publisher, without the reference that keeps the node alive.
    pub(crate) fn into_raw(self) -> ros2_client::Publisher<T> {
        self.inner
    }

    /// The resolved topic name.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// Publishes without waiting for subscribers (a reliable writer may still wait up
    /// to the QoS `max_blocking_time` for room in its window).
    pub fn try_publish(&self, msg: T) -> Result<(), PublishError> {
        self.inner.publish(msg).map_err(|e| PublishError::Dds {
            topic: self.topic.clone(),
            reason: e.to_string(),
        })
    }

    /// Publishes; for a [`RosNode::frame_publisher`] the first call first waits
    /// (bounded) for a subscriber.
    pub async fn publish(&self, msg: T) -> Result<(), PublishError> {
        if let Some(wait) = self.first_wait {
            if !self.first_done.swap(true, Ordering::AcqRel) && self.subscription_count() == 0 {
                if self.wait_for_subscribers(1, wait).await {
                    tokio::time::sleep(self.settle).await;
                } else {
                    tracing::warn!(topic = %self.topic, "no subscriber after {wait:?}; publishing anyway");
                }
            }
        }
        self.inner
            .async_publish(msg)
            .await
            .map_err(|e| PublishError::Dds {
                topic: self.topic.clone(),
                reason: e.to_string(),
            })
    }

    /// How many subscriptions of other participants have been discovered on this topic.
    /// (Counting from discovery rather than from ros2-client's match table, which logs
    /// an error for every query before the first match.)
    pub fn subscription_count(&self) -> usize {
        let dds = dds_topic_name(&self.topic);
        self.node
            .participant()
            .discovered_readers()
            .iter()
            .filter(|r| r.subscription_topic_data.topic_name == dds)
            .count()
    }

    /// Waits until at least `min` subscriptions are matched; `false` on timeout.
    pub async fn wait_for_subscribers(&self, min: usize, timeout: Duration) -> bool {
        poll_until(timeout, || self.subscription_count() >= min).await
    }
}

/// `rt/a/b` for the topic `/a/b`.
fn dds_topic_name(topic: &str) -> String {
    format!("rt/{}", topic.trim_start_matches('/'))
}

/// Request and reply DDS topics of the service `/a/b`.
fn dds_service_topics(service: &str) -> (String, String) {
    let rel = service.trim_start_matches('/');
    (format!("rq/{rel}Request"), format!("rr/{rel}Reply"))
}

/// (participant GUID, request topic) of a server created by this process.
type LocalServer = ([u8; 16], String);

/// Servers created by this process, per participant: discovery only lists *other*
/// participants' endpoints, so a client in the same participant looks here.
fn local_servers() -> &'static Mutex<HashSet<LocalServer>> {
    static SET: OnceLock<Mutex<HashSet<LocalServer>>> = OnceLock::new();
    SET.get_or_init(Mutex::default)
}

/// How long a server waits for the requesting client's reply reader to be discovered
/// before answering: a volatile reply writer that has not matched that reader yet
/// drops the reply for good (rmw servers wait too, for up to 100 ms).
const REPLY_READER_WAIT: Duration = Duration::from_secs(1);

/// How long a server waits before its first reply to a client whose reply reader it has
/// discovered: RustDDS matches the reply writer to a discovered reader on another thread,
/// and a reply written before that match reaches the client as a GAP, lost for good
/// (seen in captures with rclpy clients that started together with the graph).
const FIRST_REPLY_SETTLE: Duration = Duration::from_millis(50);

/// Clients remembered as answered, per server, before the set starts over.
const ANSWERED_CLIENTS_MAX: usize = 4096;

/// How long a fresh client waits after first discovering a server before its first
/// request, so the server has matched the client's endpoints (a ROS server that has
/// not matched our reply reader yet would drop the reply).
const FIRST_CALL_SETTLE: Duration = Duration::from_millis(250);

async fn poll_until(timeout: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let deadline = tokio::time::Instant::now() + timeout;
    loop {
        if cond() {
            return true;
        }
        if tokio::time::Instant::now() >= deadline {
            return false;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// A typed subscription.
pub struct RosSubscription<T: RosMessage> {
    inner: ros2_client::Subscription<T>,
    node: RosNode,
    topic: String,
    decode_errors: AtomicU64,
}

impl<T: RosMessage> RosSubscription<T> {
    /// The resolved topic name.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// The next message. Samples that do not decode as `T` are skipped, logged and
    /// counted ([`RosSubscription::decode_errors`]).
    pub async fn recv(&self) -> (T, MessageInfo) {
        loop {
            match self.inner.async_take().await {
                Ok(m) => return m,
                Err(e) => self.count_error(e),
            }
        }
    }

    /// The next message, or `None` once the node shuts down (at once if it already has).
    pub async fn recv_until_shutdown(&self) -> Option<(T, MessageInfo)> {
        self.node.until_shutdown(self.recv()).await
    }

    /// The messages as a stream that ends when the node shuts down.
    pub fn until_shutdown(&self) -> impl futures::Stream<Item = (T, MessageInfo)> + '_ {
        futures::stream::unfold(self, |sub| async move {
            sub.recv_until_shutdown().await.map(|m| (m, sub))
        })
    }

    /// A message if one is waiting, without blocking.
    pub fn try_recv(&self) -> Option<(T, MessageInfo)> {
        loop {
            match self.inner.take() {
                Ok(m) => return m,
                Err(e) => self.count_error(e),
            }
        }
    }

    fn count_error(&self, e: impl std::fmt::Display) {
        let n = self.decode_errors.fetch_add(1, Ordering::Relaxed) + 1;
        tracing::warn!(topic = %self.topic, errors = n, "dropping undecodable message: {e}");
    }

    /// How many samples could not be decoded so far.
    pub fn decode_errors(&self) -> u64 {
        self.decode_errors.load(Ordering::Relaxed)
    }

    /// How many publishers of other participants have been discovered on this topic.
    pub fn publisher_count(&self) -> usize {
        let dds = dds_topic_name(&self.topic);
        self.node
            .participant()
            .discovered_writers()
            .iter()
            .filter(|w| w.publication_topic_data.topic_name == dds)
            .count()
    }

    /// Waits until at least one publisher is matched; `false` on timeout.
    pub async fn wait_for_publisher(&self, timeout: Duration) -> bool {
        poll_until(timeout, || self.publisher_count() > 0).await
    }
}

/// A typed service server.
pub struct RosServiceServer<S: RosService> {
    inner: ros2_client::Server<Wire<S::Request>, Wire<S::Response>>,
    service: String,
    reply_topic: String,
    participant: DomainParticipant,
    local_key: LocalServer,
    /// Request writers already answered: their reply readers are matched.
    answered: Mutex<HashSet<[u8; 16]>>,
}

impl<S: RosService> Drop for RosServiceServer<S> {
    fn drop(&mut self) {
        local_servers().lock_or_recover().remove(&self.local_key);
    }
}

impl<S: RosService> RosServiceServer<S> {
    /// The resolved service name.
    pub fn service(&self) -> &str {
        &self.service
    }

    /// The next request and the id to answer it with.
    pub async fn next_request(&self) -> Result<(RequestId, S::Request), ServeError> {
        self.inner
            .async_receive_request()
            .await
            .map(|(id, Wire(req))| (id, req))
            .map_err(|e| ServeError::Dds {
                service: self.service.clone(),
                reason: e.to_string(),
            })
    }

    /// Whether the reply reader of the client that sent `id` is discovered. The first 8
    /// bytes of the request id's GUID are the client participant's (all mappings keep
    /// them; Cyclone's in-band header only carries the last 8).
    fn requester_reader_known(&self, id: &RequestId) -> bool {
        let want = &id.writer_gid.as_bytes()[..8];
        if self.participant.guid().to_bytes()[..8] == *want {
            return true; // our own participant: matched locally
        }
        self.participant.discovered_readers().iter().any(|r| {
            r.subscription_topic_data.topic_name == self.reply_topic
                && r.reader_proxy.remote_reader_guid.to_bytes()[..8] == *want
        })
    }

    /// Answers the request `id`, after waiting (bounded) until the client's reply
    /// reader is discovered so the reply is not dropped.
    pub async fn respond(&self, id: RequestId, response: S::Response) -> Result<(), ServeError> {
        let first_reply = {
            let mut answered = self.answered.lock_or_recover();
            if answered.len() >= ANSWERED_CLIENTS_MAX {
                answered.clear();
            }
            answered.insert(*id.writer_gid.as_bytes())
        };
        if first_reply {
            if self.requester_reader_known(&id)
                || poll_until(REPLY_READER_WAIT, || self.requester_reader_known(&id)).await
            {
                // discovery and writer matching run on different RustDDS threads
                tokio::time::sleep(FIRST_REPLY_SETTLE).await;
            } else {
                tracing::debug!(service = %self.service, "client reply reader not discovered; replying anyway");
            }
        }
        self.inner
            .async_send_response(id, Wire(response))
            .await
            .map_err(|e| ServeError::Dds {
                service: self.service.clone(),
                reason: e.to_string(),
            })
    }

    /// Answers requests with `handler`, one at a time, until `stop` resolves. Receive
    /// and send errors are logged and serving goes on.
    pub async fn serve<F, Fut>(&self, stop: impl Future<Output = ()>, mut handler: F)
    where
        F: FnMut(S::Request) -> Fut,
        Fut: Future<Output = S::Response>,
    {
        tokio::pin!(stop);
        loop {
            let (id, req) = tokio::select! {
                _ = &mut stop => break,
                r = self.next_request() => match r {
                    Ok(x) => x,
                    Err(e) => { tracing::warn!("{e}"); continue; }
                },
            };
            let resp = handler(req).await;
            if let Err(e) = self.respond(id, resp).await {
                tracing::warn!("{e}");
            }
        }
    }
}

/// A typed service client with timeouts.
pub struct RosServiceClient<S: RosService> {
    inner: ros2_client::Client<Wire<S::Request>, Wire<S::Response>>,
    service: String,
    request_topic: String,
    reply_topic: String,
    participant: DomainParticipant,
    available_since: Mutex<Option<tokio::time::Instant>>,
    // ros2-client matches responses per call on one reader; concurrent calls would take
    // (and discard) each other's responses, so calls on one client are serialised.
    one_at_a_time: tokio::sync::Mutex<()>,
}

impl<S: RosService> RosServiceClient<S> {
    /// The resolved service name.
    pub fn service(&self) -> &str {
        &self.service
    }

    /// Whether a server is known: discovered in another participant (a reader of the
    /// request topic and a writer of the reply topic) or created by this process in
    /// the same participant.
    pub fn is_available(&self) -> bool {
        let dp = &self.participant;
        let local = local_servers()
            .lock_or_recover()
            .contains(&(dp.guid().to_bytes(), self.request_topic.clone()));
        let available = local
            || (dp
                .discovered_readers()
                .iter()
                .any(|r| r.subscription_topic_data.topic_name == self.request_topic)
                && dp
                    .discovered_writers()
                    .iter()
                    .any(|w| w.publication_topic_data.topic_name == self.reply_topic));
        if available {
            let mut since = self.available_since.lock_or_recover();
            since.get_or_insert_with(tokio::time::Instant::now);
        }
        available
    }

    /// Waits until [`RosServiceClient::is_available`], at most `timeout`.
    pub async fn wait_for_service(&self, timeout: Duration) -> Result<(), CallError> {
        if poll_until(timeout, || self.is_available()).await {
            Ok(())
        } else {
            Err(CallError::NotAvailable {
                service: self.service.clone(),
                waited: timeout,
            })
        }
    }

    /// Calls the service within `timeout` (which covers waiting for a server to be
    /// discovered and waiting behind another call of this client):
    /// [`CallError::NotAvailable`] if no server was found, [`CallError::Timeout`] if it
    /// did not answer in time.
    pub async fn call(
        &self,
        request: S::Request,
        timeout: Duration,
    ) -> Result<S::Response, CallError> {
        let start = tokio::time::Instant::now();
        if !poll_until(timeout, || self.is_available()).await {
            return Err(CallError::NotAvailable {
                service: self.service.clone(),
                waited: timeout,
            });
        }
        let since = self.available_since.lock_or_recover().unwrap_or(start);
        let settle_until = since + FIRST_CALL_SETTLE;
        let call = async {
            tokio::time::sleep_until(settle_until).await;
            let _turn = self.one_at_a_time.lock().await;
            self.inner
                .async_call_service(Wire(request))
                .await
                .map(|Wire(r)| r)
                .map_err(|e| CallError::Dds {
                    service: self.service.clone(),
                    reason: e.to_string(),
                })
        };
        match tokio::time::timeout_at(start + timeout, call).await {
            Ok(r) => r,
            Err(_) => Err(CallError::Timeout {
                service: self.service.clone(),
                after: timeout,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_conversions_round_trip() {
        let t = time_from_nanos(1_700_000_000_123_456_789);
        assert_eq!((t.sec, t.nanosec), (1_700_000_000, 123_456_789));
        assert_eq!(nanos_from_time(&t), 1_700_000_000_123_456_789);
        let neg = time_from_nanos(-1);
        assert_eq!((neg.sec, neg.nanosec), (-1, 999_999_999));
        assert_eq!(time_from_nanos(i64::MAX).sec, i32::MAX);
    }

    #[test]
    fn building_outside_tokio_is_a_clear_error() {
        let r = RosNode::builder("x")
            .args(RosArgs::default())
            .env(RosEnv::default())
            .build();
        assert!(matches!(r, Err(NodeError::NoRuntime)));
    }
}
