//! `planner` executable (wiring comes next).

fn main() {}
