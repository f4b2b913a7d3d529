//! Supervision of a set of child processes: start them, restart the ones that die (with
//! exponential backoff and a bounded number of restarts per time window), say why each
//! one died, and stop them all cleanly (SIGINT, then SIGKILL after a grace period).
//!
//! Nothing here knows about ROS: a [`ChildSpec`] is a program with arguments, so the same
//! supervisor runs the seven nodes, a bag player or a test's `sh -c` script.
//!
//! Each child runs in its own process group, so a terminal's Ctrl-C reaches only the
//! supervisor, which then stops the children in order, and a signal to the group also
//! reaches whatever the child started itself. On Linux each child also gets SIGTERM if
//! the thread that spawned it dies (`PR_SET_PDEATHSIG`), so a SIGKILLed supervisor leaves
//! no orphans behind; run [`Supervisor::run`] on a thread that lives as long as it does
//! (a current-thread runtime, or a multi-thread runtime's worker threads).

use agent_driver_interfaces::sync::LockExt;
use std::collections::VecDeque;
use std::fmt;
use std::os::unix::process::ExitStatusExt;
use std::path::PathBuf;
use std::process::{ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::io::{AsyncBufReadExt, AsyncRead, BufReader};
use tokio::process::{Child, Command};
use tokio::sync::{mpsc, watch};
use tokio::task::JoinSet;

/// What the supervisor does when a child exits on its own.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExitAction {
    /// Start it again, within the [`RestartPolicy`] (a node).
    Restart,
    /// Stop every other child too, and end the run (a bag player that reached the end).
    StopAll,
    /// Leave it stopped and keep the others running.
    Leave,
}

/// One child process to supervise.
#[derive(Clone, Debug)]
pub struct ChildSpec {
    /// Name used in every report (the node name).
    pub name: String,
    /// The executable.
    pub program: PathBuf,
    /// Its arguments.
    pub args: Vec<String>,
    /// Environment variables set on top of the inherited environment.
    pub env: Vec<(String, String)>,
    /// Working directory; the supervisor's own when `None`.
    pub cwd: Option<PathBuf>,
    /// What to do when it exits by itself.
    pub on_exit: ExitAction,
}

impl ChildSpec {
    /// A child that is restarted when it dies, run in the current directory.
    pub fn new(name: impl Into<String>, program: impl Into<PathBuf>, args: Vec<String>) -> Self {
        ChildSpec {
            name: name.into(),
            program: program.into(),
            args,
            env: Vec::new(),
            cwd: None,
            on_exit: ExitAction::Restart,
        }
    }

    /// The command line, shell-quoted where needed, for logs and `--dry-run`.
    pub fn command_line(&self) -> String {
        std::iter::once(self.program.display().to_string())
            .chain(self.args.iter().cloned())
            .map(|a| shell_quote(&a))
            .collect::<Vec<_>>()
            .join(" ")
    }
}

fn shell_quote(s: &str) -> String {
    let plain = !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./:=,@%+".contains(c));
    if plain {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

/// When and how fast dead children are started again.
#[derive(Clone, Debug, PartialEq)]
pub struct RestartPolicy {
    /// At most this many restarts of one child within [`window`](Self::window); one
    /// more death and the supervisor gives up on it. 0 disables restarts.
    pub max_restarts: u32,
    /// The sliding window for `max_restarts`. A child that ran this long before dying
    /// also starts its backoff afresh.
    pub window: Duration,
    /// Delay before the first restart; doubled for each quick death after it.
    pub backoff_initial: Duration,
    /// Upper bound of the delay.
    pub backoff_max: Duration,
}

impl Default for RestartPolicy {
    fn default() -> Self {
        RestartPolicy {
            max_restarts: 5,
            window: Duration::from_secs(60),
            backoff_initial: Duration::from_millis(500),
            backoff_max: Duration::from_secs(10),
        }
    }
}

impl RestartPolicy {
    /// The delay before restart number `n` of a run of quick deaths (1-based):
    /// `backoff_initial * 2^(n-1)`, at most `backoff_max`.
    pub fn backoff(&self, n: u32) -> Duration {
        let factor = 2u32.saturating_pow(n.saturating_sub(1));
        self.backoff_initial
            .saturating_mul(factor)
            .min(self.backoff_max)
    }
}

/// How the supervisor as a whole behaves.
#[derive(Clone, Debug)]
pub struct SupervisorConfig {
    /// Restarts of children whose [`ExitAction`] is `Restart`.
    pub restart: RestartPolicy,
    /// Time between SIGINT and SIGKILL when stopping a child.
    pub grace: Duration,
    /// How many of a child's last stderr lines a death report quotes.
    pub stderr_tail_lines: usize,
    /// Stop everything when the supervisor gives up on one child (a graph with a node
    /// missing is broken); otherwise the others keep running.
    pub stop_all_on_give_up: bool,
    /// Copy the children's stdout / stderr lines to ours, prefixed with `[name]`.
    pub forward_output: bool,
    /// Delay between the first starts of consecutive children (so they start in order
    /// rather than all in the same instant).
    pub start_interval: Duration,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        SupervisorConfig {
            restart: RestartPolicy::default(),
            grace: Duration::from_secs(5),
            stderr_tail_lines: 20,
            stop_all_on_give_up: true,
            forward_output: true,
            start_interval: Duration::ZERO,
        }
    }
}

/// How a child process ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExitReason {
    /// It exited with this code.
    Code(i32),
    /// A signal ended it.
    Signal(i32),
}

impl ExitReason {
    /// From a waited-for exit status.
    pub fn from_status(status: ExitStatus) -> ExitReason {
        match (status.code(), status.signal()) {
            (Some(code), _) => ExitReason::Code(code),
            (None, Some(sig)) => ExitReason::Signal(sig),
            // neither code nor signal cannot happen for a waited-for child on Unix
            (None, None) => ExitReason::Code(-1),
        }
    }
}

impl fmt::Display for ExitReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            ExitReason::Code(c) => write!(f, "exit code {c}"),
            ExitReason::Signal(s) => write!(f, "signal {s} ({})", signal_name(s)),
        }
    }
}

/// The conventional name of a signal number.
pub fn signal_name(sig: i32) -> &'static str {
    match sig {
        libc::SIGHUP => "SIGHUP",
        libc::SIGINT => "SIGINT",
        libc::SIGQUIT => "SIGQUIT",
        libc::SIGILL => "SIGILL",
        libc::SIGTRAP => "SIGTRAP",
        libc::SIGABRT => "SIGABRT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGFPE => "SIGFPE",
        libc::SIGKILL => "SIGKILL",
        libc::SIGUSR1 => "SIGUSR1",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGUSR2 => "SIGUSR2",
        libc::SIGPIPE => "SIGPIPE",
        libc::SIGALRM => "SIGALRM",
        libc::SIGTERM => "SIGTERM",
        _ => "unknown signal",
    }
}

/// Something that happened to a child; every event is also logged.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// A child was started (`start` counts from 1).
    Started {
        /// Child name.
        name: String,
        /// Its process id.
        pid: u32,
        /// How many times it has been started, this one included.
        start: u32,
    },
    /// The program could not be started at all.
    SpawnFailed {
        /// Child name.
        name: String,
        /// Why.
        error: String,
    },
    /// A child exited without being asked to.
    Died {
        /// Child name.
        name: String,
        /// Its process id.
        pid: u32,
        /// Exit code or signal.
        reason: ExitReason,
        /// How long it had run.
        ran_for: Duration,
        /// Its last stderr lines, oldest first.
        stderr_tail: Vec<String>,
    },
    /// A dead child will be started again after `delay`.
    Restarting {
        /// Child name.
        name: String,
        /// Backoff delay.
        delay: Duration,
        /// Which restart within the window this is (1-based).
        restart: u32,
        /// The policy's bound.
        max: u32,
        /// The policy's window.
        window: Duration,
    },
    /// The supervisor stopped restarting a child.
    GaveUp {
        /// Child name.
        name: String,
        /// Restarts within the window before this death.
        restarts: u32,
        /// The policy's window.
        window: Duration,
    },
    /// SIGINT sent to a child that is being stopped.
    Stopping {
        /// Child name.
        name: String,
        /// Its process id.
        pid: u32,
    },
    /// The grace period ran out (or a second stop request came): SIGKILL sent.
    Killed {
        /// Child name.
        name: String,
        /// Its process id.
        pid: u32,
    },
    /// A child that was asked to stop has exited.
    Stopped {
        /// Child name.
        name: String,
        /// Exit code or signal.
        reason: ExitReason,
    },
    /// A child whose [`ExitAction`] is not `Restart` exited by itself.
    Finished {
        /// Child name.
        name: String,
        /// Exit code or signal.
        reason: ExitReason,
    },
}

impl Event {
    /// The child the event is about.
    pub fn name(&self) -> &str {
        match self {
            Event::Started { name, .. }
            | Event::SpawnFailed { name, .. }
            | Event::Died { name, .. }
            | Event::Restarting { name, .. }
            | Event::GaveUp { name, .. }
            | Event::Stopping { name, .. }
            | Event::Killed { name, .. }
            | Event::Stopped { name, .. }
            | Event::Finished { name, .. } => name,
        }
    }
}

impl fmt::Display for Event {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Event::Started { name, pid, start } if *start == 1 => {
                write!(f, "{name} started (pid {pid})")
            }
            Event::Started { name, pid, start } => {
                write!(f, "{name} started again (pid {pid}, start {start})")
            }
            Event::SpawnFailed { name, error } => write!(f, "{name} could not be started: {error}"),
            Event::Died {
                name,
                pid,
                reason,
                ran_for,
                stderr_tail,
            } => {
                write!(
                    f,
                    "{name} (pid {pid}) died after {:.1} s: {reason}",
                    ran_for.as_secs_f64()
                )?;
                if stderr_tail.is_empty() {
                    write!(f, "; it wrote nothing to stderr")
                } else {
                    write!(f, "; its last stderr lines:")?;
                    for line in stderr_tail {
                        write!(f, "\n  | {line}")?;
                    }
                    Ok(())
                }
            }
            Event::Restarting {
                name,
                delay,
                restart,
                max,
                window,
            } => write!(
                f,
                "restarting {name} in {:.1} s (restart {restart} of at most {max} per {} s)",
                delay.as_secs_f64(),
                window.as_secs()
            ),
            Event::GaveUp {
                name,
                restarts,
                window,
            } => write!(
                f,
                "giving up on {name}: it died again after {restarts} restarts within {} s",
                window.as_secs()
            ),
            Event::Stopping { name, pid } => write!(f, "stopping {name} (SIGINT to pid {pid})"),
            Event::Killed { name, pid } => {
                write!(f, "{name} (pid {pid}) did not stop in time: SIGKILL")
            }
            Event::Stopped { name, reason } => write!(f, "{name} stopped ({reason})"),
            Event::Finished { name, reason } => write!(f, "{name} finished ({reason})"),
        }
    }
}

/// How a run ended.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Outcome {
    /// Children the supervisor gave up on (restart budget spent, or restarts disabled).
    pub gave_up: Vec<String>,
    /// Children with a `StopAll` or `Leave` action that exited by themselves, and how.
    pub finished: Vec<(String, ExitReason)>,
}

impl Outcome {
    /// Whether every child ran until it was asked to stop, or finished with code 0.
    pub fn is_clean(&self) -> bool {
        self.gave_up.is_empty() && self.finished.iter().all(|(_, r)| *r == ExitReason::Code(0))
    }
}

/// Stop request level, ordered: a later request only ever raises it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Stop {
    Run,
    Graceful,
    Kill,
}

/// Asks a running [`Supervisor`] to stop; cheap to clone.
#[derive(Clone, Debug)]
pub struct StopHandle(Arc<watch::Sender<Stop>>);

impl StopHandle {
    /// Stop every child: SIGINT, SIGKILL after the grace period.
    pub fn stop(&self) {
        self.raise(Stop::Graceful);
    }

    /// Stop every child now with SIGKILL (a second Ctrl-C).
    pub fn kill(&self) {
        self.raise(Stop::Kill);
    }

    /// Whether a stop was requested.
    pub fn is_stopping(&self) -> bool {
        *self.0.borrow() != Stop::Run
    }

    fn raise(&self, to: Stop) {
        self.0.send_if_modified(|s| {
            let raise = to > *s;
            if raise {
                *s = to;
            }
            raise
        });
    }
}

/// Supervises a set of children until it is stopped or gives up.
///
/// ```no_run
/// use agent_driver_launcher::supervisor::{ChildSpec, Supervisor, SupervisorConfig};
/// # async fn demo() {
/// let children = vec![ChildSpec::new("sleeper", "sleep", vec!["1000".into()])];
/// let supervisor = Supervisor::new(children, SupervisorConfig::default());
/// let stop = supervisor.stop_handle();
/// tokio::spawn(agent_driver_launcher::supervisor::stop_on_signals(stop).unwrap());
/// let outcome = supervisor.run().await; // returns after SIGINT / SIGTERM
/// assert!(outcome.gave_up.is_empty());
/// # }
/// ```
pub struct Supervisor {
    children: Vec<ChildSpec>,
    config: Arc<SupervisorConfig>,
    stop: StopHandle,
    events: Option<mpsc::UnboundedSender<Event>>,
}

impl Supervisor {
    /// A supervisor for these children (started in this order).
    pub fn new(children: Vec<ChildSpec>, config: SupervisorConfig) -> Self {
        Supervisor {
            children,
            config: Arc::new(config),
            stop: StopHandle(Arc::new(watch::channel(Stop::Run).0)),
            events: None,
        }
    }

    /// Also send every event to this channel (tests, a demo's own display).
    pub fn with_events(mut self, events: mpsc::UnboundedSender<Event>) -> Self {
        self.events = Some(events);
        self
    }

    /// A handle that stops this supervisor.
    pub fn stop_handle(&self) -> StopHandle {
        self.stop.clone()
    }

    /// Starts every child and supervises them; returns once all of them are stopped:
    /// after a stop request, after giving up on one (when so configured), after a
    /// `StopAll` child finished, or when no child is left running.
    pub async fn run(self) -> Outcome {
        let reporter = Reporter(self.events);
        let mut tasks = JoinSet::new();
        for (i, spec) in self.children.into_iter().enumerate() {
            let first_start = self.config.start_interval.saturating_mul(i as u32);
            tasks.spawn(supervise(
                spec,
                first_start,
                self.config.clone(),
                self.stop.0.subscribe(),
                reporter.clone(),
            ));
        }
        let mut outcome = Outcome::default();
        while let Some(joined) = tasks.join_next().await {
            match joined {
                Ok(End::Stopped) => {}
                Ok(End::GaveUp(name)) => {
                    outcome.gave_up.push(name);
                    if self.config.stop_all_on_give_up {
                        self.stop.stop();
                    }
                }
                Ok(End::Finished(name, reason, action)) => {
                    outcome.finished.push((name, reason));
                    if action == ExitAction::StopAll {
                        self.stop.stop();
                    }
                }
                Err(e) => {
                    // a panic in a supervising task is a bug; stop the rest rather than
                    // leave a child unsupervised
                    tracing::error!(target: "launch", "supervisor task failed: {e}");
                    self.stop.stop();
                }
            }
        }
        outcome
    }
}

/// Installs SIGINT / SIGTERM handlers now and returns a future that stops `handle` on
/// the first such signal and kills at once on a second. Installing before the children
/// start means no early Ctrl-C is lost (it would otherwise end the supervisor itself).
/// Needs a Tokio runtime with the signal driver (`enable_all`).
pub fn stop_on_signals(
    handle: StopHandle,
) -> std::io::Result<impl std::future::Future<Output = ()> + Send + 'static> {
    use tokio::signal::unix::{signal, SignalKind};
    let mut int = signal(SignalKind::interrupt())?;
    let mut term = signal(SignalKind::terminate())?;
    Ok(async move {
        for first in [true, false] {
            tokio::select! {
                _ = int.recv() => {}
                _ = term.recv() => {}
            }
            if first {
                tracing::info!(target: "launch", "signal received: stopping all nodes (again to kill them at once)");
                handle.stop();
            } else {
                tracing::warn!(target: "launch", "second signal: killing all nodes");
                handle.kill();
            }
        }
    })
}

#[derive(Clone)]
struct Reporter(Option<mpsc::UnboundedSender<Event>>);

impl Reporter {
    fn report(&self, event: Event) {
        match &event {
            Event::Died { .. } | Event::GaveUp { .. } | Event::SpawnFailed { .. } => {
                tracing::error!(target: "launch", "{event}")
            }
            Event::Killed { .. } | Event::Restarting { .. } => {
                tracing::warn!(target: "launch", "{event}")
            }
            _ => tracing::info!(target: "launch", "{event}"),
        }
        if let Some(tx) = &self.0 {
            // a dropped receiver only means nobody listens any more
            let _ = tx.send(event);
        }
    }
}

enum End {
    Stopped,
    GaveUp(String),
    Finished(String, ExitReason, ExitAction),
}

/// Resolves once the stop level reaches at least `level`.
async fn stopped(stop: &mut watch::Receiver<Stop>, level: Stop) {
    // an error means the sender is gone, i.e. the supervisor itself: treat as a kill
    let _ = stop.wait_for(|s| *s >= level).await;
}

fn signal_group(pid: u32, sig: i32) {
    // The child leads its own process group (pgid = pid), so this reaches everything it
    // started too. ESRCH (already gone) is the expected answer during clean-up.
    if let Ok(pid) = i32::try_from(pid) {
        // SAFETY: kill(2) has no memory-safety preconditions.
        unsafe {
            libc::kill(-pid, sig);
        }
    }
}

fn spawn(spec: &ChildSpec, piped: bool) -> std::io::Result<Child> {
    let mut cmd = Command::new(&spec.program);
    cmd.args(&spec.args)
        .envs(spec.env.iter().map(|(k, v)| (k, v)))
        .stdin(Stdio::null())
        .stdout(if piped { Stdio::piped() } else { Stdio::null() })
        .stderr(Stdio::piped())
        .process_group(0)
        .kill_on_drop(true);
    if let Some(dir) = &spec.cwd {
        cmd.current_dir(dir);
    }
    #[cfg(target_os = "linux")]
    // SAFETY: prctl is async-signal-safe and touches no memory of the parent.
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    cmd.spawn()
}

type Tail = Arc<Mutex<VecDeque<String>>>;

/// Reads a child's lines: forwards them with a `[name]` prefix and keeps the last ones.
async fn pump(
    reader: impl AsyncRead + Unpin,
    name: String,
    to_stderr: bool,
    forward: bool,
    tail: Option<(Tail, usize)>,
) {
    let mut lines = BufReader::new(reader).lines();
    while let Ok(Some(line)) = lines.next_line().await {
        if forward {
            if to_stderr {
                eprintln!("[{name}] {line}");
            } else {
                println!("[{name}] {line}");
            }
        }
        if let Some((tail, keep)) = &tail {
            let mut tail = tail.lock_or_recover();
            if tail.len() == *keep {
                tail.pop_front();
            }
            if *keep > 0 {
                tail.push_back(strip_ansi(&line));
            }
        }
    }
}

/// `line` without ANSI escape sequences (nodes colour their logs even into a pipe),
/// so a death report reads cleanly wherever it goes.
fn strip_ansi(line: &str) -> String {
    let mut out = String::with_capacity(line.len());
    let mut chars = line.chars();
    while let Some(c) = chars.next() {
        if c != '\u{1b}' {
            out.push(c);
            continue;
        }
        if chars.next() == Some('[') {
            // CSI: parameters and intermediates up to a final byte in '@'..='~'
            for c in chars.by_ref() {
                if ('@'..='~').contains(&c) {
                    break;
                }
            }
        }
    }
    out
}

/// Waits for the child after SIGINT; SIGKILL after the grace period or on a kill request.
async fn shut_down(
    child: &mut Child,
    name: &str,
    pid: u32,
    config: &SupervisorConfig,
    stop: &mut watch::Receiver<Stop>,
    reporter: &Reporter,
) -> ExitReason {
    let already_killing = *stop.borrow() >= Stop::Kill;
    if !already_killing {
        reporter.report(Event::Stopping {
            name: name.to_string(),
            pid,
        });
        signal_group(pid, libc::SIGINT);
        tokio::select! {
            status = child.wait() => {
                signal_group(pid, libc::SIGKILL); // leftovers of its group
                return status.map(ExitReason::from_status).unwrap_or(ExitReason::Code(-1));
            }
            _ = tokio::time::sleep(config.grace) => {}
            _ = stopped(stop, Stop::Kill) => {}
        }
    }
    reporter.report(Event::Killed {
        name: name.to_string(),
        pid,
    });
    signal_group(pid, libc::SIGKILL);
    child
        .wait()
        .await
        .map(ExitReason::from_status)
        .unwrap_or(ExitReason::Code(-1))
}

/// One child's life: start, watch, restart, until stopped or given up.
async fn supervise(
    spec: ChildSpec,
    first_start: Duration,
    config: Arc<SupervisorConfig>,
    mut stop: watch::Receiver<Stop>,
    reporter: Reporter,
) -> End {
    if !first_start.is_zero() {
        tokio::select! {
            _ = tokio::time::sleep(first_start) => {}
            _ = stopped(&mut stop, Stop::Graceful) => return End::Stopped,
        }
    }
    let policy = &config.restart;
    let name = spec.name.clone();
    let mut starts = 0u32;
    let mut restarts: VecDeque<Instant> = VecDeque::new();
    let mut quick_deaths = 0u32;
    loop {
        if *stop.borrow() != Stop::Run {
            return End::Stopped;
        }
        let started_at = Instant::now();
        match spawn(&spec, config.forward_output) {
            Err(e) => {
                reporter.report(Event::SpawnFailed {
                    name: name.clone(),
                    error: format!("{}: {e}", spec.program.display()),
                });
            }
            Ok(mut child) => {
                starts += 1;
                let pid = child.id().unwrap_or(0);
                reporter.report(Event::Started {
                    name: name.clone(),
                    pid,
                    start: starts,
                });
                let tail: Tail = Arc::new(Mutex::new(VecDeque::new()));
                let err_pump = child.stderr.take().map(|r| {
                    tokio::spawn(pump(
                        r,
                        name.clone(),
                        true,
                        config.forward_output,
                        Some((tail.clone(), config.stderr_tail_lines)),
                    ))
                });
                if let Some(r) = child.stdout.take() {
                    tokio::spawn(pump(r, name.clone(), false, config.forward_output, None));
                }
                tokio::select! {
                    status = child.wait() => {
                        let reason = status.map(ExitReason::from_status).unwrap_or(ExitReason::Code(-1));
                        signal_group(pid, libc::SIGKILL); // leftovers of its group
                        if let Some(p) = err_pump {
                            // the last lines may still be in the pipe; a grandchild holding
                            // it open must not stall the report
                            let _ = tokio::time::timeout(Duration::from_secs(1), p).await;
                        }
                        let stderr_tail = tail.lock_or_recover().iter().cloned().collect();
                        if spec.on_exit == ExitAction::Restart {
                            reporter.report(Event::Died {
                                name: name.clone(),
                                pid,
                                reason,
                                ran_for: started_at.elapsed(),
                                stderr_tail,
                            });
                        } else {
                            reporter.report(Event::Finished { name: name.clone(), reason });
                            return End::Finished(name, reason, spec.on_exit);
                        }
                    }
                    _ = stopped(&mut stop, Stop::Graceful) => {
                        let reason = shut_down(&mut child, &name, pid, &config, &mut stop, &reporter).await;
                        reporter.report(Event::Stopped { name: name.clone(), reason });
                        return End::Stopped;
                    }
                }
            }
        }
        // a program that could not be started counts as a quick death, so a missing
        // binary ends in a give-up after the same bounded retries
        let now = Instant::now();
        while restarts
            .front()
            .is_some_and(|t| now.duration_since(*t) > policy.window)
        {
            restarts.pop_front();
        }
        if restarts.len() as u32 >= policy.max_restarts {
            reporter.report(Event::GaveUp {
                name: name.clone(),
                restarts: restarts.len() as u32,
                window: policy.window,
            });
            return End::GaveUp(name);
        }
        quick_deaths = if started_at.elapsed() >= policy.window {
            1
        } else {
            quick_deaths + 1
        };
        restarts.push_back(now);
        let delay = policy.backoff(quick_deaths);
        reporter.report(Event::Restarting {
            name: name.clone(),
            delay,
            restart: restarts.len() as u32,
            max: policy.max_restarts,
            window: policy.window,
        });
        tokio::select! {
            _ = tokio::time::sleep(delay) => {}
            _ = stopped(&mut stop, Stop::Graceful) => return End::Stopped,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_and_is_capped() {
        let p = RestartPolicy {
            max_restarts: 5,
            window: Duration::from_secs(60),
            backoff_initial: Duration::from_millis(250),
            backoff_max: Duration::from_secs(1),
        };
        let got: Vec<u128> = (1..=5).map(|n| p.backoff(n).as_millis()).collect();
        assert_eq!(got, vec![250, 500, 1000, 1000, 1000]);
        assert_eq!(p.backoff(100), Duration::from_secs(1));
    }

    #[test]
    fn exit_reasons_read_like_a_person_would_say_them() {
        assert_eq!(ExitReason::Code(3).to_string(), "exit code 3");
        assert_eq!(ExitReason::Signal(9).to_string(), "signal 9 (SIGKILL)");
        assert_eq!(ExitReason::Signal(11).to_string(), "signal 11 (SIGSEGV)");
    }

    #[test]
    fn death_report_quotes_the_stderr_tail() {
        let e = Event::Died {
            name: "map_adapter".into(),
            pid: 42,
            reason: ExitReason::Code(1),
            ran_for: Duration::from_millis(1500),
            stderr_tail: vec!["error: bad parameter".into(), "bye".into()],
        };
        assert_eq!(
            e.to_string(),
            "map_adapter (pid 42) died after 1.5 s: exit code 1; its last stderr lines:\n  | error: bad parameter\n  | bye"
        );
    }

    #[test]
    fn ansi_colours_are_stripped_from_the_tail() {
        assert_eq!(
            strip_ansi("\u{1b}[2m12:00\u{1b}[0m \u{1b}[33m WARN\u{1b}[0m bad value"),
            "12:00  WARN bad value"
        );
        assert_eq!(strip_ansi("plain"), "plain");
    }

    #[test]
    fn command_lines_are_quoted_only_where_needed() {
        let spec = ChildSpec::new(
            "n",
            "/bin/planner",
            vec!["--ros-args".into(), "-p".into(), "text:=a b".into()],
        );
        assert_eq!(
            spec.command_line(),
            "/bin/planner --ros-args -p 'text:=a b'"
        );
    }
}
