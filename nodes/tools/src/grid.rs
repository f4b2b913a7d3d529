//! Grid indexing, in one place: metres in `base_link` <-> cells of a BEV grid described
//! like `nav_msgs/MapMetaData` (origin = pose of the outer corner of cell (0, 0), row-major,
//! column along the grid's x axis, row along its y axis).

use serde::Serialize;
use thiserror::Error;

use crate::frame::Vec2;

/// Geometry of a grid, as `nav_msgs/MapMetaData` carries it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct GridMeta {
    /// Cell edge, metres.
    pub resolution: f64,
    /// Columns (cells along the grid x axis).
    pub width: usize,
    /// Rows (cells along the grid y axis).
    pub height: usize,
    /// Corner of cell (0, 0) in base_link.
    pub origin: Vec2,
    /// Rotation of the grid axes against base_link, radians.
    pub origin_yaw: f64,
}

impl GridMeta {
    /// The reference data's grid: 200 x 200 cells of 0.5 m covering +-50 m around the ego.
    pub fn reference() -> GridMeta {
        GridMeta {
            resolution: 0.5,
            width: 200,
            height: 200,
            origin: Vec2::new(-50.0, -50.0),
            origin_yaw: 0.0,
        }
    }

    /// Cell (col, row) holding point `p`, or `None` outside the grid.
    ///
    /// `offset_cells` is added to both fractional indices before flooring: 0 is the
    /// geometric mapping, 0.5 reproduces the reference code's one-cell-off mapping.
    pub fn cell_of(&self, p: Vec2, offset_cells: f64) -> Option<(usize, usize)> {
        if !p.is_finite() {
            return None;
        }
        let dx = p.x - self.origin.x;
        let dy = p.y - self.origin.y;
        let (gx, gy) = if self.origin_yaw == 0.0 {
            (dx, dy)
        } else {
            let (s, c) = self.origin_yaw.sin_cos();
            (c * dx + s * dy, -s * dx + c * dy)
        };
        let col = (gx / self.resolution + offset_cells).floor();
        let row = (gy / self.resolution + offset_cells).floor();
        if col < 0.0 || row < 0.0 || col >= self.width as f64 || row >= self.height as f64 {
            return None;
        }
        Some((col as usize, row as usize))
    }

    /// Centre of cell (col, row) in base_link.
    pub fn centre_of(&self, col: usize, row: usize) -> Vec2 {
        let gx = (col as f64 + 0.5) * self.resolution;
        let gy = (row as f64 + 0.5) * self.resolution;
        if self.origin_yaw == 0.0 {
            return Vec2::new(self.origin.x + gx, self.origin.y + gy);
        }
        let (s, c) = self.origin_yaw.sin_cos();
        Vec2::new(
            self.origin.x + c * gx - s * gy,
            self.origin.y + s * gx + c * gy,
        )
    }
}

/// Why a grid could not be built.
#[derive(Debug, Error, PartialEq)]
pub enum GridError {
    /// Data length differs from width x height.
    #[error("grid has {len} cells but its metadata says {width} x {height}")]
    LengthMismatch {
        /// cells in the data
        len: usize,
        /// metadata width
        width: usize,
        /// metadata height
        height: usize,
    },
    /// Resolution not a finite positive number, or origin not finite.
    #[error("grid metadata is not usable: {0}")]
    BadMeta(String),
}

/// A probability grid: value in 0..1 per cell, NaN where unknown.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    meta: GridMeta,
    data: Vec<f32>,
    /// Indices of cells with a value > 0, so sparse searches need not scan every cell.
    nonzero: Vec<u32>,
}

impl Grid {
    /// A grid from its metadata and row-major values, checked against each other.
    pub fn new(meta: GridMeta, data: Vec<f32>) -> Result<Grid, GridError> {
        if !(meta.resolution.is_finite() && meta.resolution > 0.0) {
            return Err(GridError::BadMeta(format!(
                "resolution {} is not a positive number",
                meta.resolution
            )));
        }
        if !(meta.origin.is_finite() && meta.origin_yaw.is_finite()) {
            return Err(GridError::BadMeta("origin is not finite".into()));
        }
        if meta.width.checked_mul(meta.height) != Some(data.len()) || data.len() > u32::MAX as usize
        {
            return Err(GridError::LengthMismatch {
                len: data.len(),
                width: meta.width,
                height: meta.height,
            });
        }
        let nonzero = data
            .iter()
            .enumerate()
            .filter(|(_, v)| **v > 0.0)
            .map(|(i, _)| i as u32)
            .collect();
        Ok(Grid {
            meta,
            data,
            nonzero,
        })
    }

    /// A grid from `nav_msgs/OccupancyGrid`-style percent values (0..100, -1 = unknown).
    pub fn from_percent(meta: GridMeta, data: &[i8]) -> Result<Grid, GridError> {
        let values = data
            .iter()
            .map(|v| {
                if *v < 0 {
                    f32::NAN
                } else {
                    f32::from(*v).min(100.0) / 100.0
                }
            })
            .collect();
        Grid::new(meta, values)
    }

    /// The grid's geometry.
    pub fn meta(&self) -> &GridMeta {
        &self.meta
    }

    /// Value of cell (col, row); NaN where unknown.
    pub fn at_cell(&self, col: usize, row: usize) -> f32 {
        self.data[row * self.meta.width + col]
    }

    /// Value at point `p`, or `None` outside the grid.
    pub fn at(&self, p: Vec2, offset_cells: f64) -> Option<f32> {
        let (c, r) = self.meta.cell_of(p, offset_cells)?;
        Some(self.at_cell(c, r))
    }

    /// Cells (col, row) with a value above `threshold` (for `threshold >= 0`).
    pub fn cells_above(&self, threshold: f32) -> impl Iterator<Item = (usize, usize)> + '_ {
        let w = self.meta.width;
        self.nonzero
            .iter()
            .map(|i| *i as usize)
            .filter(move |i| self.data[*i] > threshold)
            .map(move |i| (i % w, i / w))
    }

    /// Heap size in bytes.
    pub fn approx_bytes(&self) -> usize {
        4 * (self.data.len() + self.nonzero.len()) + std::mem::size_of::<Grid>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_boundaries_of_the_reference_grid() {
        let m = GridMeta::reference();
        // x = -50 is the corner of cell 0; just below is outside.
        assert_eq!(m.cell_of(Vec2::new(-50.0, -50.0), 0.0), Some((0, 0)));
        assert_eq!(m.cell_of(Vec2::new(-50.001, 0.0), 0.0), None);
        // cell 100 starts at 0.0, cell 99 ends just below it.
        assert_eq!(m.cell_of(Vec2::new(0.0, 0.0), 0.0), Some((100, 100)));
        assert_eq!(m.cell_of(Vec2::new(-0.001, 0.499), 0.0), Some((99, 100)));
        assert_eq!(m.cell_of(Vec2::new(0.5, 0.0), 0.0), Some((101, 100)));
        // +50 belongs to no cell (half-open).
        assert_eq!(m.cell_of(Vec2::new(50.0, 0.0), 0.0), None);
        assert_eq!(m.cell_of(Vec2::new(49.999, 0.0), 0.0), Some((199, 100)));
        // the reference's half-cell offset moves 0.25 m into the next cell
        assert_eq!(m.cell_of(Vec2::new(0.25, 0.0), 0.5), Some((101, 100)));
        assert_eq!(m.cell_of(Vec2::new(0.24, 0.0), 0.5), Some((100, 100)));
        assert_eq!(m.cell_of(Vec2::new(f64::NAN, 0.0), 0.0), None);
    }

    #[test]
    fn centre_maps_back_to_its_cell() {
        let m = GridMeta::reference();
        let c = m.centre_of(100, 37);
        assert_eq!(c, Vec2::new(0.25, -31.25));
        assert_eq!(m.cell_of(c, 0.0), Some((100, 37)));
    }

    #[test]
    fn rotated_grid_indexes_in_its_own_axes() {
        let m = GridMeta {
            resolution: 1.0,
            width: 4,
            height: 2,
            origin: Vec2::new(0.0, 0.0),
            origin_yaw: std::f64::consts::FRAC_PI_2,
        };
        // grid x axis points along base_link +y
        assert_eq!(m.cell_of(Vec2::new(-0.5, 3.5), 0.0), Some((3, 0)));
        let c = m.centre_of(3, 0);
        assert!((c.x + 0.5).abs() < 1e-12 && (c.y - 3.5).abs() < 1e-12);
    }

    #[test]
    fn metadata_must_match_data() {
        let m = GridMeta::reference();
        assert_eq!(
            Grid::new(m, vec![0.0; 10]),
            Err(GridError::LengthMismatch {
                len: 10,
                width: 200,
                height: 200
            })
        );
        let bad = GridMeta {
            resolution: 0.0,
            ..m
        };
        assert!(matches!(
            Grid::new(bad, vec![0.0; 40000]),
            Err(GridError::BadMeta(_))
        ));
        let g = Grid::from_percent(
            GridMeta {
                width: 2,
                height: 1,
                ..m
            },
            &[-1, 55],
        )
        .unwrap();
        assert!(g.at_cell(0, 0).is_nan());
        assert!((g.at_cell(1, 0) - 0.55).abs() < 1e-6);
        assert_eq!(g.cells_above(0.5).collect::<Vec<_>>(), vec![(1, 0)]);
    }
}
