//! What `agent_driver demo` and `agent_driver closed-loop` share: the planner's reasoner
//! options and the `-p` rules made of them, the experience store, the node graph started
//! through `agent_driver launch`, supervised child processes and the progress bar.

use agent_driver_interfaces::sync::LockExt;
use std::io::{BufRead, BufReader, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};

// The planner's reasoner, its endpoint and the graph's executables and params
// (a plain comment: a doc comment here would become the subcommand's about text).
#[derive(clap::Args, Debug, Clone)]
pub struct GraphArgs {
    /// The planner's reasoner: `embedded` (offline, deterministic) or `openai` (any
    /// OpenAI-compatible endpoint; key from the environment variable the planner's
    /// params name, never from the command line).
    #[arg(long, default_value = "embedded", value_parser = ["embedded", "openai"])]
    pub reasoner: String,
    /// Base URL of the OpenAI-compatible endpoint (with `--reasoner openai`).
    #[arg(long, value_name = "URL")]
    pub llm_base_url: Option<String>,
    /// Model name at that endpoint (with `--reasoner openai`).
    #[arg(long)]
    pub llm_model: Option<String>,
    /// Name of the environment variable holding the endpoint's API key (the key itself
    /// is never an argument, a parameter, a log line or a bag entry).
    #[arg(long, value_name = "VAR")]
    pub llm_api_key_env: Option<String>,
    /// Extra parameter rules for the nodes, `[NODE:]NAME:=VALUE` (repeatable).
    #[arg(short = 'p', long = "param", value_name = "RULE")]
    pub params: Vec<String>,
    /// Directory of the node executables [default: beside this program].
    #[arg(long, value_name = "DIR")]
    pub bin_dir: Option<PathBuf>,
    /// Directory of the params files [default: ./params].
    #[arg(long, value_name = "DIR", default_value = "params")]
    pub params_dir: PathBuf,
    /// How long the planner waits for the rest of a keyframe after its first part (ms).
    /// Lockstep replay (and the closed-loop bridge, which waits for each plan) sends
    /// nothing new meanwhile, so a long wait costs nothing and keeps a loaded machine
    /// from planning on half a keyframe.
    #[arg(long, default_value_t = 5000)]
    pub keyframe_wait_ms: u64,
    /// Timeout of one CallTool / QueryMemory call of the planner (ms); the tool and
    /// memory stage deadlines get 4x and 2x that. Generous for the same reason: on a
    /// loaded machine a slow answer must not turn into a fallback plan.
    #[arg(long, default_value_t = 5000)]
    pub service_timeout_ms: u64,
}

impl GraphArgs {
    /// Fails for option combinations that cannot work.
    pub fn check(&self) -> Result<()> {
        if self.reasoner == "openai" && self.llm_base_url.is_none() {
            bail!("--reasoner openai needs --llm-base-url (and usually --llm-model)");
        }
        Ok(())
    }

    /// `--bin-dir`, or the directory of this program.
    pub fn bin_dir(&self) -> Result<PathBuf> {
        match &self.bin_dir {
            Some(d) => Ok(d.clone()),
            None => std::env::current_exe()
                .context("locating this program")?
                .parent()
                .map(Path::to_path_buf)
                .context("this program has no directory"),
        }
    }

    /// The `-p` rules given to the graph for the planner: the reasoner, the generous
    /// waits and timeouts and the endpoint, then `extra`, then the user's own rules (so
    /// the user's win).
    pub fn planner_rules(&self, extra: &[String]) -> Vec<String> {
        let mut rules = vec![
            format!("planner:reasoner:={}", self.reasoner),
            format!("planner:sync.wait_ms:={}", self.keyframe_wait_ms),
            format!(
                "planner:services.call_timeout_ms:={}",
                self.service_timeout_ms
            ),
            format!(
                "planner:services.memory_timeout_ms:={}",
                self.service_timeout_ms
            ),
            format!(
                "planner:deadlines.tools_ms:={}",
                4 * self.service_timeout_ms
            ),
            format!(
                "planner:deadlines.memory_ms:={}",
                2 * self.service_timeout_ms
            ),
        ];
        if let Some(url) = &self.llm_base_url {
            rules.push(format!("planner:llm.base_url:={url}"));
        }
        if let Some(model) = &self.llm_model {
            rules.push(format!("planner:llm.model:={model}"));
        }
        if let Some(var) = &self.llm_api_key_env {
            rules.push(format!("planner:llm.api_key_env:={var}"));
        }
        rules.extend(extra.iter().cloned());
        rules.extend(self.params.iter().cloned());
        rules
    }

    /// Starts the graph (`<this program> launch`) on `domain`, logging to `log`: the
    /// `leading` rules first, then [`GraphArgs::planner_rules`] with `extra`.
    pub fn launch(
        &self,
        who: &'static str,
        bin_dir: &Path,
        domain: u16,
        leading: &[String],
        extra: &[String],
        log: &Path,
    ) -> Result<Managed> {
        let me = std::env::current_exe().context("locating this program")?;
        let mut launch = Command::new(&me);
        launch
            .arg("launch")
            .arg("--bin-dir")
            .arg(bin_dir)
            .arg("--params-dir")
            .arg(&self.params_dir)
            .arg("--domain-id")
            .arg(domain.to_string());
        for rule in leading.iter().cloned().chain(self.planner_rules(extra)) {
            launch.arg("-p").arg(rule);
        }
        Managed::spawn(who, "graph", launch, log)
    }
}

/// Removes `dir` when it exists and creates it anew (empty).
pub fn fresh_dir(dir: &Path) -> Result<()> {
    if dir.exists() {
        std::fs::remove_dir_all(dir).with_context(|| format!("clearing {}", dir.display()))?;
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))
}

/// Runs `f` on every item in a thread of its own; the results in the items' order (a
/// panicked thread's as an error).
pub fn in_parallel<T: Sync, R: Send>(
    items: &[T],
    f: impl Fn(&T) -> Result<R> + Sync,
) -> Vec<Result<R>> {
    std::thread::scope(|scope| {
        let handles: Vec<_> = items
            .iter()
            .map(|item| {
                let f = &f;
                scope.spawn(move || f(item))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("worker thread panicked")))
            })
            .collect()
    })
}

/// Fails unless every one of `names` is a file in `bin_dir`.
pub fn check_executables(bin_dir: &Path, names: &[&str]) -> Result<()> {
    for exe in names {
        if !bin_dir.join(exe).is_file() {
            bail!(
                "no {exe} in {} (build the workspace's binaries, or give --bin-dir)",
                bin_dir.display()
            );
        }
    }
    Ok(())
}

// The experience store the graph's memory service serves (a plain comment, see above).
#[derive(clap::Args, Debug, Clone)]
pub struct MemoryArgs {
    /// The experience store the memory service serves; built from `--train-bags` when
    /// it does not exist yet.
    #[arg(
        long,
        default_value = "target/memory/experience.sqlite",
        value_name = "FILE"
    )]
    pub memory_store: PathBuf,
    /// Training bags the experience store is built from.
    #[arg(long, default_value = "bags/train", value_name = "BAG")]
    pub train_bags: Vec<PathBuf>,
}

impl MemoryArgs {
    /// Builds the store when it is missing; returns its absolute path.
    pub fn ensure(&self, who: &str) -> Result<PathBuf> {
        if !self.memory_store.exists() {
            eprintln!(
                "{who}: building the experience memory {} from {}",
                self.memory_store.display(),
                self.train_bags
                    .iter()
                    .map(|b| b.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            crate::memory_build::run(&crate::memory_build::MemoryBuildArgs {
                bags: self.train_bags.clone(),
                out: self.memory_store.clone(),
                overwrite: false,
                jsonl: None,
            })?;
        }
        Ok(std::path::absolute(&self.memory_store)?)
    }
}

/// A child process that is asked to stop with SIGINT, then killed.
pub struct Managed {
    /// The subcommand, for messages (`demo`).
    who: &'static str,
    name: String,
    child: Child,
}

impl Managed {
    /// Starts `cmd` with stdout and stderr into the file `log`.
    pub fn spawn(who: &'static str, name: &str, mut cmd: Command, log: &Path) -> Result<Managed> {
        let file =
            std::fs::File::create(log).with_context(|| format!("creating {}", log.display()))?;
        cmd.stdout(file.try_clone()?)
            .stderr(file)
            .stdin(Stdio::null());
        let child = cmd
            .spawn()
            .with_context(|| format!("starting {name} ({cmd:?})"))?;
        Ok(Managed {
            who,
            name: name.to_string(),
            child,
        })
    }

    /// The exit status when the process has already ended.
    pub fn exited(&mut self) -> Option<ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// SIGINT, wait up to `grace`, then SIGKILL; returns whether it exited by itself.
    pub fn stop(&mut self, grace: Duration) -> bool {
        if let Ok(Some(_)) = self.child.try_wait() {
            return true;
        }
        // SAFETY: kill(2) on our own child's pid has no memory effects.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, libc::SIGINT);
        }
        let deadline = Instant::now() + grace;
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return true;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        eprintln!(
            "{}: {} did not stop within {grace:?}; killing it",
            self.who, self.name
        );
        let _ = self.child.kill();
        let _ = self.child.wait();
        false
    }
}

impl Drop for Managed {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Runs `cmd` to its end with its stdout and stderr into the file `log`, handing each
/// stdout line to `on_line` as it comes; returns its exit status.
pub fn run_logged(
    name: &str,
    mut cmd: Command,
    log: &Path,
    mut on_line: impl FnMut(&str),
) -> Result<ExitStatus> {
    cmd.stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .stdin(Stdio::null());
    let mut child = cmd.spawn().with_context(|| format!("starting {name}"))?;
    let log = Arc::new(Mutex::new(
        std::fs::File::create(log).with_context(|| format!("creating {}", log.display()))?,
    ));
    let stderr = child.stderr.take().context("child stderr")?;
    let err_log = log.clone();
    let err_thread = std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = writeln!(err_log.lock_or_recover(), "{line}");
        }
    });
    let stdout = child.stdout.take().context("child stdout")?;
    for line in BufReader::new(stdout).lines().map_while(Result::ok) {
        let _ = writeln!(log.lock_or_recover(), "{line}");
        on_line(&line);
    }
    let status = child
        .wait()
        .with_context(|| format!("waiting for {name}"))?;
    let _ = err_thread.join();
    Ok(status)
}

/// A progress bar on stderr shared by the workers.
#[derive(Clone)]
pub struct Progress {
    done: Arc<AtomicUsize>,
    total: usize,
    /// What is counted (`keyframes`).
    unit: &'static str,
    /// When the first item was done (the rate leaves out the graph's start-up).
    first: Arc<Mutex<Option<Instant>>>,
    tty: bool,
    last_print: Arc<Mutex<Instant>>,
}

impl Progress {
    pub fn new(total: usize, unit: &'static str) -> Progress {
        Progress {
            done: Arc::new(AtomicUsize::new(0)),
            total,
            unit,
            first: Arc::new(Mutex::new(None)),
            tty: std::io::stderr().is_terminal(),
            last_print: Arc::new(Mutex::new(Instant::now() - Duration::from_secs(10))),
        }
    }

    pub fn advance(&self, n: usize) {
        if n == 0 {
            return;
        }
        let done = (self.done.fetch_add(n, Ordering::SeqCst) + n).min(self.total);
        self.first
            .lock_or_recover()
            .get_or_insert_with(Instant::now);
        let mut last = self.last_print.lock_or_recover();
        // a terminal gets a live bar; a log gets a line every few seconds
        let every = if self.tty {
            Duration::from_millis(100)
        } else {
            Duration::from_secs(5)
        };
        if last.elapsed() < every && done < self.total {
            return;
        }
        *last = Instant::now();
        self.print(done);
    }

    fn print(&self, done: usize) {
        let width = 30;
        let filled = (done * width).checked_div(self.total).unwrap_or(width);
        let bar: String = "#".repeat(filled) + &"-".repeat(width - filled);
        let since = *self.first.lock_or_recover();
        let rate = since.map_or(0.0, |t| {
            done.saturating_sub(1) as f64 / t.elapsed().as_secs_f64().max(1e-9)
        });
        let end = if self.tty { "\r" } else { "\n" };
        eprint!(
            "[{bar}] {done}/{} {}, {rate:.1}/s{end}",
            self.total, self.unit
        );
    }

    pub fn finish(&self) {
        self.print(self.done.load(Ordering::SeqCst).min(self.total));
        if self.tty {
            eprintln!();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extra_rules_come_before_the_users_own() {
        let args = GraphArgs {
            reasoner: "embedded".into(),
            llm_base_url: None,
            llm_model: None,
            llm_api_key_env: Some("KEY".into()),
            params: vec!["planner:stages.experience:=true".into()],
            bin_dir: None,
            params_dir: "params".into(),
            keyframe_wait_ms: 5000,
            service_timeout_ms: 5000,
        };
        let rules = args.planner_rules(&["planner:stages.experience:=false".into()]);
        assert_eq!(
            &rules[6..],
            [
                "planner:llm.api_key_env:=KEY",
                "planner:stages.experience:=false",
                "planner:stages.experience:=true"
            ]
        );
    }

    #[test]
    fn in_parallel_keeps_the_order_and_reports_panics() {
        let r = in_parallel(&[1, 2, 3], |&i| {
            if i == 2 {
                panic!("two");
            }
            Ok(i * 10)
        });
        assert_eq!(r[0].as_ref().unwrap(), &10);
        assert!(r[1].as_ref().unwrap_err().to_string().contains("panicked"));
        assert_eq!(r[2].as_ref().unwrap(), &30);
    }

    #[test]
    fn run_logged_hands_over_stdout_and_logs_both_streams() {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("x.log");
        let mut cmd = Command::new("sh");
        cmd.args(["-c", "echo one; echo two >&2; echo three; exit 3"]);
        let mut lines = Vec::new();
        let status = run_logged("sh", cmd, &log, |l| lines.push(l.to_string())).unwrap();
        assert_eq!(status.code(), Some(3));
        assert_eq!(lines, ["one", "three"]);
        let text = std::fs::read_to_string(&log).unwrap();
        for l in ["one", "two", "three"] {
            assert!(text.lines().any(|x| x == l), "{text}");
        }
    }
}
