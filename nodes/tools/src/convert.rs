//! Messages -> the tool frame model (feature `msgs`): grids from `nav_msgs/OccupancyGrid`
//! and a [`Frame`] from the four `agent_driver_msgs` world messages. Shared by the
//! adapters (validation) and the tool-server (frame assembly).

use std::collections::BTreeMap;

use agent_driver_interfaces::agent_driver_msgs::msg::{
    WorldDetections, WorldMap, WorldOccupancy, WorldPredictions,
};
use agent_driver_interfaces::geometry_msgs::msg::Quaternion;
use agent_driver_interfaces::nav_msgs::msg::{MapMetaData, OccupancyGrid};

use crate::frame::{Frame, MapLayers, Mode, Object, OccupancyForecast, Prediction, Vec2};
use crate::grid::{Grid, GridError, GridMeta};

/// Largest grid side accepted, cells (a 200 x 200 BEV grid is the usual).
pub const MAX_GRID_SIDE: usize = 4096;

/// Heading (rotation about z) of a quaternion; `None` if it is not finite or not normalisable.
pub fn yaw_of(q: &Quaternion) -> Option<f64> {
    let n = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
    if !n.is_finite() || n < 1e-9 {
        return None;
    }
    let (x, y, z, w) = (q.x / n, q.y / n, q.z / n, q.w / n);
    Some((2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z)))
}

/// Grid geometry from `nav_msgs/MapMetaData`, checked.
pub fn grid_meta_of(info: &MapMetaData) -> Result<GridMeta, GridError> {
    let (w, h) = (info.width as usize, info.height as usize);
    if w == 0 || h == 0 || w > MAX_GRID_SIDE || h > MAX_GRID_SIDE {
        return Err(GridError::BadMeta(format!(
            "size {w} x {h} is not in 1..={MAX_GRID_SIDE}"
        )));
    }
    let res = f64::from(info.resolution);
    if !(res.is_finite() && res > 1e-3 && res <= 100.0) {
        return Err(GridError::BadMeta(format!(
            "resolution {res} is not in (0.001, 100]"
        )));
    }
    let yaw = yaw_of(&info.origin.orientation)
        .ok_or_else(|| GridError::BadMeta("origin orientation is not a valid quaternion".into()))?;
    let o = &info.origin.position;
    if !(o.x.is_finite() && o.y.is_finite()) {
        return Err(GridError::BadMeta("origin position is not finite".into()));
    }
    Ok(GridMeta {
        resolution: res,
        width: w,
        height: h,
        origin: Vec2::new(o.x, o.y),
        origin_yaw: yaw,
    })
}

/// A probability grid from a percent `nav_msgs/OccupancyGrid` (values above 100 clamp to 1).
pub fn grid_of(g: &OccupancyGrid) -> Result<Grid, GridError> {
    Grid::from_percent(grid_meta_of(&g.info)?, &g.data)
}

/// The tool frame of one stamp from whichever world messages have arrived. Parts that do
/// not convert are left out and named in the returned problems.
pub fn frame_from_world(
    detections: Option<&WorldDetections>,
    predictions: Option<&WorldPredictions>,
    occupancy: Option<&WorldOccupancy>,
    map: Option<&WorldMap>,
) -> (Frame, Vec<String>) {
    let mut problems = Vec::new();
    let objects = detections.map(|d| {
        d.objects
            .iter()
            .map(|o| Object {
                id: o.id,
                category: o.category.clone(),
                position: Vec2::new(o.position.x, o.position.y),
                yaw: o.yaw,
                length: o.dimensions.x,
                width: o.dimensions.y,
                velocity: Vec2::new(o.velocity.x, o.velocity.y),
            })
            .collect()
    });
    let predictions = predictions.map(|p| {
        p.objects
            .iter()
            .map(|o| Prediction {
                object_id: o.object_id,
                category: o.category.clone(),
                position: Vec2::new(o.position.x, o.position.y),
                modes: o
                    .modes
                    .iter()
                    .map(|m| Mode {
                        confidence: f64::from(m.confidence),
                        time_step: f64::from(m.time_step),
                        waypoints: m.waypoints.iter().map(|w| Vec2::new(w.x, w.y)).collect(),
                    })
                    .collect(),
            })
            .collect()
    });
    let occupancy = occupancy.map(|o| {
        let mut f = OccupancyForecast::default();
        for (i, g) in o.frames.iter().enumerate() {
            let Some(t) = o.frame_times.get(i) else {
                problems.push(format!("occupancy frame {i} has no time"));
                continue;
            };
            match grid_of(g) {
                Ok(grid) => {
                    f.times.push(f64::from(*t));
                    f.grids.push(grid);
                }
                Err(e) => problems.push(format!("occupancy frame {i}: {e}")),
            }
        }
        f
    });
    let map = map.map(|m| {
        let mut layers = BTreeMap::new();
        for l in &m.layers {
            match grid_of(&l.grid) {
                Ok(g) => {
                    layers.insert(l.name.clone(), g);
                }
                Err(e) => problems.push(format!("map layer {}: {e}", l.name)),
            }
        }
        MapLayers { layers }
    });
    (
        Frame {
            objects,
            predictions,
            occupancy,
            map,
        },
        problems,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use agent_driver_interfaces::agent_driver_msgs::msg::{MapLayer, WorldObject};

    fn occ_grid(w: u32, h: u32, data: Vec<i8>) -> OccupancyGrid {
        let mut g = OccupancyGrid::default();
        g.info.resolution = 0.5;
        g.info.width = w;
        g.info.height = h;
        g.info.origin.position.x = -50.0;
        g.info.origin.position.y = -50.0;
        g.data = data;
        g
    }

    #[test]
    fn yaw_from_quaternion() {
        let q = Quaternion {
            x: 0.0,
            y: 0.0,
            z: (0.3f64).sin(),
            w: (0.3f64).cos(),
        };
        assert!((yaw_of(&q).unwrap() - 0.6).abs() < 1e-12);
        assert_eq!(
            yaw_of(&Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 0.0
            }),
            None
        );
    }

    #[test]
    fn grid_checks() {
        assert!(grid_of(&occ_grid(2, 2, vec![0, 50, 100, -1])).is_ok());
        assert!(matches!(
            grid_of(&occ_grid(2, 2, vec![0; 3])),
            Err(GridError::LengthMismatch { .. })
        ));
        assert!(matches!(
            grid_of(&occ_grid(0, 2, vec![])),
            Err(GridError::BadMeta(_))
        ));
        let mut g = occ_grid(1, 1, vec![0]);
        g.info.resolution = f32::NAN;
        assert!(grid_of(&g).is_err());
    }

    #[test]
    fn frame_from_world_messages() {
        let mut det = WorldDetections::default();
        let mut o = WorldObject {
            id: 4,
            category: "car".into(),
            ..WorldObject::default()
        };
        o.position.x = 8.0;
        o.dimensions.x = 4.5;
        o.dimensions.y = 1.9;
        det.objects.push(o);
        let mut map = WorldMap::default();
        map.layers.push(MapLayer {
            name: "drivable".into(),
            grid: occ_grid(2, 2, vec![100; 4]),
        });
        map.layers.push(MapLayer {
            name: "boundary".into(),
            grid: occ_grid(2, 2, vec![0; 3]),
        });
        let (f, problems) = frame_from_world(Some(&det), None, None, Some(&map));
        assert_eq!(f.object(4).unwrap().length, 4.5);
        assert!(f.predictions.is_none());
        assert_eq!(f.map.as_ref().unwrap().layers.len(), 1);
        assert_eq!(
            problems,
            vec!["map layer boundary: grid has 3 cells but its metadata says 2 x 2".to_string()]
        );
    }
}
