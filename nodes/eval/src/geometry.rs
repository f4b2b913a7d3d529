//! The reference metric's grid arithmetic, and how our REP 103 grids map onto it.
//!
//! The reference (UniAD's `PlanningMetric`, used by Agent-Driver) works on a fixed
//! 200 x 200 grid of 0.5 m cells whose centres are at `-49.75 + 0.5 * index` on both axes.
//! Its ego box is rasterised once into absolute cell indices (rows along forward, columns
//! along the lateral axis); for a waypoint it adds `waypoint / 0.5` to those indices,
//! truncates to an integer and clips into `[0, 199]`. Everything here reproduces that
//! arithmetic in f64, then looks the chosen reference cell up in our grid by its centre.
//!
//! The two conventions differ in the sign of the lateral axis (ST-P3: positive to the left;
//! UniAD: positive to the right), which changes which way truncation rounds laterally, and
//! in which ground truth they read (ST-P3: vehicles and pedestrians; UniAD: vehicles only).

use std::sync::OnceLock;

use agent_driver_interfaces::nav_msgs::msg::{MapMetaData, OccupancyGrid};
use serde::Serialize;

use crate::EvalError;

/// Cells per side of the reference metric grid.
pub const REF_CELLS: i32 = 200;
/// Cell size of the reference metric grid (m).
pub const REF_RESOLUTION: f64 = 0.5;
/// Centre of reference cell 0 on either axis (m): `bx` in the reference.
pub const REF_FIRST_CENTRE: f64 = -49.75;
/// Ego box length (m), the reference's `H`.
pub const EGO_LENGTH: f64 = 4.084;
/// Ego box width (m), the reference's `W`.
pub const EGO_WIDTH: f64 = 1.85;
/// Forward shift of the ego box centre (m): the reference's LiDAR-to-centre offset.
pub const EGO_FORWARD_SHIFT: f64 = 0.5;
/// Waypoints per plan (0.5 s .. 3.0 s).
pub const STEPS: usize = 6;
/// Time between waypoints (s).
pub const DT: f64 = 0.5;

/// Six waypoints in `base_link` (REP 103: x forward, y left), metres, at 0.5 .. 3.0 s.
pub type Waypoints = [[f64; 2]; STEPS];

/// The two published ways to aggregate and to choose the ground-truth occupancy.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Convention {
    /// ST-P3: value at k s = mean over the steps up to k s; vehicles and pedestrians.
    Stp3,
    /// UniAD: value at k s = value at the step k s; vehicles only.
    Uniad,
}

impl Convention {
    /// Both conventions, in table order.
    pub const ALL: [Convention; 2] = [Convention::Stp3, Convention::Uniad];

    /// Name as printed in tables.
    pub fn label(self) -> &'static str {
        match self {
            Convention::Stp3 => "ST-P3",
            Convention::Uniad => "UniAD",
        }
    }

    /// Whether the ground-truth pedestrians count as obstacles.
    pub fn uses_pedestrians(self) -> bool {
        self == Convention::Stp3
    }

    /// The lateral coordinate the reference rasterises for a `base_link` y (left).
    ///
    /// ST-P3 negates the reference's x (right), which gives left; UniAD negates it twice.
    fn lateral(self, y_left: f64) -> f64 {
        match self {
            Convention::Stp3 => y_left,
            Convention::Uniad => -y_left,
        }
    }

    /// `base_link` y of the centre of lateral reference index `j`.
    fn lateral_centre_y(self, j: i32) -> f64 {
        let c = ref_centre(j);
        match self {
            Convention::Stp3 => c,
            Convention::Uniad => -c,
        }
    }
}

/// Centre (m) of reference index `i` on either axis.
pub fn ref_centre(i: i32) -> f64 {
    REF_FIRST_CENTRE + REF_RESOLUTION * f64::from(i)
}

/// The reference's point-to-index rule, `int((coord + 49.75) / 0.5)` (truncation), unclipped.
pub fn ref_index(coord: f64) -> i32 {
    ((coord - REF_FIRST_CENTRE) / REF_RESOLUTION) as i32
}

/// The ego box rasterised once, as the reference does: absolute reference indices
/// `(row, col)` = (forward, lateral) of the cells covered with the ego at the origin.
///
/// The corners (forward, lateral) are `(-H/2 + 0.5, +-W/2)` and `(H/2 + 0.5, +-W/2)`,
/// converted to index space by `(m - (-49.75)) / 0.5`; a cell is in when its integer
/// centre lies inside the polygon (skimage `polygon` semantics). That gives rows 97..=104
/// and columns 98..=101, 32 cells.
pub fn ego_box_cells() -> &'static [(i32, i32)] {
    static CELLS: OnceLock<Vec<(i32, i32)>> = OnceLock::new();
    CELLS.get_or_init(|| {
        let to_index = |m: f64| (m - REF_FIRST_CENTRE) / REF_RESOLUTION;
        let (f0, f1) = (
            -EGO_LENGTH / 2.0 + EGO_FORWARD_SHIFT,
            EGO_LENGTH / 2.0 + EGO_FORWARD_SHIFT,
        );
        let (l0, l1) = (-EGO_WIDTH / 2.0, EGO_WIDTH / 2.0);
        let rows = [to_index(f0), to_index(f1), to_index(f1), to_index(f0)];
        let cols = [to_index(l1), to_index(l1), to_index(l0), to_index(l0)];
        rasterise_polygon(&rows, &cols)
    })
}

/// Integer points `(r, c)` inside a polygon given by vertex rows and columns (even-odd
/// crossing test), scanned over the bounding box as skimage's `polygon` does.
fn rasterise_polygon(rows: &[f64], cols: &[f64]) -> Vec<(i32, i32)> {
    let min_r = rows.iter().cloned().fold(f64::INFINITY, f64::min).max(0.0) as i32;
    let max_r = rows
        .iter()
        .cloned()
        .fold(f64::NEG_INFINITY, f64::max)
        .ceil() as i32;
    let min_c = cols.iter().cloned().fold(f64::INFINITY, f64::min).max(0.0) as i32;
    let max_c = cols
        .iter()
        .cloned()
        .fold(f64::NEG_INFINITY, f64::max)
        .ceil() as i32;
    let n = rows.len();
    let mut out = Vec::new();
    for r in min_r..=max_r {
        for c in min_c..=max_c {
            let (pr, pc) = (f64::from(r), f64::from(c));
            let mut inside = false;
            let mut j = n - 1;
            for i in 0..n {
                let (ri, ci, rj, cj) = (rows[i], cols[i], rows[j], cols[j]);
                if (ri > pr) != (rj > pr) && pc < (cj - ci) * (pr - ri) / (rj - ri) + ci {
                    inside = !inside;
                }
                j = i;
            }
            if inside {
                out.push((r, c));
            }
        }
    }
    out
}

/// Clips a reference index into the grid, as `np.clip(idx, 0, 199)`.
fn clip(i: i32) -> i32 {
    i.clamp(0, REF_CELLS - 1)
}

/// The reference cells `(forward index, lateral index)` covered by the ego box at one
/// waypoint: `int(waypoint / 0.5 + cell)` per box cell, clipped into `[0, 199]`, so a box
/// off the grid lands on its border instead of vanishing.
pub fn box_cells_at(
    point: [f64; 2],
    convention: Convention,
) -> impl Iterator<Item = (i32, i32)> + 'static {
    let f = point[0] / REF_RESOLUTION;
    let l = convention.lateral(point[1]) / REF_RESOLUTION;
    ego_box_cells().iter().map(move |&(r, c)| {
        (
            clip((f + f64::from(r)) as i32),
            clip((l + f64::from(c)) as i32),
        )
    })
}

/// `base_link` (x, y) of the centre of reference cell `(forward index, lateral index)`.
pub fn ref_cell_centre(fi: i32, li: i32, convention: Convention) -> (f64, f64) {
    (ref_centre(fi), convention.lateral_centre_y(li))
}

/// Where a grid lies in `base_link`, read from its `nav_msgs/MapMetaData`.
#[derive(Clone, Debug, PartialEq)]
pub struct GridGeometry {
    /// Cell size (m).
    pub resolution: f64,
    /// Cells along the grid's x axis (columns).
    pub width: u32,
    /// Cells along the grid's y axis (rows).
    pub height: u32,
    /// `base_link` position of the corner of cell (0, 0).
    pub origin: [f64; 2],
    /// Grid yaw in `base_link` (identity orientation: 0).
    pub yaw: f64,
}

impl GridGeometry {
    /// The contract's grid: 200 x 200 cells of 0.5 m, origin (-50, -50), identity orientation.
    pub fn standard() -> Self {
        GridGeometry {
            resolution: 0.5,
            width: 200,
            height: 200,
            origin: [-50.0, -50.0],
            yaw: 0.0,
        }
    }

    /// Reads and checks the geometry of a grid.
    pub fn from_info(info: &MapMetaData) -> Result<Self, EvalError> {
        let resolution = f64::from(info.resolution);
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(EvalError::BadGrid(format!(
                "resolution {} is not a positive number",
                info.resolution
            )));
        }
        if info.width == 0
            || info.height == 0
            || u64::from(info.width) * u64::from(info.height) > 1 << 26
        {
            return Err(EvalError::BadGrid(format!(
                "size {} x {} is empty or too large",
                info.width, info.height
            )));
        }
        let p = &info.origin.position;
        let q = &info.origin.orientation;
        let norm = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
        if ![p.x, p.y, q.x, q.y, q.z, q.w].iter().all(|v| v.is_finite())
            || (norm - 1.0).abs() > 1e-3
        {
            return Err(EvalError::BadGrid(
                "origin pose is not finite or its quaternion is not unit".into(),
            ));
        }
        // Only a rotation about z keeps the grid in the ground plane.
        if (q.x.abs() > 1e-6) || (q.y.abs() > 1e-6) {
            return Err(EvalError::BadGrid(
                "origin is tilted out of the ground plane".into(),
            ));
        }
        let yaw = 2.0 * q.z.atan2(q.w);
        Ok(GridGeometry {
            resolution,
            width: info.width,
            height: info.height,
            origin: [p.x, p.y],
            yaw,
        })
    }

    /// The `(row, col)` holding a `base_link` point, or `None` off the grid.
    pub fn cell_of(&self, x: f64, y: f64) -> Option<(u32, u32)> {
        let (dx, dy) = (x - self.origin[0], y - self.origin[1]);
        let (gx, gy) = if self.yaw == 0.0 {
            (dx, dy)
        } else {
            let (s, c) = self.yaw.sin_cos();
            (c * dx + s * dy, -s * dx + c * dy)
        };
        let col = (gx / self.resolution).floor();
        let row = (gy / self.resolution).floor();
        if col >= 0.0 && row >= 0.0 && col < f64::from(self.width) && row < f64::from(self.height) {
            Some((row as u32, col as u32))
        } else {
            None
        }
    }

    /// `base_link` centre of cell `(row, col)`.
    pub fn centre_of(&self, row: u32, col: u32) -> (f64, f64) {
        let gx = (f64::from(col) + 0.5) * self.resolution;
        let gy = (f64::from(row) + 0.5) * self.resolution;
        let (s, c) = self.yaw.sin_cos();
        (
            self.origin[0] + c * gx - s * gy,
            self.origin[1] + s * gx + c * gy,
        )
    }

    fn cells(&self) -> usize {
        self.width as usize * self.height as usize
    }
}

/// A ground-truth grid reduced to occupied / free cells (one bit each).
///
/// A cell is occupied when its value is positive: the ground truth holds 0 or 100, and
/// the reference tests `np.any` on a 0/1 map; -1 (unknown) counts as free.
#[derive(Clone, Debug, PartialEq)]
pub struct Occupancy {
    /// Where the grid lies.
    pub geometry: GridGeometry,
    bits: Vec<u64>,
}

impl Occupancy {
    /// An all-free grid.
    pub fn empty(geometry: GridGeometry) -> Self {
        let words = geometry.cells().div_ceil(64);
        Occupancy {
            geometry,
            bits: vec![0; words],
        }
    }

    /// Reads a `nav_msgs/OccupancyGrid` (row-major, `data[row * width + col]`).
    pub fn from_grid(grid: &OccupancyGrid) -> Result<Self, EvalError> {
        Self::from_grid_above(grid, 0)
    }

    /// Reads a grid, counting cells whose value exceeds `threshold` (percent) as set.
    pub fn from_grid_above(grid: &OccupancyGrid, threshold: i8) -> Result<Self, EvalError> {
        let geometry = GridGeometry::from_info(&grid.info)?;
        if grid.data.len() != geometry.cells() {
            return Err(EvalError::BadGrid(format!(
                "{} values for a {} x {} grid",
                grid.data.len(),
                geometry.width,
                geometry.height
            )));
        }
        let mut occ = Occupancy::empty(geometry);
        for (i, &v) in grid.data.iter().enumerate() {
            if v > threshold {
                occ.bits[i / 64] |= 1 << (i % 64);
            }
        }
        Ok(occ)
    }

    /// Marks cell `(row, col)` occupied (out-of-range cells are ignored).
    pub fn set(&mut self, row: u32, col: u32) {
        if row < self.geometry.height && col < self.geometry.width {
            let i = row as usize * self.geometry.width as usize + col as usize;
            self.bits[i / 64] |= 1 << (i % 64);
        }
    }

    /// Whether cell `(row, col)` is occupied.
    pub fn is_set(&self, row: u32, col: u32) -> bool {
        let i = row as usize * self.geometry.width as usize + col as usize;
        self.bits[i / 64] & (1 << (i % 64)) != 0
    }

    /// Whether the cell holding a `base_link` point is occupied (off the grid: free).
    pub fn occupied_at(&self, x: f64, y: f64) -> bool {
        self.geometry
            .cell_of(x, y)
            .is_some_and(|(r, c)| self.is_set(r, c))
    }

    /// The occupied cells, row-major.
    pub fn occupied_cells(&self) -> impl Iterator<Item = (u32, u32)> + '_ {
        let w = self.geometry.width as usize;
        (0..self.geometry.cells())
            .filter(|&i| self.bits[i / 64] & (1 << (i % 64)) != 0)
            .map(move |i| ((i / w) as u32, (i % w) as u32))
    }
}

/// The ground truth of one keyframe, in its `base_link`.
#[derive(Clone, Debug, PartialEq)]
pub struct GroundTruth {
    /// The expert's future at 0.5 .. 3.0 s.
    pub future: Waypoints,
    /// Vehicle occupancy at 0.5 .. 3.0 s.
    pub vehicles: Vec<Occupancy>,
    /// Pedestrian occupancy at 0.5 .. 3.0 s.
    pub pedestrians: Vec<Occupancy>,
}

impl GroundTruth {
    /// Whether the convention's ground truth is occupied at step `t` in reference cell
    /// `(fi, li)`, looked up in our grids at that cell's centre.
    pub fn ref_cell_occupied(&self, convention: Convention, t: usize, fi: i32, li: i32) -> bool {
        let (x, y) = ref_cell_centre(fi, li, convention);
        self.vehicles[t].occupied_at(x, y)
            || (convention.uses_pedestrians() && self.pedestrians[t].occupied_at(x, y))
    }
}

/// Per step, whether the ego box on `trajectory` covers an occupied ground-truth cell of
/// the same step (the reference's `evaluate_single_coll`).
pub fn box_collisions(
    trajectory: &Waypoints,
    gt: &GroundTruth,
    convention: Convention,
) -> [bool; STEPS] {
    let mut out = [false; STEPS];
    for (t, flag) in out.iter_mut().enumerate() {
        *flag = box_cells_at(trajectory[t], convention)
            .any(|(fi, li)| gt.ref_cell_occupied(convention, t, fi, li));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ego_box_is_rows_97_to_104_by_cols_98_to_101() {
        // forward: -2.042+0.5 = -1.542 -> (48.208)/0.5 = 96.416; 2.542 -> 104.584
        // lateral: -0.925 -> 97.65; 0.925 -> 101.35
        let cells = ego_box_cells();
        assert_eq!(cells.len(), 32);
        let mut want = Vec::new();
        for r in 97..=104 {
            for c in 98..=101 {
                want.push((r, c));
            }
        }
        assert_eq!(cells, &want[..]);
    }

    #[test]
    fn reference_index_rule_and_our_cells_agree_on_centres() {
        let g = GridGeometry::standard();
        for i in [0, 1, 99, 100, 199] {
            let c = ref_centre(i);
            assert_eq!(ref_index(c), i);
            assert_eq!(g.cell_of(c, c), Some((i as u32, i as u32)));
            assert_eq!(g.centre_of(i as u32, i as u32), (c, c));
        }
        // int() truncates: 0.49 m -> int(100.48) = 100; -0.01 -> int(99.48) = 99
        assert_eq!(ref_index(0.49), 100);
        assert_eq!(ref_index(-0.01), 99);
    }

    #[test]
    fn lateral_sign_changes_the_truncation() {
        // y = 0.3 m (left). ST-P3: l = 0.6 -> int(0.6 + 98) = 98 .. 101 -> centres left
        // -0.75 .. 0.75. UniAD: l = -0.6 -> int(97.4) = 97 .. int(100.4) = 100 -> right
        // centres -1.25 .. 0.25 -> left -0.25 .. 1.25.
        let stp3: Vec<_> = box_cells_at([0.0, 0.3], Convention::Stp3)
            .map(|(_, l)| l)
            .collect();
        let uniad: Vec<_> = box_cells_at([0.0, 0.3], Convention::Uniad)
            .map(|(_, l)| l)
            .collect();
        assert_eq!(
            (stp3.iter().min(), stp3.iter().max()),
            (Some(&98), Some(&101))
        );
        assert_eq!(
            (uniad.iter().min(), uniad.iter().max()),
            (Some(&97), Some(&100))
        );
        assert_eq!(ref_cell_centre(100, 97, Convention::Uniad).1, 1.25);
        assert_eq!(ref_cell_centre(100, 98, Convention::Stp3).1, -0.75);
    }

    #[test]
    fn off_grid_boxes_are_clipped_onto_the_border() {
        // 60 m ahead: forward indices int(120 + 97..104) = 217..224 -> all 199.
        let cells: Vec<_> = box_cells_at([60.0, -70.0], Convention::Stp3).collect();
        assert!(cells.iter().all(|&(f, l)| f == 199 && l == 0));
        // 49.0 m ahead: int(98 + 97) = 195 .. int(98 + 104) = 202 -> 195..199 (199 four times)
        let f: Vec<_> = box_cells_at([49.0, 0.0], Convention::Stp3)
            .map(|(f, _)| f)
            .collect();
        assert_eq!(f.iter().min(), Some(&195));
        assert_eq!(f.iter().filter(|&&v| v == 199).count(), 4 * 4);
    }

    #[test]
    fn rotated_grid_geometry_round_trips() {
        let g = GridGeometry {
            resolution: 0.25,
            width: 40,
            height: 20,
            origin: [3.0, -1.0],
            yaw: std::f64::consts::FRAC_PI_2,
        };
        for (r, c) in [(0, 0), (5, 7), (19, 39)] {
            let (x, y) = g.centre_of(r, c);
            assert_eq!(g.cell_of(x, y), Some((r, c)));
        }
        // yaw 90 deg: the grid's x axis points along base_link y.
        let (x, y) = g.centre_of(0, 4);
        assert!((x - (3.0 - 0.125)).abs() < 1e-12 && (y - (-1.0 + 1.125)).abs() < 1e-12);
        assert_eq!(g.cell_of(100.0, 0.0), None);
    }
}
