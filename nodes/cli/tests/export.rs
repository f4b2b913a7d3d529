//! `agent_driver export` end to end: the binary writes one chat example per keyframe
//! with a ground-truth future, standard output and `--out` carry the same bytes, a
//! store from `memory build` adds experiences, and bad options fail with the reason.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn agent_driver(args: &[&str], extra: &[&Path]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_agent_driver"))
        .current_dir(repo())
        .args(args)
        .args(extra)
        .output()
        .expect("run agent_driver")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn the_binary_exports_the_val_bag_to_a_file_or_standard_output() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sub/ft.jsonl");
    let o = agent_driver(&["export", "bags/val", "--out"], &[&out]);
    assert!(o.status.success(), "{}", stderr(&o));
    let frames = agent_driver_replay::read_bag(&repo().join("bags/val"))
        .unwrap()
        .frames;
    let n = frames.iter().filter(|k| k.future.is_some()).count();
    let text = std::fs::read_to_string(&out).unwrap();
    assert_eq!(text.lines().count(), n);
    assert!(
        stderr(&o).contains(&format!(
            "export: {n} examples from {} keyframes; 0 not sampled",
            frames.len()
        )),
        "{}",
        stderr(&o)
    );
    for line in text.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let m = v["messages"].as_array().unwrap();
        assert_eq!(m.len(), 3);
        assert_six_pairs(m[2]["content"].as_str().unwrap());
    }

    // a sample to standard output is the same bytes as to a file
    let o1 = agent_driver(
        &["export", "bags/val", "--ratio", "0.3", "--seed", "7"],
        &[],
    );
    assert!(o1.status.success(), "{}", stderr(&o1));
    let file = dir.path().join("s.jsonl");
    let o2 = agent_driver(
        &[
            "export", "bags/val", "--ratio", "0.3", "--seed", "7", "--out",
        ],
        &[&file],
    );
    assert!(o2.status.success(), "{}", stderr(&o2));
    assert_eq!(o1.stdout, std::fs::read(&file).unwrap());
    let k = String::from_utf8(o1.stdout).unwrap().lines().count();
    assert!(k > n / 10 && k < n / 2, "{k} of {n} at 0.3");
    assert!(
        stderr(&o2).contains(&format!("{} not sampled", n - k)),
        "{}",
        stderr(&o2)
    );
}

/// The answer is `[(x,y), ...]` with six pairs (checked without our parser).
fn assert_six_pairs(answer: &str) {
    let inner = answer
        .strip_prefix("[(")
        .and_then(|s| s.strip_suffix(")]"))
        .unwrap();
    let pairs: Vec<&str> = inner.split("), (").collect();
    assert_eq!(pairs.len(), 6, "{answer}");
    for p in pairs {
        let (x, y) = p.split_once(',').unwrap();
        assert!(
            x.parse::<f64>().is_ok() && y.parse::<f64>().is_ok(),
            "{answer}"
        );
    }
}

#[test]
fn a_store_adds_the_nearest_other_experience() {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("m.sqlite");
    let o = agent_driver(
        &["memory", "build", "--bags", "bags/val", "--out"],
        &[&store],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let o = agent_driver(
        &[
            "export",
            "bags/val",
            "--ratio",
            "0.2",
            "--text-frame",
            "rep103",
            "--memory",
        ],
        &[&store],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(text.lines().count() > 10);
    for line in text.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let user = v["messages"][1]["content"].as_str().unwrap();
        assert!(user.contains("Past Driving Experience"), "{user}");
        assert!(
            v["messages"][0]["content"]
                .as_str()
                .unwrap()
                .contains("x is forward"),
            "rep103 system prompt"
        );
    }
}

#[test]
fn bad_options_fail_with_the_reason() {
    for (args, why) in [
        (
            vec!["export", "bags/val", "--ratio", "0"],
            "the ratio must be in (0, 1]",
        ),
        (
            vec!["export", "bags/val", "--ratio", "1.01"],
            "the ratio must be in (0, 1]",
        ),
        (
            vec!["export", "bags/val", "--ratio", "nan"],
            "the ratio must be in (0, 1]",
        ),
        (
            vec!["export", "bags/val", "--text-frame", "enu"],
            "paper or rep103",
        ),
        (vec!["export", "no/such/bag"], "no/such/bag"),
        (
            vec!["export", "bags/val", "--memory", "no/such.sqlite"],
            "no/such.sqlite",
        ),
    ] {
        let o = agent_driver(&args, &[]);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(o.stdout.is_empty(), "{args:?} wrote examples");
        assert!(stderr(&o).contains(why), "{args:?}: {}", stderr(&o));
    }
}
