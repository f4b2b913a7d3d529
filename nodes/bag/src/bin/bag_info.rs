//! `bag_info BAG`: prints what `ros2 bag info` prints for a bag directory or `.mcap` file.
//!
//! Exits 0 for an intact bag, 2 when the bag is damaged (what could be read is still
//! printed), 1 when it cannot be opened at all. One positional argument, so no argument
//! parser: the library stays free of CLI dependencies.

use std::error::Error;
use std::path::PathBuf;
use std::process::ExitCode;

const USAGE: &str = "Summarise a rosbag2 bag (MCAP or sqlite3 storage).

Usage: bag_info <BAG>

Arguments:
  <BAG>  Bag directory, .mcap or .db3 file

Options:
  -h, --help     Print help
  -V, --version  Print version";

/// The bag argument, or the exit for `--help`, `--version` and usage errors.
fn parse(args: &[String]) -> Result<PathBuf, ExitCode> {
    match args {
        [a] if a == "-h" || a == "--help" => {
            println!("{USAGE}");
            Err(ExitCode::SUCCESS)
        }
        [a] if a == "-V" || a == "--version" => {
            println!("bag_info {}", env!("CARGO_PKG_VERSION"));
            Err(ExitCode::SUCCESS)
        }
        [a] if !a.starts_with('-') || a == "-" => Ok(PathBuf::from(a)),
        _ => {
            eprintln!("error: expected one argument, the bag\n\n{USAGE}");
            Err(ExitCode::from(2))
        }
    }
}

/// The error and its causes, `outer: inner: ...`.
fn chain(e: &dyn Error) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        text.push_str(": ");
        text.push_str(&s.to_string());
        source = s.source();
    }
    text
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let bag = match parse(&args) {
        Ok(b) => b,
        Err(code) => return code,
    };
    match agent_driver_bag::bag_info(&bag) {
        Ok(info) => {
            print!("{info}");
            if info.damage.is_empty() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(2)
            }
        }
        Err(e) => {
            eprintln!("error: {}", chain(&e));
            ExitCode::from(1)
        }
    }
}
