//! Two of our nodes in one process, talking over real DDS (RustDDS on loopback).
//!
//! These start DDS participants, so they are ignored by a plain `cargo test` and run
//! inside a private network namespace:
//! `../shared/tools/netns-run cargo test -p agent_driver_runtime --test dds -- --ignored`
//! Each test uses its own DDS domain so tests running in parallel cannot see each other.

use std::time::Duration;

use agent_driver_interfaces::{
    rcl_interfaces::{msg as rm, srv as rs},
    rosgraph_msgs::msg::Clock,
    std_msgs::msg::String as StringMsg,
    std_srvs::srv::{SetBool, SetBoolRequest, SetBoolResponse},
};
use agent_driver_runtime::{
    param_services::{from_wire, to_wire},
    qos, CallError, NodeError, ParamSchema, ParamSpec, ParamValue, RosArgs, RosEnv, RosNode,
    RosServiceClient, ServiceMapping,
};

fn env(domain: u16, mapping: &str) -> RosEnv {
    let rmw = match mapping {
        "cyclone" => "rmw_cyclonedds_cpp",
        _ => "rmw_fastrtps_cpp",
    };
    RosEnv::from_lookup(|k| match k {
        "ROS_DOMAIN_ID" => Some(domain.to_string()),
        "ROS_AUTOMATIC_DISCOVERY_RANGE" => Some("LOCALHOST".into()),
        "RMW_IMPLEMENTATION" => Some(rmw.into()),
        _ => None,
    })
    .unwrap()
}

fn ros_args(v: &[&str]) -> RosArgs {
    let mut argv = vec!["test", "--ros-args"];
    argv.extend_from_slice(v);
    RosArgs::parse(argv).unwrap().0
}

fn node(name: &str, domain: u16, mapping: &str, schema: ParamSchema, args: &[&str]) -> RosNode {
    RosNode::builder(name)
        .schema(schema)
        .args(ros_args(args))
        .env(env(domain, mapping))
        .handle_signals(false)
        .build()
        .unwrap()
}

const T: Duration = Duration::from_secs(10);

async fn ready<S: agent_driver_interfaces::RosService>(c: &RosServiceClient<S>) {
    c.wait_for_service(T).await.unwrap();
}

async fn parameter_services_work(domain: u16, mapping: &str) {
    let schema = ParamSchema::new()
        .param(
            ParamSpec::new("alpha", 0.5)
                .range_f64(0.0, 1.0)
                .description("blend"),
        )
        .param(ParamSpec::new("llm.model", "qwen"))
        .param(ParamSpec::new("llm.retries", 2_i64))
        .param(ParamSpec::new("frame_id", "base_link").read_only());
    let server = node(
        "param_server",
        domain,
        mapping,
        schema,
        &["-p", "alpha:=0.25", "-r", "__ns:=/car"],
    );
    let client = node("param_client", domain, mapping, ParamSchema::new(), &[]);
    let expected = if mapping == "cyclone" {
        ServiceMapping::Cyclone
    } else {
        ServiceMapping::Enhanced
    };
    assert_eq!(server.service_mapping(), expected);
    let events = client
        .subscription::<rm::ParameterEvent>("/parameter_events", qos::parameter_events())
        .unwrap();

    let list = client
        .service_client::<rs::ListParameters>("/car/param_server/list_parameters")
        .unwrap();
    ready(&list).await;
    let r = list
        .call(
            rs::ListParametersRequest {
                prefixes: vec![],
                depth: 0,
            },
            T,
        )
        .await
        .unwrap();
    assert_eq!(
        r.result.names,
        [
            "alpha",
            "frame_id",
            "llm.model",
            "llm.retries",
            "service_mapping",
            "use_sim_time"
        ]
    );
    assert_eq!(r.result.prefixes, ["llm"]);

    let get = client
        .service_client::<rs::GetParameters>("/car/param_server/get_parameters")
        .unwrap();
    ready(&get).await;
    let r = get
        .call(
            rs::GetParametersRequest {
                names: vec!["alpha".into(), "llm.model".into(), "missing".into()],
            },
            T,
        )
        .await
        .unwrap();
    let values: Vec<ParamValue> = r.values.iter().map(from_wire).collect();
    assert_eq!(
        values,
        [
            ParamValue::Double(0.25),
            ParamValue::String("qwen".into()),
            ParamValue::NotSet
        ]
    );

    let set = client
        .service_client::<rs::SetParameters>("/car/param_server/set_parameters")
        .unwrap();
    ready(&set).await;
    let p = |name: &str, v: ParamValue| rm::Parameter {
        name: name.into(),
        value: to_wire(&v),
    };
    let r = set
        .call(
            rs::SetParametersRequest {
                parameters: vec![
                    p("alpha", ParamValue::Double(0.75)),
                    p("alpha", ParamValue::Double(3.0)),
                    p("frame_id", ParamValue::String("map".into())),
                ],
            },
            T,
        )
        .await
        .unwrap();
    let ok: Vec<bool> = r.results.iter().map(|r| r.successful).collect();
    assert_eq!(ok, [true, false, false]);
    assert!(
        r.results[1].reason.contains("out of range"),
        "{:?}",
        r.results[1]
    );
    assert!(
        r.results[2].reason.contains("read-only"),
        "{:?}",
        r.results[2]
    );
    assert_eq!(server.param::<f64>("alpha").unwrap(), 0.75);

    // The successful change is announced on /parameter_events.
    let ev = tokio::time::timeout(T, async {
        loop {
            let (ev, _) = events.recv().await;
            if ev.node == "/car/param_server" {
                return ev;
            }
        }
    })
    .await
    .expect("parameter event");
    assert_eq!(ev.changed_parameters[0].name, "alpha");
    assert_eq!(ev.changed_parameters[0].value.double_value, 0.75);

    let atomic = client
        .service_client::<rs::SetParametersAtomically>(
            "/car/param_server/set_parameters_atomically",
        )
        .unwrap();
    ready(&atomic).await;
    let r = atomic
        .call(
            rs::SetParametersAtomicallyRequest {
                parameters: vec![
                    p("llm.retries", ParamValue::Integer(5)),
                    p("alpha", ParamValue::String("x".into())),
                ],
            },
            T,
        )
        .await
        .unwrap();
    assert!(!r.result.successful);
    assert_eq!(server.param::<i64>("llm.retries").unwrap(), 2);

    let describe = client
        .service_client::<rs::DescribeParameters>("/car/param_server/describe_parameters")
        .unwrap();
    ready(&describe).await;
    let r = describe
        .call(
            rs::DescribeParametersRequest {
                names: vec!["alpha".into(), "frame_id".into()],
            },
            T,
        )
        .await
        .unwrap();
    assert_eq!(r.descriptors[0].description, "blend");
    assert_eq!(r.descriptors[0].floating_point_range[0].to_value, 1.0);
    assert!(r.descriptors[1].read_only);

    let types = client
        .service_client::<rs::GetParameterTypes>("/car/param_server/get_parameter_types")
        .unwrap();
    ready(&types).await;
    let r = types
        .call(
            rs::GetParameterTypesRequest {
                names: vec!["alpha".into(), "use_sim_time".into(), "nope".into()],
            },
            T,
        )
        .await
        .unwrap();
    assert_eq!(r.types, [3, 1, 0]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "starts DDS: run under netns-run with --ignored"]
async fn parameter_services_answer_with_the_fast_dds_mapping() {
    parameter_services_work(61, "enhanced").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "starts DDS: run under netns-run with --ignored"]
async fn parameter_services_answer_with_the_cyclone_mapping() {
    parameter_services_work(62, "cyclone").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "starts DDS: run under netns-run with --ignored"]
async fn service_calls_time_out_with_a_typed_error() {
    let server = node("flag_server", 63, "enhanced", ParamSchema::new(), &[]);
    let client = node("flag_client", 63, "enhanced", ParamSchema::new(), &[]);

    // No server at all: waiting and calling both fail with typed errors.
    let nobody = client.service_client::<SetBool>("/nobody").unwrap();
    assert!(matches!(
        nobody.wait_for_service(Duration::from_millis(300)).await,
        Err(CallError::NotAvailable { .. })
    ));
    let e = nobody
        .call(SetBoolRequest { data: true }, Duration::from_millis(300))
        .await
        .unwrap_err();
    assert_eq!(
        e,
        CallError::NotAvailable {
            service: "/nobody".into(),
            waited: Duration::from_millis(300)
        }
    );

    // A server that answers `data=false` slowly and `data=true` at once.
    let srv = server.service_server::<SetBool>("set_flag").unwrap();
    let stop = server.shutdown().clone();
    tokio::spawn(async move {
        srv.serve(
            async move { stop.wait().await },
            |req: SetBoolRequest| async move {
                if !req.data {
                    tokio::time::sleep(Duration::from_secs(2)).await;
                }
                SetBoolResponse {
                    success: req.data,
                    message: format!("got {}", req.data),
                }
            },
        )
        .await
    });
    let c = client.service_client::<SetBool>("/set_flag").unwrap();
    c.wait_for_service(T).await.unwrap();
    let r = c.call(SetBoolRequest { data: true }, T).await.unwrap();
    assert!(r.success);
    assert_eq!(r.message, "got true");
    let e = c
        .call(SetBoolRequest { data: false }, Duration::from_millis(400))
        .await
        .unwrap_err();
    assert!(matches!(e, CallError::Timeout { .. }), "{e}");
    // The late answer to the timed-out call must not be taken for the next one.
    let r = c.call(SetBoolRequest { data: true }, T).await.unwrap();
    assert_eq!(r.message, "got true");
    server.shutdown().trigger();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "starts DDS: run under netns-run with --ignored"]
async fn frame_publisher_waits_and_a_burst_arrives_whole_through_remaps() {
    let talker = node(
        "talker",
        64,
        "enhanced",
        ParamSchema::new(),
        &["-r", "__ns:=/car", "-r", "out:=/remapped/chatter"],
    );
    let listener = node("listener", 64, "enhanced", ParamSchema::new(), &[]);
    let publisher = talker
        .frame_publisher::<StringMsg>("out", 300, T, Duration::from_millis(200))
        .unwrap();
    assert_eq!(publisher.topic(), "/remapped/chatter");
    let sub = listener
        .subscription::<StringMsg>("/remapped/chatter", qos::frame_data(300))
        .unwrap();
    for i in 0..200 {
        publisher
            .publish(StringMsg {
                data: format!("m{i}"),
            })
            .await
            .unwrap();
    }
    assert!(publisher.subscription_count() >= 1);
    let mut got = Vec::new();
    tokio::time::timeout(T, async {
        while got.len() < 200 {
            got.push(sub.recv().await.0.data);
        }
    })
    .await
    .expect("all 200 messages");
    let want: Vec<String> = (0..200).map(|i| format!("m{i}")).collect();
    assert_eq!(got, want);
    assert_eq!(sub.decode_errors(), 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "starts DDS: run under netns-run with --ignored"]
async fn subscriptions_deliver_until_shutdown_and_then_end() {
    let talker = node("talker", 66, "enhanced", ParamSchema::new(), &[]);
    let listener = node("listener", 66, "enhanced", ParamSchema::new(), &[]);
    let out = talker
        .publisher::<StringMsg>("/chatter", qos::default())
        .unwrap();
    // a spawned subscriber hands every message to its closure ...
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
    let task = listener
        .spawn_subscriber::<StringMsg>("/chatter", qos::default(), move |m| {
            let _ = tx.send(m.data);
        })
        .unwrap();
    // ... and so does a stream on a second subscription
    let sub = listener
        .subscription::<StringMsg>("/chatter", qos::default())
        .unwrap();
    assert!(
        out.wait_for_subscribers(2, T).await,
        "both subscriptions matched"
    );
    out.publish(StringMsg { data: "one".into() }).await.unwrap();
    let got = tokio::time::timeout(T, rx.recv())
        .await
        .expect("spawned subscriber got it");
    assert_eq!(got.as_deref(), Some("one"));
    let (first, _) = tokio::time::timeout(T, sub.recv_until_shutdown())
        .await
        .expect("a message before shutdown")
        .expect("not shut down yet");
    assert_eq!(first.data, "one");

    listener.shutdown().trigger();
    // the spawned task ends, dropping its closure (the channel closes) ...
    tokio::time::timeout(T, task)
        .await
        .expect("the subscriber task ends on shutdown")
        .unwrap();
    assert_eq!(rx.recv().await, None);
    // ... waits and the stream end at once, even with messages still arriving
    out.publish(StringMsg { data: "two".into() }).await.unwrap();
    assert!(sub.recv_until_shutdown().await.is_none());
    assert!(listener
        .until_shutdown(std::future::pending::<()>())
        .await
        .is_none());
    use futures::StreamExt as _;
    let rest: Vec<_> = tokio::time::timeout(T, sub.until_shutdown().collect::<Vec<_>>())
        .await
        .expect("the stream ends");
    assert!(rest.is_empty());
    talker.shutdown().trigger();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "starts DDS: run under netns-run with --ignored"]
async fn use_sim_time_follows_rosgraph_clock() {
    let sim = node(
        "sim_node",
        65,
        "enhanced",
        ParamSchema::new(),
        &["-p", "use_sim_time:=true"],
    );
    assert!(sim.is_sim_time());
    assert_eq!(sim.now_nanos(), 0, "zero before the first /clock");
    let clock_node = node("clock_source", 65, "enhanced", ParamSchema::new(), &[]);
    let clock = clock_node
        .publisher::<Clock>("/clock", qos::clock())
        .unwrap();
    assert!(clock.wait_for_subscribers(1, T).await);
    let t = agent_driver_runtime::node::time_from_nanos(1_234_567_000_000_000);
    let reached = tokio::time::timeout(T, async {
        loop {
            clock.publish(Clock { clock: t.clone() }).await.unwrap();
            if sim.sim_time_received() {
                break;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await;
    assert!(reached.is_ok(), "no /clock received");
    assert_eq!(sim.now(), t);

    // A node without use_sim_time reports wall-clock time.
    let wall = node("wall_node", 65, "enhanced", ParamSchema::new(), &[]);
    assert!(wall.now().sec > 1_600_000_000);
}

// Parameters are checked before any DDS entity exists, so this runs everywhere.
#[tokio::test]
async fn bad_parameters_fail_the_build_naming_the_parameter() {
    let r = RosNode::builder("strict")
        .schema(ParamSchema::new().param(ParamSpec::new("rate_hz", 2_i64).range_i64(1, 10)))
        .args(ros_args(&["-p", "rate_hz:=50"]))
        .env(env(66, "enhanced"))
        .handle_signals(false)
        .build();
    let Err(NodeError::Param(e)) = r else {
        panic!("expected a parameter error")
    };
    assert!(e.to_string().contains("rate_hz"), "{e}");
}
