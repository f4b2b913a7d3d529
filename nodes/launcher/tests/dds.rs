//! The launcher with the real nodes over real DDS: the four adapters, tool_server and
//! memory_service come up with their params files and the passthrough rules (read back
//! through their parameter services), a SIGKILLed node is restarted and serves again,
//! and a stop request ends every node with exit code 0 (their own clean SIGINT path).
//!
//! Starts DDS participants, so it is ignored by a plain `cargo test`; run it inside a
//! private network namespace after building the node executables:
//! `../shared/tools/netns-run launch_scripts/cargo_patched.sh test -p agent_driver_launcher --test dds -- --ignored`

use std::path::{Path, PathBuf};
use std::time::Duration;

use agent_driver_interfaces::agent_driver_msgs::srv::{ListTools, ListToolsRequest};
use agent_driver_interfaces::rcl_interfaces::srv::{
    GetParameters, GetParametersRequest, ListParameters, ListParametersRequest,
};
use agent_driver_launcher::supervisor::{Event, ExitReason, Supervisor};
use agent_driver_launcher::{node_specs, LaunchArgs, BIN_DIR_ENV};
use agent_driver_runtime::{RosArgs, RosEnv, RosNode};
use tokio::sync::mpsc;

const DOMAIN: u16 = 61;
const NODES: [&str; 6] = [
    "memory_service",
    "tool_server",
    "detection_adapter",
    "prediction_adapter",
    "occupancy_adapter",
    "map_adapter",
];

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Where the node executables were built: $AGENT_DRIVER_BIN_DIR, else the profile
/// directory this test binary lives under (target/<profile>/deps/<test>).
fn bin_dir() -> PathBuf {
    if let Some(d) = std::env::var_os(BIN_DIR_ENV).filter(|d| !d.is_empty()) {
        return PathBuf::from(d);
    }
    let exe = std::env::current_exe().unwrap();
    exe.parent().and_then(Path::parent).unwrap().to_path_buf()
}

fn env() -> RosEnv {
    RosEnv::from_lookup(|k| match k {
        "ROS_DOMAIN_ID" => Some(DOMAIN.to_string()),
        "ROS_AUTOMATIC_DISCOVERY_RANGE" => Some("LOCALHOST".into()),
        _ => None,
    })
    .unwrap()
}

/// Lists `node`'s parameters through its `list_parameters` service, retrying while the
/// node is still coming up.
async fn parameter_names(client: &RosNode, node: &str) -> Vec<String> {
    let svc = client
        .service_client::<ListParameters>(&format!("/{node}/list_parameters"))
        .unwrap();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    loop {
        if svc.wait_for_service(Duration::from_secs(5)).await.is_ok() {
            match svc
                .call(ListParametersRequest::default(), Duration::from_secs(5))
                .await
            {
                Ok(r) => return r.result.names,
                Err(e) => eprintln!("list_parameters of {node}: {e}; retrying"),
            }
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "{node} never answered list_parameters"
        );
    }
}

async fn get_parameters(
    client: &RosNode,
    node: &str,
    names: &[&str],
) -> Vec<agent_driver_interfaces::rcl_interfaces::msg::ParameterValue> {
    let svc = client
        .service_client::<GetParameters>(&format!("/{node}/get_parameters"))
        .unwrap();
    svc.wait_for_service(Duration::from_secs(20)).await.unwrap();
    let values = svc
        .call(
            GetParametersRequest {
                names: names.iter().map(|s| s.to_string()).collect(),
            },
            Duration::from_secs(10),
        )
        .await
        .unwrap()
        .values;
    assert_eq!(values.len(), names.len(), "{node}: {values:?}");
    values
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "starts DDS: run under netns-run with --ignored"]
async fn launched_nodes_come_up_restart_and_stop_cleanly() {
    let bin = bin_dir();
    for n in NODES {
        assert!(
            bin.join(n).is_file(),
            "{} is not built (launch_scripts/cargo_patched.sh build --bins)",
            bin.join(n).display()
        );
    }
    let store = tempfile::tempdir().unwrap();
    let args = LaunchArgs {
        bin_dir: Some(bin),
        params_dir: Some(repo().join("params")),
        only: NODES.iter().map(|s| s.to_string()).collect(),
        params: vec![
            format!(
                "memory_service:store_path:={}",
                store.path().join("experience.sqlite").display()
            ),
            "memory_service:create_if_missing:=true".into(),
            format!(
                "memory_service:commonsense.dir:={}",
                repo().join("params/commonsense").display()
            ),
            // a node-targeted passthrough value, read back below
            "tool_server:surrounding_half_size:=12.5".into(),
        ],
        domain_id: Some(DOMAIN),
        backoff_initial: 0.2,
        ..LaunchArgs::default()
    };
    let specs = node_specs(&args).unwrap();
    let (tx, mut events) = mpsc::unbounded_channel();
    let supervisor = Supervisor::new(specs, args.supervisor_config().unwrap()).with_events(tx);
    let stop = supervisor.stop_handle();
    let run = tokio::spawn(supervisor.run());

    let client = RosNode::builder("launch_probe")
        .args(RosArgs::parse(["launch_probe"]).unwrap().0)
        .env(env())
        .handle_signals(false)
        .build()
        .unwrap();

    // every node is on the graph with its own parameters
    let expect = [
        ("memory_service", "store_path"),
        ("tool_server", "text_frame"),
        ("detection_adapter", "max_dimension"),
        ("prediction_adapter", "resample_dt"),
        ("occupancy_adapter", "input_topic"),
        ("map_adapter", "output_topic"),
    ];
    for (node, param) in expect {
        let names = parameter_names(&client, node).await;
        assert!(names.iter().any(|n| n == param), "{node}: {names:?}");
    }
    // the node-targeted passthrough value beats the params file's 10.0
    let values = get_parameters(&client, "tool_server", &["surrounding_half_size"]).await;
    assert_eq!(values[0].double_value, 12.5);
    // values only the params file sets (the defaults differ): the file was applied
    let values = get_parameters(&client, "memory_service", &["rerank.enabled", "llm.model"]).await;
    assert!(
        values[0].bool_value,
        "rerank.enabled from params/memory_service.yaml"
    );
    assert_eq!(values[1].string_value, "smollm2");
    let tools = client
        .service_client::<ListTools>("/agent_driver/list_tools")
        .unwrap();
    tools
        .wait_for_service(Duration::from_secs(20))
        .await
        .unwrap();
    let listed = tools
        .call(ListToolsRequest::default(), Duration::from_secs(10))
        .await
        .unwrap();
    assert!(listed.tools_json.contains("\"function\""), "{listed:?}");

    // SIGKILL one node: reported, restarted, and the new process serves
    let mut pids = std::collections::HashMap::new();
    while let Ok(e) = events.try_recv() {
        if let Event::Started { name, pid, .. } = e {
            pids.insert(name, pid);
        }
    }
    let victim = pids["detection_adapter"];
    // SAFETY: kill(2) has no memory-safety preconditions.
    assert_eq!(unsafe { libc::kill(victim as i32, libc::SIGKILL) }, 0);
    let restarted = tokio::time::timeout(Duration::from_secs(30), async {
        let mut died = false;
        while let Some(e) = events.recv().await {
            match e {
                Event::Died { name, reason, .. } if name == "detection_adapter" => {
                    assert_eq!(reason, ExitReason::Signal(libc::SIGKILL));
                    died = true;
                }
                Event::Started { name, pid, start } if name == "detection_adapter" => {
                    assert!(died && start == 2 && pid != victim);
                    return pid;
                }
                _ => {}
            }
        }
        panic!("event channel closed")
    })
    .await
    .expect("detection_adapter restarted");
    assert!(restarted > 0);
    let names = parameter_names(&client, "detection_adapter").await;
    assert!(names.iter().any(|n| n == "max_dimension"));

    stop.stop();
    let outcome = tokio::time::timeout(Duration::from_secs(30), run)
        .await
        .expect("all nodes stop")
        .unwrap();
    assert!(outcome.is_clean(), "{outcome:?}");
    let mut stopped = Vec::new();
    while let Ok(e) = events.try_recv() {
        if let Event::Stopped { name, reason } = e {
            assert_eq!(
                reason,
                ExitReason::Code(0),
                "{name} did not exit cleanly on SIGINT"
            );
            stopped.push(name);
        }
    }
    stopped.sort();
    let mut want: Vec<String> = NODES.iter().map(|s| s.to_string()).collect();
    want.sort();
    assert_eq!(stopped, want);
}
