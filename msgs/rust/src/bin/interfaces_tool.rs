//! Prints facts about the generated interface types as JSON lines, for the golden tests
//! that compare them with independent ROS 2 encoders (`rosbags`), and for debugging.
//!
//! ```text
//! interfaces_tool definitions          # {"type","dds_type","definition"} per type
//! interfaces_tool samples N            # {"type","k","value","cdr"} for k in 0..N
//! interfaces_tool decode < lines       # {"type","cdr"} in -> {"type","value"} or {"type","error"} out
//! interfaces_tool encode < lines       # {"type","value"} in -> {"type","cdr"} or {"type","error"} out
//! ```

use std::io::{BufRead, Write};

use agent_driver_interfaces::{dynamic, TYPES};
use serde_json::{json, Value};

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex(s: &str) -> Option<Vec<u8>> {
    if s.len() % 2 != 0 {
        return None;
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(s.get(i..i + 2)?, 16).ok())
        .collect()
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let result = match args.first().map(String::as_str) {
        Some("definitions") => TYPES.iter().try_for_each(|t| {
            writeln!(
                out,
                "{}",
                json!({"type": t.type_name, "dds_type": t.dds_type_name, "definition": t.definition})
            )
        }),
        Some("samples") => {
            let n: u32 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(5);
            TYPES.iter().try_for_each(|t| {
                (0..n).try_for_each(|k| {
                    let value = (t.vtable.sample_json)(k);
                    let line = match (t.vtable.json_to_cdr)(value.clone()) {
                        Ok(cdr) => json!({"type": t.type_name, "k": k, "value": value, "cdr": hex(&cdr)}),
                        Err(e) => json!({"type": t.type_name, "k": k, "error": e.to_string()}),
                    };
                    writeln!(out, "{line}")
                })
            })
        }
        Some(mode @ ("decode" | "encode")) => {
            let stdin = std::io::stdin();
            stdin.lock().lines().try_for_each(|line| {
                let line = line?;
                let req: Value = serde_json::from_str(&line).unwrap_or(Value::Null);
                let ty = req["type"].as_str().unwrap_or_default().to_string();
                let answer = if mode == "decode" {
                    match unhex(req["cdr"].as_str().unwrap_or_default()) {
                        Some(bytes) => match dynamic::cdr_to_json(&ty, &bytes) {
                            Ok(v) => json!({"type": ty, "value": v}),
                            Err(e) => json!({"type": ty, "error": e.to_string()}),
                        },
                        None => json!({"type": ty, "error": "cdr is not hex"}),
                    }
                } else {
                    match dynamic::json_to_cdr(&ty, req["value"].clone()) {
                        Ok(bytes) => json!({"type": ty, "cdr": hex(&bytes)}),
                        Err(e) => json!({"type": ty, "error": e.to_string()}),
                    }
                };
                writeln!(out, "{answer}")?;
                out.flush()
            })
        }
        _ => {
            eprintln!("usage: interfaces_tool definitions | samples N | decode | encode");
            std::process::exit(2);
        }
    };
    if let Err(e) = result {
        if e.kind() != std::io::ErrorKind::BrokenPipe {
            eprintln!("interfaces_tool: {e}");
            std::process::exit(1);
        }
    }
}
