//! CallTool round trip over DDS against a running `tool_server` (a figure, not a test).
//!
//! Publishes `--frames` full world frames (50 objects with 3 modes of 12 waypoints,
//! 5 occupancy grids and 4 map layers of 200 x 200 cells) on `/agent_driver/world/*`,
//! waits until tool_server holds the newest, then times `--calls` CallTool requests per
//! function on it and prints one JSON line per function (microseconds: p50, p99, min,
//! max). Run both inside `../shared/tools/netns-run` (see `tests/bench/run_bench.sh`):
//!
//! ```sh
//! tool_server &
//! cargo run --release -p agent_driver_tool_server --example calltool_rtt -- --calls 500
//! ```

use std::time::{Duration, Instant};

use agent_driver_interfaces::agent_driver_msgs::msg::{
    MapLayer, PredictedMode, WorldDetections, WorldMap, WorldObject, WorldOccupancy,
    WorldPrediction, WorldPredictions,
};
use agent_driver_interfaces::agent_driver_msgs::srv::{CallTool, CallToolRequest};
use agent_driver_interfaces::builtin_interfaces::msg::Time;
use agent_driver_interfaces::geometry_msgs::msg::Point;
use agent_driver_interfaces::nav_msgs::msg::OccupancyGrid;
use agent_driver_interfaces::std_msgs::msg::Header;
use agent_driver_runtime::{qos, RosArgs, RosNode};
use anyhow::{bail, Context as _};

/// The functions timed, with their arguments (text frame). The first is not a function:
/// its answer (ok = false, no frame read) is the DDS round trip with next to no work.
const CASES: &[(&str, &str)] = &[
    ("no_such_function", "{}"),
    ("get_leading_object_detection", "{}"),
    ("get_front_object_detections", "{}"),
    (
        "get_occupancy_at_locations_for_timestep",
        r#"{"locations": [[0.5, 8], [0, 13], [-3, 4], [2, 20]], "timestep": 2}"#,
    ),
    (
        "check_collision_for_planned_trajectory",
        r#"{"trajectory": [[0, 2], [0, 4], [0, 6], [0, 8], [0, 10], [0, 12]]}"#,
    ),
    (
        "get_drivable_at_locations",
        r#"{"locations": [[0, 10], [8, 10], [-2, 5], [1, 1]]}"#,
    ),
];

struct Opts {
    calls: usize,
    frames: usize,
    first_stamp: i32,
}

fn opts() -> anyhow::Result<Opts> {
    let mut o = Opts {
        calls: 300,
        frames: 25,
        first_stamp: 1000,
    };
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut num = |name: &str| -> anyhow::Result<usize> {
            it.next()
                .with_context(|| format!("{name} needs a value"))?
                .parse()
                .with_context(|| format!("{name} needs a number"))
        };
        match a.as_str() {
            "--calls" => o.calls = num("--calls")?.max(1),
            "--frames" => o.frames = num("--frames")?.max(1),
            "--first-stamp" => o.first_stamp = num("--first-stamp")? as i32,
            "--ros-args" => break,
            other => {
                bail!("unknown argument {other} (use --calls N, --frames N, --first-stamp SEC)")
            }
        }
    }
    Ok(o)
}

fn header(sec: i32) -> Header {
    Header {
        stamp: Time { sec, nanosec: 0 },
        frame_id: "base_link".into(),
    }
}

fn point(x: f64, y: f64) -> Point {
    Point { x, y, z: 0.0 }
}

/// A 200 x 200 grid at 0.5 m centred on the ego with a pattern of occupied cells; every
/// cell is non-zero (5 %, below the occupied threshold), the largest a grid gets in memory.
fn grid(seed: usize) -> OccupancyGrid {
    let mut g = OccupancyGrid::default();
    g.info.width = 200;
    g.info.height = 200;
    g.info.resolution = 0.5;
    g.info.origin.position = point(-50.0, -50.0);
    g.info.origin.orientation.w = 1.0;
    g.data = (0..200 * 200)
        .map(|i: usize| if (i / 7 + seed) % 5 == 0 { 80 } else { 5 })
        .collect();
    g
}

fn world(sec: i32) -> (WorldDetections, WorldPredictions, WorldOccupancy, WorldMap) {
    let pos = |i: usize| point(-20.0 + (i % 10) as f64 * 5.0, -12.0 + (i / 10) as f64 * 6.0);
    let objects = (0..50)
        .map(|i| {
            let mut o = WorldObject {
                id: i as u32,
                category: "car".into(),
                existence_probability: 0.9,
                position: pos(i),
                ..WorldObject::default()
            };
            o.dimensions.x = 4.5;
            o.dimensions.y = 1.9;
            o.dimensions.z = 1.5;
            o.velocity.x = 3.0;
            o
        })
        .collect();
    let predictions = (0..50)
        .map(|i| WorldPrediction {
            object_id: i as u32,
            category: "car".into(),
            position: pos(i),
            modes: (0..3)
                .map(|m| PredictedMode {
                    confidence: 0.6 - 0.2 * m as f32,
                    time_step: 0.5,
                    waypoints: (1..=12)
                        .map(|k| point(pos(i).x + 1.5 * k as f64, pos(i).y + 0.3 * m as f64))
                        .collect(),
                })
                .collect(),
        })
        .collect();
    (
        WorldDetections {
            header: header(sec),
            objects,
            dropped: 0,
        },
        WorldPredictions {
            header: header(sec),
            objects: predictions,
            dropped: 0,
        },
        WorldOccupancy {
            header: header(sec),
            frame_times: vec![0.0, 0.5, 1.0, 1.5, 2.0],
            frames: (0..5).map(grid).collect(),
        },
        WorldMap {
            header: header(sec),
            layers: ["drivable", "lane_divider", "ped_crossing", "boundary"]
                .iter()
                .enumerate()
                .map(|(i, n)| MapLayer {
                    name: (*n).into(),
                    grid: grid(i),
                })
                .collect(),
            missing_layers: Vec::new(),
        },
    )
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i]
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let o = opts()?;
    let (ros_args, _) = RosArgs::from_env().context("bad command line")?;
    let node = RosNode::builder("calltool_rtt")
        .args(ros_args)
        .build()
        .context("cannot start the client node")?;
    let det =
        node.publisher::<WorldDetections>("/agent_driver/world/detections", qos::default())?;
    let pred =
        node.publisher::<WorldPredictions>("/agent_driver/world/predictions", qos::default())?;
    let occ = node.publisher::<WorldOccupancy>("/agent_driver/world/occupancy", qos::default())?;
    let map = node.publisher::<WorldMap>("/agent_driver/world/map", qos::default())?;
    for ok in [
        det.wait_for_subscribers(1, Duration::from_secs(20)).await,
        pred.wait_for_subscribers(1, Duration::from_secs(20)).await,
        occ.wait_for_subscribers(1, Duration::from_secs(20)).await,
        map.wait_for_subscribers(1, Duration::from_secs(20)).await,
    ] {
        if !ok {
            bail!("tool_server did not subscribe to the world topics within 20 s");
        }
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let client = node.service_client::<CallTool>("/agent_driver/call_tool")?;
    client.wait_for_service(Duration::from_secs(20)).await?;

    let newest = o.first_stamp + o.frames as i32 - 1;
    let t_pub = Instant::now();
    for i in 0..o.frames {
        let (d, p, g, m) = world(o.first_stamp + i as i32);
        det.publish(d).await?;
        pred.publish(p).await?;
        // pace the large messages: an unpaced burst overflows the UDP buffers
        occ.publish(g).await?;
        tokio::time::sleep(Duration::from_millis(30)).await;
        map.publish(m).await?;
        tokio::time::sleep(Duration::from_millis(30)).await;
    }
    eprintln!(
        "published {} frames in {:.2} s",
        o.frames,
        t_pub.elapsed().as_secs_f64()
    );
    let request = |function: &str, args: &str| CallToolRequest {
        frame_stamp: Time {
            sec: newest,
            nanosec: 0,
        },
        function_name: function.into(),
        arguments_json: args.into(),
    };
    // every part of the newest frame held (tool_server waits for missing parts)
    for probe in [
        "get_all_object_detections",
        "get_all_future_trajectories",
        "get_current_shoulder",
    ] {
        let r = client
            .call(request(probe, "{}"), Duration::from_secs(10))
            .await?;
        if !r.ok || r.text.contains("available for this frame") {
            bail!(
                "frame {newest} not complete in tool_server: {probe}: {} {}",
                r.text,
                r.error
            );
        }
    }
    for (function, args) in CASES {
        let req = request(function, args);
        let expect_ok = *function != "no_such_function";
        let first = client.call(req.clone(), Duration::from_secs(5)).await?;
        if first.ok != expect_ok {
            bail!("{function}: ok = {}: {}", first.ok, first.error);
        }
        for _ in 0..20 {
            client.call(req.clone(), Duration::from_secs(5)).await?;
        }
        let mut us = Vec::with_capacity(o.calls);
        for _ in 0..o.calls {
            let t = Instant::now();
            let r = client.call(req.clone(), Duration::from_secs(5)).await?;
            us.push(t.elapsed().as_secs_f64() * 1e6);
            if r.ok != expect_ok {
                bail!("{function}: ok = {}: {}", r.ok, r.error);
            }
        }
        us.sort_by(f64::total_cmp);
        println!(
            "{}",
            serde_json::json!({
                "function": function,
                "calls": o.calls,
                "p50_us": percentile(&us, 0.5).round(),
                "p99_us": percentile(&us, 0.99).round(),
                "min_us": us[0].round(),
                "max_us": us[us.len() - 1].round(),
                "answer_bytes": first.text.len() + first.result_json.len() + first.error.len(),
            })
        );
    }
    Ok(())
}
