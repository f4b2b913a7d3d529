//! `tracing` events of a node reach `/rosout` as `rcl_interfaces/msg/Log`.
//!
//! Its own test binary: the `/rosout` sink and the tracing subscriber are per process.
//! Starts DDS, so: `../shared/tools/netns-run cargo test -p agent_driver_runtime --test rosout -- --ignored`

use std::time::Duration;

use agent_driver_interfaces::rcl_interfaces::msg::Log;
use agent_driver_runtime::{qos, ParamSchema, RosArgs, RosEnv, RosNode};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "starts DDS: run under netns-run with --ignored"]
async fn tracing_events_are_published_on_rosout() {
    let env = RosEnv::from_lookup(|k| match k {
        "ROS_DOMAIN_ID" => Some("71".into()),
        "ROS_LOCALHOST_ONLY" => Some("1".into()),
        _ => None,
    })
    .unwrap();
    let args = RosArgs::parse(["t", "--ros-args", "-r", "__ns:=/car"])
        .unwrap()
        .0;
    let talker = RosNode::builder("chatty")
        .args(args)
        .env(env.clone())
        .schema(ParamSchema::new())
        .handle_signals(false)
        .build()
        .unwrap();
    let listener = RosNode::builder("log_listener")
        .args(
            RosArgs::parse(["t", "--ros-args", "--disable-rosout-logs"])
                .unwrap()
                .0,
        )
        .env(env)
        .handle_signals(false)
        .build()
        .unwrap();
    let sub = listener
        .subscription::<Log>("/rosout", qos::rosout())
        .unwrap();
    assert!(sub.wait_for_publisher(Duration::from_secs(10)).await);
    let got = tokio::time::timeout(Duration::from_secs(10), async {
        loop {
            tracing::warn!(frame = 7, "planner fell back");
            tokio::time::sleep(Duration::from_millis(50)).await;
            while let Some((log, _)) = sub.try_recv() {
                if log.msg.contains("planner fell back") {
                    return log;
                }
            }
        }
    })
    .await
    .expect("a /rosout message");
    assert_eq!(got.name, "car.chatty");
    assert_eq!(got.level, Log::WARN);
    assert_eq!(got.msg, "planner fell back frame=7");
    assert!(got.file.ends_with("rosout.rs"), "{}", got.file);
    assert!(got.line > 0);
    assert!(got.stamp.sec > 1_600_000_000);
    drop(talker);
}
