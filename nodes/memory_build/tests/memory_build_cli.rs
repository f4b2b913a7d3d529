//! The `memory_build` binary: JSON lines in, a store out; bad input names the line.

use std::process::Command;

use agent_driver_memory::{ExperienceStore, OpenOptions, SearchConfig};

fn line(v: f64, text: &str) -> String {
    format!(
        r#"{{"ego":[{v},0,0,0,0,0,0,0,0],"goal":[0,1,0],"history":[0,0,0,0,0,0,0,0,0,0],"description":"{text}","driving_plan":"TURN LEFT","trajectory":[{{"x":0,"y":1}},{{"x":0,"y":2}},{{"x":0,"y":3}},{{"x":0,"y":4}},{{"x":0,"y":5}},{{"x":0,"y":6}}],"source_bag":"a.mcap","source_stamp_ns":7}}"#
    )
}

#[test]
fn builds_a_store_from_json_lines() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("r.jsonl");
    let out = dir.path().join("m.sqlite");
    std::fs::write(
        &input,
        format!("{}\n{}\n", line(0.0, "first"), line(4.0, "second")),
    )
    .unwrap();
    let run = Command::new(env!("CARGO_BIN_EXE_memory_build"))
        .args([
            "--jsonl".as_ref(),
            input.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
        ])
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(String::from_utf8_lossy(&run.stdout).starts_with("2 experiences written to"));
    let store = ExperienceStore::open(&out, OpenOptions::default()).unwrap();
    assert_eq!(store.len(), 2);
    let mut key = store
        .search(
            &agent_driver_memory::ExperienceKey {
                ego: vec![4.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                goal: vec![0.0, 1.0, 0.0],
                history: vec![0.0; 10],
            },
            1,
            &SearchConfig::default(),
        )
        .unwrap();
    assert_eq!(key.remove(0).payload.description, "second");

    // Running again without --overwrite refuses to replace the store.
    let again = Command::new(env!("CARGO_BIN_EXE_memory_build"))
        .args([
            "--jsonl".as_ref(),
            input.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
        ])
        .output()
        .unwrap();
    assert_eq!(again.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&again.stderr).contains("already exists"));
}

#[test]
fn a_bad_line_is_named_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("r.jsonl");
    let out = dir.path().join("m.sqlite");
    std::fs::write(&input, format!("{}\n{{\"ego\": [1]}}\n", line(0.0, "ok"))).unwrap();
    let run = Command::new(env!("CARGO_BIN_EXE_memory_build"))
        .args([
            "--jsonl".as_ref(),
            input.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
        ])
        .output()
        .unwrap();
    assert_eq!(run.status.code(), Some(1));
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("r.jsonl:2:"), "{err}");
    assert!(!out.exists());
}
