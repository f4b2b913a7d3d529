//! Test messages written by hand in CDR (not by our encoder), shared by the bag tests.
#![allow(dead_code)] // each test binary uses its own part

/// CDR of std_msgs/String.
pub fn string_cdr(text: &str) -> Vec<u8> {
    let mut out = vec![0, 1, 0, 0];
    out.extend(((text.len() + 1) as u32).to_le_bytes());
    out.extend(text.as_bytes());
    out.push(0);
    out
}

/// CDR of geometry_msgs/Point.
pub fn point_cdr(x: f64, y: f64, z: f64) -> Vec<u8> {
    let mut out = vec![0, 1, 0, 0];
    for v in [x, y, z] {
        out.extend(v.to_le_bytes());
    }
    out
}
