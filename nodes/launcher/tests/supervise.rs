//! Supervision with real child processes (`sh` scripts standing in for nodes; no DDS):
//! a killed child is reported with its signal and stderr and started again, a child
//! that keeps dying exhausts its restarts, and a real SIGINT to a launcher process stops
//! every child with no process left behind.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use agent_driver_launcher::supervisor::{
    ChildSpec, Event, ExitAction, ExitReason, RestartPolicy, Supervisor, SupervisorConfig,
};
use agent_driver_launcher::{LaunchArgs, NODES};
use tokio::sync::mpsc;

fn sh(name: &str, script: &str) -> ChildSpec {
    ChildSpec::new(name, "/bin/sh", vec!["-c".into(), script.into()])
}

fn quick_config(max_restarts: u32) -> SupervisorConfig {
    SupervisorConfig {
        restart: RestartPolicy {
            max_restarts,
            window: Duration::from_secs(30),
            backoff_initial: Duration::from_millis(50),
            backoff_max: Duration::from_millis(200),
        },
        grace: Duration::from_secs(2),
        stderr_tail_lines: 3,
        stop_all_on_give_up: true,
        forward_output: false,
        start_interval: Duration::ZERO,
    }
}

async fn next_event(
    rx: &mut mpsc::UnboundedReceiver<Event>,
    what: &str,
    pred: impl Fn(&Event) -> bool,
) -> Event {
    let found = tokio::time::timeout(Duration::from_secs(20), async {
        while let Some(e) = rx.recv().await {
            if pred(&e) {
                return Some(e);
            }
        }
        None
    })
    .await;
    match found {
        Ok(Some(e)) => e,
        _ => panic!("no event: {what}"),
    }
}

fn alive(pid: u32) -> bool {
    // a zombie still has a /proc entry, so read its state
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => !stat
            .rsplit_once(')')
            .is_some_and(|(_, rest)| rest.trim_start().starts_with('Z')),
        Err(_) => false,
    }
}

fn kill(pid: u32, sig: i32) {
    // SAFETY: kill(2) has no memory-safety preconditions.
    assert_eq!(unsafe { libc::kill(pid as i32, sig) }, 0, "kill {pid}");
}

#[tokio::test]
async fn a_killed_child_is_reported_with_its_stderr_and_restarted() {
    let (tx, mut rx) = mpsc::unbounded_channel();
    let children = vec![
        sh(
            "victim",
            "echo warming up >&2; echo about to sleep >&2; exec sleep 600",
        ),
        sh("bystander", "exec sleep 600"),
    ];
    let supervisor = Supervisor::new(children, quick_config(3)).with_events(tx);
    let stop = supervisor.stop_handle();
    let run = tokio::spawn(supervisor.run());

    let first = match next_event(
        &mut rx,
        "victim started",
        |e| matches!(e, Event::Started { name, .. } if name == "victim"),
    )
    .await
    {
        Event::Started { pid, start, .. } => {
            assert_eq!(start, 1);
            pid
        }
        _ => unreachable!(),
    };
    // let it write its stderr lines before the kill
    tokio::time::sleep(Duration::from_millis(300)).await;
    kill(first, libc::SIGKILL);

    let died = next_event(&mut rx, "victim died", |e| matches!(e, Event::Died { .. })).await;
    let Event::Died {
        ref name,
        pid,
        reason,
        ref stderr_tail,
        ..
    } = died
    else {
        unreachable!()
    };
    assert_eq!((name.as_str(), pid), ("victim", first));
    assert_eq!(reason, ExitReason::Signal(libc::SIGKILL));
    assert_eq!(
        stderr_tail,
        &vec!["warming up".to_string(), "about to sleep".to_string()]
    );
    let text = died.to_string();
    assert!(
        text.contains("victim") && text.contains("signal 9 (SIGKILL)"),
        "{text}"
    );
    assert!(text.contains("| about to sleep"), "{text}");

    let restarting = next_event(&mut rx, "restart planned", |e| {
        matches!(e, Event::Restarting { .. })
    })
    .await;
    assert!(
        matches!(restarting, Event::Restarting { ref name, restart: 1, max: 3, .. } if name == "victim"),
        "{restarting:?}"
    );
    let second = match next_event(
        &mut rx,
        "victim started again",
        |e| matches!(e, Event::Started { name, .. } if name == "victim"),
    )
    .await
    {
        Event::Started { pid, start, .. } => {
            assert_eq!(start, 2);
            pid
        }
        _ => unreachable!(),
    };
    assert_ne!(second, first);
    assert!(alive(second));

    stop.stop();
    let outcome = tokio::time::timeout(Duration::from_secs(10), run)
        .await
        .expect("supervisor stops")
        .unwrap();
    assert!(outcome.is_clean(), "{outcome:?}");
    assert!(!alive(second));
}

#[tokio::test]
async fn a_child_that_keeps_dying_exhausts_its_restarts_and_stops_the_rest() {
    let (tx, mut rx) = mpsc::unbounded_channel();
    let children = vec![
        sh("crasher", "echo \"config error: no such file\" >&2; exit 3"),
        sh("bystander", "exec sleep 600"),
    ];
    let supervisor = Supervisor::new(children, quick_config(2)).with_events(tx);
    let outcome = tokio::time::timeout(Duration::from_secs(20), supervisor.run())
        .await
        .expect("supervisor gives up and stops");
    assert_eq!(outcome.gave_up, vec!["crasher".to_string()]);
    assert!(!outcome.is_clean());

    let mut events = Vec::new();
    while let Ok(e) = rx.try_recv() {
        events.push(e);
    }
    let crasher: Vec<&Event> = events.iter().filter(|e| e.name() == "crasher").collect();
    let starts = crasher
        .iter()
        .filter(|e| matches!(e, Event::Started { .. }))
        .count();
    assert_eq!(starts, 3, "first start + 2 restarts: {crasher:#?}");
    let deaths: Vec<&&Event> = crasher
        .iter()
        .filter(|e| matches!(e, Event::Died { .. }))
        .collect();
    assert_eq!(deaths.len(), 3);
    for d in &deaths {
        let Event::Died {
            reason,
            stderr_tail,
            ..
        } = d
        else {
            unreachable!()
        };
        assert_eq!(*reason, ExitReason::Code(3));
        assert_eq!(stderr_tail, &vec!["config error: no such file".to_string()]);
    }
    // the backoff doubles between the two restarts
    let delays: Vec<Duration> = crasher
        .iter()
        .filter_map(|e| match e {
            Event::Restarting { delay, .. } => Some(*delay),
            _ => None,
        })
        .collect();
    assert_eq!(
        delays,
        vec![Duration::from_millis(50), Duration::from_millis(100)]
    );
    assert!(matches!(
        crasher.last(),
        Some(Event::GaveUp { restarts: 2, .. })
    ));
    // giving up on one stops the other (by SIGINT, or SIGKILL after the grace period on
    // a loaded machine: either way it is stopped, not left running)
    assert!(
        events.iter().any(|e| matches!(
            e,
            Event::Stopped { name, reason: ExitReason::Signal(2 | 9) } if name == "bystander"
        )),
        "{events:#?}"
    );
}

#[tokio::test]
async fn a_child_that_ignores_sigint_is_killed_after_the_grace_period() {
    let (tx, mut rx) = mpsc::unbounded_channel();
    let mut config = quick_config(3);
    config.grace = Duration::from_millis(300);
    // ignores SIGINT; its own `sleep` children die with the process group
    let stubborn = sh("stubborn", "trap '' INT; while :; do sleep 1; done");
    let mut player = sh("player", "sleep 0.5; exit 0");
    player.on_exit = ExitAction::StopAll;
    let supervisor = Supervisor::new(vec![stubborn, player], config).with_events(tx);
    let started = Instant::now();
    let outcome = tokio::time::timeout(Duration::from_secs(10), supervisor.run())
        .await
        .expect("stops after the player finished");
    assert_eq!(
        outcome.finished,
        vec![("player".to_string(), ExitReason::Code(0))]
    );
    assert!(outcome.is_clean());
    let mut events = Vec::new();
    while let Ok(e) = rx.try_recv() {
        events.push(e);
    }
    assert!(events
        .iter()
        .any(|e| matches!(e, Event::Killed { name, .. } if name == "stubborn")));
    assert!(events.iter().any(|e| matches!(e,
        Event::Stopped { name, reason: ExitReason::Signal(9) } if name == "stubborn")));
    assert!(started.elapsed() >= Duration::from_millis(800));
}

#[tokio::test]
async fn children_start_in_order_with_the_start_interval() {
    let (tx, mut rx) = mpsc::unbounded_channel();
    let mut config = quick_config(3);
    config.start_interval = Duration::from_millis(300);
    let children = vec![
        sh("first", "exec sleep 600"),
        sh("second", "exec sleep 600"),
    ];
    let supervisor = Supervisor::new(children, config).with_events(tx);
    let stop = supervisor.stop_handle();
    let run = tokio::spawn(supervisor.run());
    let started = |name: &'static str| move |e: &Event| matches!(e, Event::Started { name: n, .. } if n == name);
    next_event(&mut rx, "first started", started("first")).await;
    let t0 = Instant::now();
    next_event(&mut rx, "second started", started("second")).await;
    assert!(
        t0.elapsed() >= Duration::from_millis(250),
        "{:?}",
        t0.elapsed()
    );
    stop.stop();
    assert!(tokio::time::timeout(Duration::from_secs(10), run)
        .await
        .unwrap()
        .unwrap()
        .is_clean());
}

#[tokio::test]
async fn a_missing_program_is_reported_and_given_up_on() {
    let (tx, mut rx) = mpsc::unbounded_channel();
    let spec = ChildSpec::new("ghost", "/nonexistent/ghost_node", vec![]);
    let outcome = tokio::time::timeout(
        Duration::from_secs(10),
        Supervisor::new(vec![spec], quick_config(1))
            .with_events(tx)
            .run(),
    )
    .await
    .unwrap();
    assert_eq!(outcome.gave_up, vec!["ghost".to_string()]);
    let e = next_event(&mut rx, "spawn failed", |e| {
        matches!(e, Event::SpawnFailed { .. })
    })
    .await;
    assert!(e.to_string().contains("/nonexistent/ghost_node"), "{e}");
}

// ---- the real launcher, in its own process, stopped by a real SIGINT ----

const HELPER_ENV: &str = "AGENT_DRIVER_LAUNCHER_TEST_HELPER";

/// Not a test by itself: the body of the launcher process that the SIGINT test starts
/// (this test binary re-executed with `HELPER_ENV` set).
#[test]
fn launcher_process_helper() {
    let Some(dir) = std::env::var_os(HELPER_ENV) else {
        return;
    };
    let dir = PathBuf::from(dir);
    let args = LaunchArgs {
        bin_dir: Some(dir.join("bin")),
        params_dir: Some(dir.join("params")),
        skip: vec!["planner".into()],
        params: vec!["greeting:=hi".into()],
        domain_id: Some(42),
        backoff_initial: 0.1,
        grace: 2.0,
        ..LaunchArgs::default()
    };
    let code = agent_driver_launcher::run(&args).expect("launch runs");
    std::process::exit(if code == std::process::ExitCode::SUCCESS {
        0
    } else {
        1
    });
}

/// A fake node: records its pid and arguments, says hello on stderr, runs until a signal.
fn fake_install(dir: &Path) {
    std::fs::create_dir_all(dir.join("bin")).unwrap();
    std::fs::create_dir_all(dir.join("params")).unwrap();
    std::fs::create_dir_all(dir.join("run")).unwrap();
    for node in NODES {
        let script = format!(
            "#!/bin/sh\n\
             echo $$ >> '{run}/{node}.pids'\n\
             echo \"$ROS_DOMAIN_ID $*\" > '{run}/{node}.args'\n\
             echo \"{node} up\" >&2\n\
             exec sleep 600\n",
            run = dir.join("run").display()
        );
        let exe = dir.join("bin").join(node);
        std::fs::write(&exe, script).unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&exe, std::fs::Permissions::from_mode(0o755)).unwrap();
        std::fs::write(dir.join("params").join(format!("{node}.yaml")), "{}\n").unwrap();
    }
}

fn pids(dir: &Path, node: &str) -> Vec<u32> {
    std::fs::read_to_string(dir.join("run").join(format!("{node}.pids")))
        .unwrap_or_default()
        .lines()
        .filter_map(|l| l.trim().parse().ok())
        .collect()
}

fn wait_until(what: &str, mut cond: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(20);
    while !cond() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn sigint_to_the_launcher_stops_every_node_and_leaves_no_process() {
    let dir = tempfile::tempdir().unwrap();
    fake_install(dir.path());
    let log = dir.path().join("launcher.log");
    let mut launcher = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "launcher_process_helper", "--nocapture"])
        .env(HELPER_ENV, dir.path())
        .env("RUST_LOG", "info")
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(dir.path().join("launcher.out")).unwrap())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let launched: Vec<&str> = NODES.iter().copied().filter(|n| *n != "planner").collect();
    wait_until("six fake nodes", || {
        launched.iter().all(|n| pids(dir.path(), n).len() == 1)
    });
    assert!(pids(dir.path(), "planner").is_empty(), "--skip planner");

    // the arguments are those ros2 launch would give, plus the passthrough
    let args = std::fs::read_to_string(dir.path().join("run/tool_server.args")).unwrap();
    let params_file = dir.path().join("params/tool_server.yaml");
    assert_eq!(
        args.trim(),
        format!(
            "42 --ros-args --params-file {} -p greeting:=hi",
            params_file.display()
        )
    );

    // kill one node: it is reported with its signal and stderr, and started again
    let victim = pids(dir.path(), "map_adapter")[0];
    kill(victim, libc::SIGKILL);
    wait_until("map_adapter restarted", || {
        pids(dir.path(), "map_adapter").len() == 2
    });
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(
        text.contains(&format!("map_adapter (pid {victim}) died after"))
            && text.contains("signal 9 (SIGKILL)")
            && text.contains("| map_adapter up"),
        "{text}"
    );
    assert!(text.contains("restarting map_adapter"), "{text}");

    let all: Vec<u32> = launched
        .iter()
        .flat_map(|n| pids(dir.path(), n))
        .filter(|p| *p != victim)
        .collect();
    assert_eq!(all.len(), 6);
    assert!(all.iter().all(|p| alive(*p)));

    kill(launcher.id(), libc::SIGINT);
    let deadline = Instant::now() + Duration::from_secs(15);
    let status = loop {
        if let Some(s) = launcher.try_wait().unwrap() {
            break s;
        }
        if Instant::now() > deadline {
            let _ = launcher.kill();
            panic!("launcher did not exit after SIGINT");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let text = std::fs::read_to_string(&log).unwrap();
    assert_eq!(status.code(), Some(0), "{text}");
    for p in &all {
        assert!(!alive(*p), "pid {p} outlived the launcher\n{text}");
    }
    for n in &launched {
        assert!(
            text.contains(&format!("{n} stopped (signal 2 (SIGINT))")),
            "{text}"
        );
    }
    assert!(text.contains("all nodes stopped"), "{text}");
}
