//! `agent_driver closed-loop` end to end with a FAKE bridge: a small python3 script,
//! written by the test, that follows the bridge's command-line contract (docs/closed_loop.md)
//! without highway-env or ROS. It writes episodes.jsonl records and progress lines, leaves
//! one seed unfinished and exits 1 for it, and answers `--plot-summary`. The graph
//! variants run on FAKE node executables (shell scripts that write down their arguments
//! and sleep), under the real `agent_driver launch`: no DDS anywhere.

use std::path::Path;
use std::process::Command;

use serde_json::Value;

/// The FAKE bridge (not the real nodes/highway_env_bridge): constant_velocity collides
/// on seed 1 and never finishes seed 2; everything else succeeds.
const FAKE_BRIDGE: &str = r#"#!/usr/bin/env python3
# FAKE highway_env_bridge for nodes/cli/tests/closed_loop.rs: no simulator, no ROS.
import argparse, json, os, sys, time

p = argparse.ArgumentParser()
p.add_argument("--plot-summary")
p.add_argument("--out", required=True)
p.add_argument("--seeds")
p.add_argument("--lanes", type=int)
p.add_argument("--density", type=float)
p.add_argument("--steps", type=int)
p.add_argument("--policy", choices=["graph", "idm", "constant_velocity"])
p.add_argument("--variant")
p.add_argument("--plan-timeout", type=float)
p.add_argument("--startup-timeout", type=float)
p.add_argument("--record", action="store_true")
p.add_argument("--learn", action="store_true")
a = p.parse_args()
EXPERIENCES = {0: 0, 1: 7, 2: 25, 3: 60}
if a.plot_summary:
    json.load(open(a.plot_summary))
    open(a.out, "w").write("not a png: the fake bridge's plot\n")
    sys.exit(0)
with open(os.path.join(a.out, "args.json"), "w") as f:
    json.dump({"argv": sys.argv[1:], "domain": os.environ.get("ROS_DOMAIN_ID")}, f)
print("fake bridge: starting", file=sys.stderr, flush=True)
seeds = [int(s) for s in a.seeds.split(",")]
graph = a.policy == "graph"
if graph:  # the fake planner writes its arguments into this directory when started
    for _ in range(400):
        if os.path.exists(os.path.join(a.out, "planner.args")):
            break
        time.sleep(0.05)
    else:
        sys.exit("fake bridge: the graph's planner never started")
unfinished = 0
for k, seed in enumerate(seeds, 1):
    if a.policy == "constant_velocity" and seed == 2:
        unfinished += 1
        continue
    outcome = "collision" if (a.policy == "constant_velocity" and seed == 1) else "success"
    if graph and seed == 2:
        outcome = "off_road"
    rec = {"seed": seed, "variant": a.variant, "policy": a.policy, "lanes": a.lanes,
           "density": a.density, "steps": a.steps, "outcome": outcome, "error": "",
           "sim_time": 30.0, "mean_speed": 20.0 + seed, "distance": 600.0 + 10 * seed,
           "max_abs_accel": 2.0, "max_abs_jerk": 4.0, "keyframes": 0, "plans": 0,
           "plan_misses": 0, "fallbacks": 0, "sources": {}, "latency_ms": [],
           "experiences": 0, "fake": True}
    if graph:
        rec.update({"plans": 2, "fallbacks": 1, "sources": {"embedded": 2},
                    "latency_ms": [10.0, 20.0], "lateral_error_mean": 0.5,
                    "experiences": EXPERIENCES[seed] if a.learn else 0})
    if seed != 3:
        rec["lane_changes"] = seed  # seed 3 has none: absent, not zero, in the mean
    with open(os.path.join(a.out, "episodes.jsonl"), "a") as f:
        f.write(json.dumps(rec) + "\n")
    print(f"highway_env_bridge: episode {k}/{len(seeds)} seed {seed} {outcome} 30.0 s 20.0 m/s",
          flush=True)
sys.exit(1 if unfinished else 0)
"#;

fn python3_works() -> bool {
    Command::new("python3")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
}

fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn baselines_through_a_fake_bridge() {
    if !python3_works() {
        eprintln!("skipped: no python3 for the fake bridge");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let bridge = dir.path().join("fake_bridge.py");
    std::fs::write(&bridge, FAKE_BRIDGE).unwrap();
    let (out, bin, store) = (
        dir.path().join("out"),
        dir.path().join("bin"),
        dir.path().join("never-built.sqlite"),
    );
    std::fs::create_dir_all(&bin).unwrap();
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("stale"), "replaced at start").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_agent_driver"))
        .arg("closed-loop")
        .args(["--variants", "idm_mobil,constant_velocity"])
        .args(["--seeds", "0,1,2,3", "--workers", "2", "--density", "2,3"])
        .args(["--lanes", "3", "--steps", "5", "--domain-id", "90"])
        .args(["--python", "python3", "--bridge"])
        .arg(&bridge)
        .arg("--out")
        .arg(&out)
        .arg("--bin-dir")
        .arg(&bin)
        .arg("--memory-store")
        .arg(&store)
        .current_dir(dir.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    let ctx = format!("stdout:\n{stdout}\nstderr:\n{stderr}");
    // seed 2 of constant_velocity is unfinished at both densities: exit code 1
    assert_eq!(o.status.code(), Some(1), "{ctx}");
    assert!(!out.join("stale").exists());
    assert!(!store.exists(), "baselines need no experience store");

    for line in [
        "idm_mobil (3 lanes, density 2.0): success 100.0 % (4/4)",
        "constant_velocity (3 lanes, density 2.0): success 50.0 % (2/4)",
        "idm_mobil (3 lanes, density 3.0): success 100.0 % (4/4)",
        "constant_velocity (3 lanes, density 3.0): success 50.0 % (2/4)",
    ] {
        assert!(stdout.lines().any(|l| l == line), "no {line:?} in {ctx}");
    }
    assert!(!stdout.contains("learning:"), "{ctx}");
    // the density 2.0 table: a header, then one row per variant
    let tables: Vec<&str> = stdout
        .lines()
        .filter(|l| l.starts_with("closed loop: "))
        .collect();
    assert_eq!(
        tables,
        [
            "closed loop: 3 lanes, density 2.0, 5 s per episode",
            "closed loop: 3 lanes, density 3.0, 5 s per episode"
        ]
    );
    let rows: Vec<Vec<&str>> = stdout
        .lines()
        .skip_while(|l| !l.starts_with("closed loop: 3 lanes, density 2.0"))
        .skip(2)
        .take(2)
        .map(|l| l.split_whitespace().collect())
        .collect();
    // variant episodes success% collision% off-road% errors speed distance lane-changes
    // max|accel| max|jerk| p50 p95 fallbacks misses lateral-err speed-err
    assert_eq!(
        rows[0],
        [
            "idm_mobil",
            "4",
            "100.0",
            "0.0",
            "0.0",
            "0",
            "21.50",
            "615.0",
            "1.00",
            "2.00",
            "4.00",
            "-",
            "-",
            "0",
            "0",
            "-",
            "-"
        ],
        "{ctx}"
    );
    // constant_velocity: seeds 0, 1 (collision) and 3; 2 is an error without values
    assert_eq!(
        &rows[1][..9],
        [
            "constant_velocity",
            "4",
            "50.0",
            "25.0",
            "0.0",
            "1",
            "21.33",
            "613.3",
            "0.50"
        ],
        "{ctx}"
    );

    let run_dir = out.join("constant_velocity/density-2.0");
    let w0 = read_json(&run_dir.join("worker-0/args.json"));
    assert_eq!(w0["domain"], "90");
    let argv: Vec<&str> = w0["argv"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    let run_out = run_dir.join("worker-0");
    let run_out = std::path::absolute(&run_out).unwrap();
    assert_eq!(
        argv,
        [
            "--seeds",
            "0,2",
            "--lanes",
            "3",
            "--density",
            "2.0",
            "--steps",
            "5",
            "--policy",
            "constant_velocity",
            "--variant",
            "constant_velocity",
            "--out",
            run_out.to_str().unwrap(),
            "--plan-timeout",
            "10",
            "--startup-timeout",
            "60"
        ]
    );
    let w1 = read_json(&out.join("idm_mobil/density-3.0/worker-1/args.json"));
    assert_eq!(w1["domain"], "91");
    assert_eq!(w1["argv"][1], "1,3");
    assert_eq!(w1["argv"][9], "idm");
    let log = std::fs::read_to_string(run_dir.join("worker-0/bridge.log")).unwrap();
    assert!(log.contains("fake bridge: starting"), "{log}");
    assert!(
        log.contains("highway_env_bridge: episode 1/2 seed 0 success"),
        "{log}"
    );

    let summary = read_json(&out.join("summary.json"));
    assert_eq!(summary["lanes"], 3);
    assert_eq!(summary["steps"], 5);
    assert_eq!(summary["seeds"], serde_json::json!([0, 1, 2, 3]));
    assert_eq!(summary["densities"], serde_json::json!([2.0, 3.0]));
    assert_eq!(
        summary["variants"],
        serde_json::json!(["idm_mobil", "constant_velocity"])
    );
    let runs = summary["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 4);
    let cv = &runs[1];
    assert_eq!(cv["variant"], "constant_velocity");
    assert_eq!(cv["policy"], "constant_velocity");
    assert_eq!(cv["density"], 2.0);
    assert_eq!(cv["lanes"], 3);
    assert_eq!(cv["success_rate"], 0.5);
    assert_eq!(cv["dir"], "constant_velocity/density-2.0");
    assert_eq!(cv["missing"], 1);
    assert_eq!(cv["bridges_ok"], false);
    let a = &cv["aggregate"];
    assert_eq!(
        (
            &a["episodes"],
            &a["success"],
            &a["collision"],
            &a["off_road"],
            &a["error"]
        ),
        (
            &Value::from(4),
            &Value::from(2),
            &Value::from(1),
            &Value::from(0),
            &Value::from(1)
        )
    );
    assert_eq!(a["success_pct"], 50.0);
    assert_eq!(a["latency_ms_median"], Value::Null);
    let episodes = cv["episodes"].as_array().unwrap();
    let seeds: Vec<u64> = episodes
        .iter()
        .map(|e| e["seed"].as_u64().unwrap())
        .collect();
    assert_eq!(seeds, [0, 1, 2, 3], "merged back in seed order");
    assert_eq!(episodes[1]["outcome"], "collision");
    assert_eq!(episodes[1]["fake"], true, "the bridge's record as written");
    assert_eq!(episodes[2]["outcome"], "error");
    assert_eq!(episodes[2]["finished"], false);
    assert!(episodes[2]["error"]
        .as_str()
        .unwrap()
        .contains("not finished"));
    assert_eq!(runs[0]["missing"], 0);
    assert_eq!(runs[0]["bridges_ok"], true);
    assert_eq!(runs[0]["aggregate"]["success_pct"], 100.0);
    assert_eq!(runs[2]["density"], 3.0);
}

#[test]
fn bad_options_fail_before_anything_runs() {
    let dir = tempfile::tempdir().unwrap();
    let bin = dir.path().join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let out = dir.path().join("out");
    let run = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_agent_driver"))
            .arg("closed-loop")
            .arg("--bin-dir")
            .arg(&bin)
            .arg("--out")
            .arg(&out)
            .args(extra)
            .current_dir(dir.path())
            .output()
            .unwrap()
    };
    let o = run(&["--variants", "planner,dilu"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown variant \"dilu\""));
    // a graph variant needs the node executables
    let o = run(&["--variants", "planner"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no planner in"));
    // no bridge beside the executables nor in a checkout under the cwd
    let o = run(&["--variants", "idm_mobil"]);
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("highway_env_bridge/bin/highway_env_bridge")
            && e.contains("bin/highway_env_bridge"),
        "{e}"
    );
    assert!(
        !out.exists(),
        "nothing written before the options are checked"
    );
}

/// A FAKE node executable: writes its arguments (and ROS_DOMAIN_ID) to `<NAME>.args` in
/// the directory of the store it is given (with --learn: the worker's own directory),
/// then sleeps until the launcher stops it.
const FAKE_NODE: &str = r#"#!/bin/sh
store=/nonexistent/x
for a in "$@"; do
  case "$a" in memory_service:store_path:=*) store="${a#memory_service:store_path:=}" ;; esac
done
echo "ROS_DOMAIN_ID=$ROS_DOMAIN_ID $*" > "$(dirname "$store")/$(basename "$0").args"
exec sleep 60
"#;

#[test]
fn graph_variants_learn_on_fake_nodes() {
    if !python3_works() {
        eprintln!("skipped: no python3 for the fake bridge");
        return;
    }
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let (bin, params, out) = (
        dir.path().join("bin"),
        dir.path().join("params"),
        dir.path().join("out"),
    );
    std::fs::create_dir_all(&bin).unwrap();
    std::fs::create_dir_all(&params).unwrap();
    for node in agent_driver_launcher::NODES {
        let exe = bin.join(node);
        std::fs::write(&exe, FAKE_NODE).unwrap();
        std::fs::set_permissions(&exe, std::fs::Permissions::from_mode(0o755)).unwrap();
        std::fs::write(params.join(format!("{node}.yaml")), "{}\n").unwrap();
    }
    let bridge = dir.path().join("fake_bridge.py");
    std::fs::write(&bridge, FAKE_BRIDGE).unwrap();
    // not a real SQLite file: with --learn it is only copied, never opened here
    let store = dir.path().join("experience.sqlite");
    std::fs::write(&store, "the original store").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_agent_driver"))
        .arg("closed-loop")
        .args(["--variants", "planner,no_memory,idm_mobil", "--learn"])
        .args(["--seed", "0", "--episodes", "4", "--workers", "2"])
        .args(["--domain-id", "150", "-p", "planner:memory.top_k:=5"])
        .args(["--python", "python3", "--bridge"])
        .arg(&bridge)
        .arg("--out")
        .arg(&out)
        .arg("--bin-dir")
        .arg(&bin)
        .arg("--params-dir")
        .arg(&params)
        .arg("--memory-store")
        .arg(&store)
        .current_dir(dir.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    let ctx = format!("stdout:\n{stdout}\nstderr:\n{stderr}");
    assert_eq!(o.status.code(), Some(0), "{ctx}");
    assert_eq!(
        std::fs::read_to_string(&store).unwrap(),
        "the original store"
    );

    for line in [
        "planner (4 lanes, density 2.0): success 75.0 % (3/4)",
        "no_memory (4 lanes, density 2.0): success 75.0 % (3/4)",
        "idm_mobil (4 lanes, density 2.0): success 100.0 % (4/4)",
        "planner learning: 0-4 exp 100.0 % (1/1), 5-19 exp 100.0 % (1/1), 20-49 exp 0.0 % (0/1), 50+ exp 100.0 % (1/1)",
        "no_memory learning: 0-4 exp 100.0 % (1/1), 5-19 exp 100.0 % (1/1), 20-49 exp 0.0 % (0/1), 50+ exp 100.0 % (1/1)",
    ] {
        assert!(stdout.lines().any(|l| l == line), "no {line:?} in {ctx}");
    }
    assert!(!stdout.contains("idm_mobil learning"), "{ctx}");
    let row: Vec<&str> = stdout
        .lines()
        .find(|l| l.starts_with("planner "))
        .unwrap()
        .split_whitespace()
        .collect();
    // latency p50 p95 fallbacks misses lateral-err speed-err
    assert_eq!(
        &row[11..],
        ["15.0", "20.0", "4", "0", "0.500", "-"],
        "{ctx}"
    );

    for (variant, worker, domain, seeds) in [
        ("planner", 0, "150", "0,2"),
        ("planner", 1, "151", "1,3"),
        ("no_memory", 0, "150", "0,2"),
    ] {
        let wdir = std::path::absolute(out.join(format!("{variant}/density-2.0/worker-{worker}")))
            .unwrap();
        let copy = wdir.join("experience.sqlite");
        assert_eq!(
            std::fs::read_to_string(&copy).unwrap(),
            "the original store"
        );
        assert!(wdir.join("graph.log").is_file());
        let args = read_json(&wdir.join("args.json"));
        assert_eq!(args["domain"], domain);
        assert_eq!(args["argv"][1], seeds);
        assert_eq!(args["argv"][9], "graph");
        assert_eq!(args["argv"][11], variant);
        assert_eq!(args["argv"].as_array().unwrap().last().unwrap(), "--learn");
        let planner = std::fs::read_to_string(wdir.join("planner.args")).unwrap();
        let want_start = format!(
            "ROS_DOMAIN_ID={domain} --ros-args --params-file {} -p use_sim_time:=true -p memory_service:store_path:={} -p memory_service:create_if_missing:=false -p planner:reasoner:=embedded -p planner:sync.wait_ms:=5000 ",
            std::path::absolute(params.join("planner.yaml")).unwrap().display(),
            copy.display()
        );
        assert!(
            planner.starts_with(&want_start),
            "{planner}\nwanted {want_start}"
        );
        // the highway tool windows, then the variant's rules, then the user's
        let windows = "-p tool_server:leading_half_width:=2.0 -p tool_server:leading_length:=60.0 -p tool_server:front_half_width:=6.0 -p tool_server:front_length:=90.0 -p tool_server:surrounding_half_size:=20.0";
        let tail = if variant == "no_memory" {
            format!("-p planner:deadlines.memory_ms:=10000 {windows} -p planner:stages.experience:=false -p planner:stages.commonsense:=false -p planner:memory.top_k:=5\n")
        } else {
            format!("-p planner:deadlines.memory_ms:=10000 {windows} -p planner:memory.top_k:=5\n")
        };
        assert!(planner.ends_with(&tail), "{planner}");
        assert!(wdir.join("memory_service.args").is_file());
    }
    let baseline = out.join("idm_mobil/density-2.0/worker-0");
    assert!(!baseline.join("graph.log").exists());
    assert!(!baseline.join("experience.sqlite").exists());

    let summary = read_json(&out.join("summary.json"));
    assert_eq!(summary["learn"], true);
    let planner = &summary["runs"][0];
    assert_eq!(planner["aggregate"]["off_road"], 1);
    assert_eq!(planner["aggregate"]["latency_samples"], 8);
    assert_eq!(planner["aggregate"]["sources"]["embedded"], 8.0);
    let learning = planner["learning"].as_array().unwrap();
    assert_eq!(learning.len(), 4);
    assert_eq!(learning[3]["experiences"], "50+");
    assert_eq!(learning[3]["max"], Value::Null);
    assert_eq!(summary["runs"][2]["learning"], serde_json::json!([]));
}
