//! `tracing` set-up that honours `--log-level`, `--disable-stdout-logs`,
//! `--disable-external-lib-logs` and `--disable-rosout-logs`, and forwards log events
//! to `/rosout` once a node is running.
//!
//! ros2-client and RustDDS log through the `log` crate; those records are bridged
//! into `tracing` and kept at `warn` unless asked otherwise, since they are chatty at
//! `info`.

use agent_driver_interfaces::sync::LockExt;
use std::fmt::Write as _;
use std::sync::{Mutex, OnceLock};

use tracing::{field::Field, Event, Level, Subscriber};
use tracing_subscriber::{
    layer::{Context, SubscriberExt},
    util::SubscriberInitExt,
    EnvFilter, Layer,
};

use crate::args::RosArgs;

/// Targets that belong to the DDS stack, not to our nodes.
const EXTERNAL_TARGETS: [&str; 2] = ["rustdds", "ros2_client"];

/// The filter directives for `args` on top of `rust_log` (the `RUST_LOG` value).
pub fn filter_directives(args: &RosArgs, rust_log: Option<&str>) -> String {
    let mut d: Vec<String> = Vec::new();
    let base = args
        .log_level
        .and_then(|l| l.directive())
        .unwrap_or("info")
        .to_owned();
    match rust_log.map(str::trim).filter(|s| !s.is_empty()) {
        // `--log-level` is explicit, so it wins over the environment's default level.
        Some(env) => {
            d.push(env.to_owned());
            if args.log_level.is_some() {
                d.push(base);
            }
        }
        None => {
            d.push(base);
            if args.external_lib_logs {
                // RustDDS warns about routine things (datagram sizes, late discovery).
                d.push("rustdds=error".into());
                d.push("ros2_client=warn".into());
                // Warns on every request from a ros2-client (Enhanced mapping) client.
                d.push("ros2_client::service::wrappers=error".into());
            }
        }
    }
    if !args.external_lib_logs {
        for t in EXTERNAL_TARGETS {
            d.push(format!("{t}=off"));
        }
    }
    for (name, level) in &args.logger_levels {
        if let Some(l) = level.directive() {
            // ROS logger names are dotted (`car.planner`); tracing targets use `::`.
            let target = name.replace('.', "::");
            if target
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == ':')
            {
                d.push(format!("{target}={l}"));
            }
        }
    }
    d.join(",")
}

/// Installs the global subscriber for a node process. Returns `false` (and changes
/// nothing) if a subscriber was installed already, e.g. by an earlier call.
pub fn try_init(args: &RosArgs) -> bool {
    let rust_log = std::env::var("RUST_LOG").ok();
    let directives = filter_directives(args, rust_log.as_deref());
    let filter = EnvFilter::try_new(&directives).unwrap_or_else(|e| {
        eprintln!("ignoring bad RUST_LOG ({e}); using info");
        EnvFilter::new(filter_directives(args, None))
    });
    let fmt = args.stdout_logs.then(|| {
        tracing_subscriber::fmt::layer()
            .with_writer(std::io::stderr)
            .with_target(true)
    });
    let rosout = args.rosout_logs.then_some(RosoutLayer);
    tracing_subscriber::registry()
        .with(filter)
        .with(fmt)
        .with(rosout)
        .try_init()
        .is_ok()
}

/// One log event on its way to `/rosout`.
#[derive(Clone, Debug)]
pub(crate) struct LogRecord {
    pub level: u8,
    pub msg: String,
    pub file: String,
    pub function: String,
    pub line: u32,
}

type Sink = tokio::sync::mpsc::Sender<LogRecord>;

fn sink() -> &'static Mutex<Option<Sink>> {
    static SINK: OnceLock<Mutex<Option<Sink>>> = OnceLock::new();
    SINK.get_or_init(|| Mutex::new(None))
}

/// Registers where `/rosout` records go (the first node of the process wins).
/// Returns whether this call registered it.
pub(crate) fn set_rosout_sink(tx: Sink) -> bool {
    let mut s = sink().lock_or_recover();
    match &*s {
        Some(old) if !old.is_closed() => false,
        _ => {
            *s = Some(tx);
            true
        }
    }
}

/// Forwards our own events (not the DDS stack's) to the `/rosout` sink, if any.
struct RosoutLayer;

fn ros_level(level: &Level) -> u8 {
    match *level {
        Level::ERROR => 40,
        Level::WARN => 30,
        Level::INFO => 20,
        _ => 10,
    }
}

struct MessageVisitor(String);

impl tracing::field::Visit for MessageVisitor {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.0, "{value:?}");
        } else {
            let sep = if self.0.is_empty() { "" } else { " " };
            let _ = write!(self.0, "{sep}{}={value:?}", field.name());
        }
    }

    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.0.push_str(value);
        } else {
            let sep = if self.0.is_empty() { "" } else { " " };
            let _ = write!(self.0, "{sep}{}={value}", field.name());
        }
    }
}

impl<S: Subscriber> Layer<S> for RosoutLayer {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        let meta = event.metadata();
        let target = meta.target();
        // Publishing to /rosout logs inside the DDS stack; forwarding those would loop.
        if EXTERNAL_TARGETS.iter().any(|t| target.starts_with(t)) {
            return;
        }
        let guard = sink().lock_or_recover();
        let Some(tx) = guard.as_ref() else { return };
        let mut v = MessageVisitor(String::new());
        event.record(&mut v);
        // Dropped when the publisher lags: logging must never block a node.
        let _ = tx.try_send(LogRecord {
            level: ros_level(meta.level()),
            msg: v.0,
            file: meta.file().unwrap_or("").to_owned(),
            function: target.to_owned(),
            line: meta.line().unwrap_or(0),
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(v: &[&str]) -> RosArgs {
        let mut argv = vec!["x", "--ros-args"];
        argv.extend_from_slice(v);
        RosArgs::parse(argv).unwrap().0
    }

    #[test]
    fn directives_follow_the_ros_flags() {
        assert_eq!(
            filter_directives(&args(&[]), None),
            "info,rustdds=error,ros2_client=warn,ros2_client::service::wrappers=error"
        );
        assert_eq!(
            filter_directives(&args(&["--log-level", "debug"]), None),
            "debug,rustdds=error,ros2_client=warn,ros2_client::service::wrappers=error"
        );
        assert_eq!(
            filter_directives(&args(&["--log-level", "fatal"]), Some("trace")),
            "trace,error"
        );
        assert_eq!(filter_directives(&args(&[]), Some("debug")), "debug");
        assert_eq!(
            filter_directives(
                &args(&[
                    "--disable-external-lib-logs",
                    "--log-level",
                    "car.planner:=debug"
                ]),
                None
            ),
            "info,rustdds=off,ros2_client=off,car::planner=debug"
        );
        for d in [
            filter_directives(&args(&["--log-level", "planner:=warn"]), None),
            filter_directives(&args(&["--log-level", "unset"]), Some("info")),
        ] {
            assert!(EnvFilter::try_new(&d).is_ok(), "{d}");
        }
    }
}
