//! Writes a small bag with known values, for the Python oracle tests in `tests/bags/`.
//!
//! `cargo run -p agent_driver_bag --example write_sample -- DIR [--compression zstd|lz4|none]
//! [--chunk-size BYTES]`
//!
//! The values are fixed so that the tests can check them after decoding with `rosbags` and
//! `mcap-ros2-support`. Messages are the generated `agent_driver_interfaces` types, written
//! with the typed API, so the schema text stored is each type's `DEFINITION` and a
//! field-order or schema mistake shows up as a decode failure in the oracles.

use std::path::PathBuf;

use agent_driver_bag::{BagWriter, ChunkCompression, Qos, WriterOptions};
use agent_driver_interfaces::agent_driver_msgs::msg::MissionGoal;
use agent_driver_interfaces::builtin_interfaces::msg::Time;
use agent_driver_interfaces::geometry_msgs::msg::{
    Point, Pose, PoseStamped, PoseWithCovariance, Quaternion, Twist, TwistWithCovariance, Vector3,
};
use agent_driver_interfaces::nav_msgs::msg::Odometry;
use agent_driver_interfaces::std_msgs::msg::{Header, String as StringMsg};

/// 2023-11-14T22:13:20Z, a round start time.
const T0: u64 = 1_700_000_000_000_000_000;
const HALF_SECOND: u64 = 500_000_000;

fn header(t: u64, frame_id: &str) -> Header {
    Header {
        stamp: Time {
            sec: (t / 1_000_000_000) as i32,
            nanosec: (t % 1_000_000_000) as u32,
        },
        frame_id: frame_id.to_string(),
    }
}

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let mut dir: Option<PathBuf> = None;
    let mut options = WriterOptions::default();
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--compression" => {
                options.compression = match args.next().as_deref() {
                    Some("zstd") => ChunkCompression::Zstd,
                    Some("lz4") => ChunkCompression::Lz4,
                    Some("none") => ChunkCompression::None,
                    other => anyhow::bail!("--compression zstd|lz4|none, got {other:?}"),
                }
            }
            "--chunk-size" => {
                options.chunk_size = args
                    .next()
                    .ok_or_else(|| anyhow::anyhow!("--chunk-size needs a value"))?
                    .parse()?
            }
            _ if dir.is_none() => dir = Some(PathBuf::from(arg)),
            other => anyhow::bail!("unexpected argument {other:?}"),
        }
    }
    let dir = dir.ok_or_else(|| {
        anyhow::anyhow!(
            "usage: write_sample DIR [--compression zstd|lz4|none] [--chunk-size BYTES]"
        )
    })?;

    let mut bag = BagWriter::create(&dir, options)?;
    let chatter = bag.add_typed_topic::<StringMsg>("/chatter", &[Qos::reliable(10)])?;
    let odom =
        bag.add_typed_topic::<Odometry>("/localization/kinematic_state", &[Qos::best_effort(5)])?;
    let goal_pose =
        bag.add_typed_topic::<PoseStamped>("/planning/goal_pose", &[Qos::transient_local(1)])?;
    let mission =
        bag.add_typed_topic::<MissionGoal>("/agent_driver/mission_goal", &[Qos::reliable(1)])?;

    // Frame i at T0 + i * 0.5 s. Odometry moves 5 m per frame along x with yaw 0.
    for i in 0..4u64 {
        let t = T0 + i * HALF_SECOND;
        bag.write_message(
            chatter,
            t,
            t,
            &StringMsg {
                data: format!("hello {i}"),
            },
        )?;
        let mut pose_cov = [0.0; 36];
        let mut twist_cov = [0.0; 36];
        for k in 0..36 {
            pose_cov[k] = k as f64 * 0.01 + i as f64;
            twist_cov[k] = -(k as f64);
        }
        bag.write_message(
            odom,
            t + 1_000,
            t,
            &Odometry {
                header: header(t, "map"),
                child_frame_id: "base_link".to_string(),
                pose: PoseWithCovariance {
                    pose: Pose {
                        position: Point {
                            x: 5.0 * i as f64,
                            y: -1.25,
                            z: 0.0,
                        },
                        orientation: Quaternion {
                            x: 0.0,
                            y: 0.0,
                            z: 0.0,
                            w: 1.0,
                        },
                    },
                    covariance: pose_cov,
                },
                twist: TwistWithCovariance {
                    twist: Twist {
                        linear: Vector3 {
                            x: 10.0,
                            y: 0.0,
                            z: 0.0,
                        },
                        angular: Vector3 {
                            x: 0.0,
                            y: 0.0,
                            z: 0.1 * i as f64,
                        },
                    },
                    covariance: twist_cov,
                },
            },
        )?;
        bag.write_message(
            mission,
            t + 2_000,
            t,
            &MissionGoal {
                header: header(t, "base_link"),
                command: (i % 3) as u8,
            },
        )?;
    }
    let t = T0 + 3 * HALF_SECOND;
    bag.write_message(
        goal_pose,
        t + 3_000,
        t,
        &PoseStamped {
            header: header(t, "map"),
            pose: Pose {
                position: Point {
                    x: 100.5,
                    y: -20.25,
                    z: 0.0,
                },
                orientation: Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: std::f64::consts::FRAC_1_SQRT_2,
                    w: std::f64::consts::FRAC_1_SQRT_2,
                },
            },
        },
    )?;
    let metadata = bag.finish()?;
    println!(
        "wrote {} messages to {}",
        metadata.rosbag2_bagfile_information.message_count,
        dir.display()
    );
    Ok(())
}
