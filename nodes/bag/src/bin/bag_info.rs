//! `bag_info BAG`: prints what `ros2 bag info` prints for a bag directory or `.mcap` file.
//!
//! Exits 0 for an intact bag, 2 when the bag is damaged (what could be read is still
//! printed), 1 when it cannot be opened at all.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// Summarise a rosbag2 bag (MCAP or sqlite3 storage).
#[derive(Parser)]
#[command(version, about)]
struct Args {
    /// Bag directory, .mcap or .db3 file.
    bag: PathBuf,
}

fn main() -> ExitCode {
    let args = Args::parse();
    match agent_driver_bag::bag_info(&args.bag) {
        Ok(info) => {
            print!("{info}");
            if info.damage.is_empty() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(2)
            }
        }
        Err(e) => {
            eprintln!("error: {:#}", anyhow::Error::from(e));
            ExitCode::from(1)
        }
    }
}
