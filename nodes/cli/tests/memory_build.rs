//! `agent_driver memory build` end to end on the committed training-set format: the
//! binary reads a scenario bag, writes a store the memory service opens, and a damaged
//! bag yields what could be read plus a warning instead of a failure.

use std::path::{Path, PathBuf};
use std::process::Command;

use agent_driver_memory::{ExperienceStore, OpenOptions};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn build(bag: &Path, out: &Path, jsonl: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_agent_driver"))
        .args(["memory", "build", "--bags"])
        .arg(bag)
        .arg("--out")
        .arg(out)
        .arg("--jsonl")
        .arg(jsonl)
        .output()
        .expect("run agent_driver")
}

/// The keyframes of a scenario bag (its SceneFrame messages).
fn keyframes(bag: &Path) -> usize {
    let reader = agent_driver_bag::BagReader::open(bag).expect("open bag");
    reader
        .messages()
        .filter(|m| &*m.topic == "/agent_driver/scene")
        .count()
}

const PLANS: [&str; 6] = [
    "MOVE FORWARD",
    "CHANGE LANE TO LEFT",
    "CHANGE LANE TO RIGHT",
    "TURN LEFT",
    "TURN RIGHT",
    "STOP",
];

#[test]
fn every_keyframe_of_a_bag_becomes_one_experience() {
    let dir = tempfile::tempdir().unwrap();
    let bag = repo().join("bags/val");
    let (out, jsonl) = (dir.path().join("x.sqlite"), dir.path().join("x.jsonl"));
    let o = build(&bag, &out, &jsonl);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let n = keyframes(&bag);
    assert!(n > 100);
    assert_eq!(
        String::from_utf8_lossy(&o.stdout).trim(),
        format!("{n} experiences written to {}", out.display())
    );
    let store = ExperienceStore::open(&out, OpenOptions::default()).unwrap();
    assert_eq!(store.len(), n);

    let text = std::fs::read_to_string(&jsonl).unwrap();
    let records: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(records.len(), n);
    let mut moving = 0;
    for r in &records {
        assert_eq!(r["ego"].as_array().unwrap().len(), 9);
        assert_eq!(r["goal"].as_array().unwrap().len(), 3);
        let traj = r["trajectory"].as_array().unwrap();
        assert_eq!(traj.len(), 6);
        let plan = r["driving_plan"].as_str().unwrap();
        assert!(PLANS.iter().any(|p| plan.starts_with(p)), "{plan}");
        assert!(r["description"].as_str().unwrap().contains("Mission Goal:"));
        assert_eq!(r["source_bag"], "val");
        if traj[5]["x"].as_f64().unwrap() > 5.0 {
            moving += 1;
        }
    }
    // the ego drives forward in most keyframes (ground truth in base_link, x forward)
    assert!(moving > n / 2, "{moving} of {n}");
}

#[test]
fn a_truncated_bag_gives_what_could_be_read() {
    let dir = tempfile::tempdir().unwrap();
    let src = repo().join("bags/val");
    let mcap = std::fs::read_dir(&src)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "mcap"))
        .expect("an .mcap in bags/val");
    let bytes = std::fs::read(&mcap).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let (out, jsonl) = (dir.path().join("c.sqlite"), dir.path().join("c.jsonl"));
    let o = build(&cut, &out, &jsonl);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("warning"), "{stderr}");
    let store = ExperienceStore::open(&out, OpenOptions::default()).unwrap();
    assert!(
        store.len() > 10 && store.len() < keyframes(&src),
        "{}",
        store.len()
    );
}

#[test]
fn a_missing_bag_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let o = build(
        &dir.path().join("nope"),
        &dir.path().join("n.sqlite"),
        &dir.path().join("n.jsonl"),
    );
    assert!(!o.status.success());
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("nope"), "{stderr}");
    assert!(!dir.path().join("n.sqlite").exists());
}
