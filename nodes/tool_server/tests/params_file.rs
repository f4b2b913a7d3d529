//! The real `tool_server` binary with a params file: a name in its own section that it
//! does not declare (a typo, or a parameter's old name) stops it before any DDS is
//! started, with an error naming the name, the file and the nearest declared name; the
//! same name in a `/**:` section or another node's section is left alone, as rclcpp does.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn write_params(dir: &std::path::Path, text: &str) -> std::path::PathBuf {
    let path = dir.join("tool_server.yaml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn an_old_or_typoed_name_in_the_nodes_section_fails_start_up_with_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    // collision_safety_margin is the name this parameter had before collision.safety_margin
    let path = write_params(
        dir.path(),
        "tool_server:\n  ros__parameters:\n    ring_size: 20\n    collision_safety_margin: 1.0\n",
    );
    let out = Command::new(env!("CARGO_BIN_EXE_tool_server"))
        .args(["--ros-args", "--params-file"])
        .arg(&path)
        .env("ROS_DOMAIN_ID", "231")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    let want = format!(
        "parameter \"collision_safety_margin\" (from parameter file {}) is not a parameter of \
         this node; did you mean \"collision.safety_margin\"?",
        path.display()
    );
    assert!(stderr.contains("cannot start tool_server"), "{stderr}");
    assert!(stderr.contains(&want), "{stderr}");
}

#[test]
#[ignore = "starts DDS (the node runs); run in netns"]
fn unknown_names_in_wildcard_and_other_sections_are_left_alone() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_params(
        dir.path(),
        "/**:\n  ros__parameters:\n    some_other_nodes_param: 1\n\
         planner:\n  ros__parameters:\n    reasoner: embedded\n\
         tool_server:\n  ros__parameters:\n    collision:\n      safety_margin: 0.5\n",
    );
    let mut child = Command::new(env!("CARGO_BIN_EXE_tool_server"))
        .args(["--ros-args", "--params-file"])
        .arg(&path)
        .env("ROS_DOMAIN_ID", "231")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // still running after two seconds: the unknown names did not stop it
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(2) {
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
            panic!("tool_server exited ({status}): {err}");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    child.kill().unwrap();
    child.wait().unwrap();
}
