//! occupancy_adapter logic: `agent_driver_msgs/OccupancyForecast` -> the normalised
//! `agent_driver_msgs/WorldOccupancy`, keeping `header.stamp`, dropping bad frames with a
//! counted reason.

pub mod params;
pub use params::OccupancyAdapterParams;

use std::collections::BTreeMap;

use agent_driver_interfaces::agent_driver_msgs::msg::{OccupancyForecast, WorldOccupancy};
use agent_driver_tools::convert::grid_of;
use agent_driver_tools::grid::GridError;

/// Why items were dropped, with counts.
pub type Drops = BTreeMap<&'static str, u64>;

/// Frames in which a forecast may arrive (the ego frame and its aliases).
pub const EGO_FRAMES: [&str; 3] = ["base_link", "ego", "lidar_top"];

/// Normalises one forecast. Frames with bad grids or times are dropped; an input in an
/// unknown frame is dropped whole (its frames counted under `unknown_frame`).
pub fn normalise(msg: &OccupancyForecast) -> (WorldOccupancy, Drops) {
    let mut drops = Drops::new();
    let mut out = WorldOccupancy {
        header: msg.header.clone(),
        ..WorldOccupancy::default()
    };
    out.header.frame_id = "base_link".into();
    if !EGO_FRAMES.contains(&msg.header.frame_id.as_str()) {
        *drops.entry("unknown_frame").or_default() += msg.frames.len() as u64;
        return (out, drops);
    }
    let mut last_t = f32::NEG_INFINITY;
    for (i, g) in msg.frames.iter().enumerate() {
        let reason = match msg.frame_times.get(i) {
            None => Some("no_time"),
            Some(t) if !t.is_finite() || *t < 0.0 || *t > 60.0 => Some("bad_time"),
            Some(t) if *t <= last_t => Some("time_not_ascending"),
            Some(_) => match grid_of(g) {
                Err(GridError::LengthMismatch { .. }) => Some("grid_length_mismatch"),
                Err(GridError::BadMeta(_)) => Some("bad_grid_meta"),
                Ok(_) => None,
            },
        };
        match reason {
            Some(r) => *drops.entry(r).or_default() += 1,
            None => {
                last_t = msg.frame_times[i];
                out.frame_times.push(last_t);
                out.frames.push(g.clone());
            }
        }
    }
    (out, drops)
}

#[cfg(test)]
mod tests {
    use super::*;
    use agent_driver_interfaces::nav_msgs::msg::OccupancyGrid;

    fn grid(n: usize) -> OccupancyGrid {
        let mut g = OccupancyGrid::default();
        g.info.resolution = 0.5;
        g.info.width = 2;
        g.info.height = 2;
        g.data = vec![0; n];
        g
    }

    #[test]
    fn keeps_good_frames_and_counts_bad_ones() {
        let mut m = OccupancyForecast::default();
        m.header.frame_id = "base_link".into();
        m.header.stamp.sec = 7;
        m.frame_times = vec![0.0, 0.5, f32::NAN, 0.5, 1.5];
        m.frames = vec![grid(4), grid(4), grid(4), grid(4), grid(3), grid(4)];
        let (out, drops) = normalise(&m);
        assert_eq!(out.header.stamp.sec, 7);
        assert_eq!(out.frame_times, vec![0.0, 0.5]);
        assert_eq!(out.frames.len(), 2);
        let want: Drops = [
            ("bad_time", 1),
            ("time_not_ascending", 1),
            ("grid_length_mismatch", 1),
            ("no_time", 1),
        ]
        .into_iter()
        .collect();
        assert_eq!(drops, want);
    }

    #[test]
    fn unknown_frame_drops_all() {
        let mut m = OccupancyForecast::default();
        m.header.frame_id = "camera".into();
        m.frame_times = vec![0.0];
        m.frames = vec![grid(4)];
        let (out, drops) = normalise(&m);
        assert!(out.frames.is_empty());
        assert_eq!(drops.get("unknown_frame"), Some(&1));
    }
}
