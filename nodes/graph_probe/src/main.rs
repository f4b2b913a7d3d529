//! `graph_probe` executable: wires the probe's topics, services and parameters.

use std::time::Duration;

use agent_driver_graph_probe::{call_tool, chatter_text, schema, set_flag, Event};
use agent_driver_interfaces::agent_driver_msgs::{msg::PlanResult, srv::CallTool};
use agent_driver_interfaces::autoware_perception_msgs::msg::DetectedObjects;
use agent_driver_interfaces::autoware_planning_msgs::msg::Trajectory;
use agent_driver_interfaces::geometry_msgs::msg::{AccelWithCovarianceStamped, PoseStamped};
use agent_driver_interfaces::nav_msgs::msg::Odometry;
use agent_driver_interfaces::std_msgs::msg::String as StringMsg;
use agent_driver_interfaces::std_srvs::srv::{SetBool, Trigger, TriggerRequest};
use agent_driver_interfaces::RosMessage;
use agent_driver_runtime::diagnostics::{Counter, Diagnostics, Level};
use agent_driver_runtime::{qos, RosNode};
use anyhow::Context as _;

/// Republishes every message of `topic` on `topic + "_echo"` and reports it on stdout.
fn spawn_echo<T: RosMessage>(node: &RosNode, topic: &str, echoed: Counter) -> anyhow::Result<()> {
    let sub = node.subscription::<T>(topic, qos::default())?;
    let publisher = node.publisher::<T>(&format!("{topic}_echo"), qos::default())?;
    tokio::spawn(async move {
        while let Some((msg, _info)) = sub.recv_until_shutdown().await {
            let value = serde_json::to_value(&msg).unwrap_or_default();
            Event::Received {
                topic: sub.topic(),
                value,
            }
            .emit();
            match publisher.publish(msg).await {
                Ok(()) => echoed.inc(),
                Err(e) => tracing::warn!("echo on {}: {e}", publisher.topic()),
            }
        }
    });
    Ok(())
}

async fn call_trigger(node: RosNode, service: String, count: i64) {
    let client = match node.service_client::<Trigger>(&service) {
        Ok(c) => c,
        Err(e) => {
            Event::CallError {
                error: e.to_string(),
            }
            .emit();
            return;
        }
    };
    if let Err(e) = client.wait_for_service(Duration::from_secs(10)).await {
        Event::CallError {
            error: e.to_string(),
        }
        .emit();
        return;
    }
    for _ in 0..count {
        match client
            .call(TriggerRequest::default(), Duration::from_secs(5))
            .await
        {
            Ok(r) => Event::CallResult {
                success: r.success,
                message: &r.message,
            }
            .emit(),
            Err(e) => Event::CallError {
                error: e.to_string(),
            }
            .emit(),
        }
    }
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let node = RosNode::builder("graph_probe")
        .schema(schema())
        .build()
        .context("cannot start graph_probe")?;
    let fqn = node.fully_qualified_name();

    // /diagnostics: how many messages were echoed, once a second
    let diagnostics = Diagnostics::new(&node, "echo")?;
    let echoed = diagnostics.counter("echoed");
    spawn_echo::<Odometry>(&node, "/probe/odom", echoed.clone())?;
    spawn_echo::<PoseStamped>(&node, "/probe/pose", echoed.clone())?;
    spawn_echo::<AccelWithCovarianceStamped>(&node, "/probe/accel", echoed.clone())?;
    spawn_echo::<PlanResult>(&node, "/probe/plan", echoed.clone())?;
    spawn_echo::<DetectedObjects>(&node, "/probe/detections", echoed.clone())?;
    spawn_echo::<Trajectory>(&node, "/probe/trajectory", echoed)?;
    diagnostics.spawn_periodic(Duration::from_secs(1), || (Level::Ok, "running".into()));

    let set_flag_server = node.service_server::<SetBool>("/probe/set_flag")?;
    let call_tool_server = node.service_server::<CallTool>("/probe/call_tool")?;
    {
        let node = node.clone();
        let fqn = fqn.clone();
        tokio::spawn(async move {
            set_flag_server
                .serve(node.wait_for_shutdown(), |req| {
                    let resp = set_flag(&req, &fqn);
                    async move { resp }
                })
                .await;
        });
    }
    {
        let node = node.clone();
        tokio::spawn(async move {
            call_tool_server
                .serve(node.wait_for_shutdown(), |req| {
                    let resp = call_tool(&req);
                    async move { resp }
                })
                .await;
        });
    }

    let service: String = node.param("call_service")?;
    if !service.is_empty() {
        let count: i64 = node.param("call_count")?;
        tokio::spawn(call_trigger(node.clone(), service, count));
    }

    let chatter = node.publisher::<StringMsg>("chatter", qos::default())?;
    Event::Ready { node: &fqn }.emit();
    let mut n = 0_u64;
    loop {
        let period: f64 = node.param("publish_period")?;
        let sleep = tokio::time::sleep(Duration::from_secs_f64(period));
        if node.until_shutdown(sleep).await.is_none() {
            break;
        }
        let greeting: String = node.param("greeting")?;
        if let Err(e) = chatter.try_publish(StringMsg {
            data: chatter_text(&greeting, n),
        }) {
            tracing::warn!("chatter: {e}");
        }
        n += 1;
    }
    Event::Shutdown.emit();
    Ok(())
}
