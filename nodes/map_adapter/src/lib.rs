//! map_adapter logic: `agent_driver_msgs/BevMap` -> `agent_driver_msgs/WorldMap` with the
//! layers drivable, lane_divider, ped_crossing and boundary; a missing layer is reported
//! in `missing_layers`, never invented; bad layers are dropped with a counted reason.

pub mod params;
pub use params::MapAdapterParams;

use std::collections::BTreeMap;

use agent_driver_interfaces::agent_driver_msgs::msg::{BevMap, WorldMap};
use agent_driver_tools::convert::grid_of;
use agent_driver_tools::frame::layer;
use agent_driver_tools::grid::GridError;

/// Why items were dropped, with counts.
pub type Drops = BTreeMap<&'static str, u64>;

/// Frames in which a map may arrive.
pub const EGO_FRAMES: [&str; 3] = ["base_link", "ego", "lidar_top"];

/// Maps accepted aliases to the layer names the tools use.
pub fn canonical_layer(name: &str) -> Option<&'static str> {
    match name {
        "drivable" | "drivable_area" => Some(layer::DRIVABLE),
        "lane_divider" | "divider" => Some(layer::LANE_DIVIDER),
        "ped_crossing" | "pedestrian_crossing" => Some(layer::PED_CROSSING),
        "boundary" | "road_boundary" | "shoulder" => Some(layer::BOUNDARY),
        _ => None,
    }
}

/// Normalises one BEV map.
pub fn normalise(msg: &BevMap) -> (WorldMap, Drops) {
    let mut drops = Drops::new();
    let mut out = WorldMap {
        header: msg.header.clone(),
        ..WorldMap::default()
    };
    out.header.frame_id = "base_link".into();
    if !EGO_FRAMES.contains(&msg.header.frame_id.as_str()) {
        *drops.entry("unknown_frame").or_default() += msg.layers.len() as u64;
    } else {
        for l in &msg.layers {
            let Some(name) = canonical_layer(&l.name) else {
                *drops.entry("unknown_layer").or_default() += 1;
                continue;
            };
            if out.layers.iter().any(|x| x.name == name) {
                *drops.entry("duplicate_layer").or_default() += 1;
                continue;
            }
            match grid_of(&l.grid) {
                Err(GridError::LengthMismatch { .. }) => {
                    *drops.entry("grid_length_mismatch").or_default() += 1
                }
                Err(GridError::BadMeta(_)) => *drops.entry("bad_grid_meta").or_default() += 1,
                Ok(_) => {
                    let mut kept = l.clone();
                    kept.name = name.into();
                    out.layers.push(kept);
                }
            }
        }
    }
    out.missing_layers = layer::ALL
        .iter()
        .filter(|n| !out.layers.iter().any(|l| l.name == **n))
        .map(|n| n.to_string())
        .collect();
    (out, drops)
}

#[cfg(test)]
mod tests {
    use super::*;
    use agent_driver_interfaces::agent_driver_msgs::msg::MapLayer;
    use agent_driver_interfaces::nav_msgs::msg::OccupancyGrid;

    fn layer_of(name: &str, n: usize) -> MapLayer {
        let mut g = OccupancyGrid::default();
        g.info.resolution = 0.5;
        g.info.width = 2;
        g.info.height = 2;
        g.data = vec![100; n];
        MapLayer {
            name: name.into(),
            grid: g,
        }
    }

    #[test]
    fn missing_layers_are_reported_not_invented() {
        let mut m = BevMap::default();
        m.header.frame_id = "base_link".into();
        m.header.stamp.nanosec = 5;
        m.layers = vec![
            layer_of("drivable", 4),
            layer_of("divider", 4),
            layer_of("boundary", 3),
            layer_of("trees", 4),
        ];
        let (out, drops) = normalise(&m);
        assert_eq!(out.header.stamp.nanosec, 5);
        let names: Vec<_> = out.layers.iter().map(|l| l.name.as_str()).collect();
        assert_eq!(names, vec!["drivable", "lane_divider"]);
        assert_eq!(
            out.missing_layers,
            vec!["ped_crossing".to_string(), "boundary".to_string()]
        );
        assert_eq!(drops.get("grid_length_mismatch"), Some(&1));
        assert_eq!(drops.get("unknown_layer"), Some(&1));
    }
}
