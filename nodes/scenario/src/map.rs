//! The road map of a scene (map frame) and its rasterisation into ego-centred BEV grids.

use crate::geom::{OBox, Polyline, Pose2, V2};

/// Lane width used by every road (metres).
pub const LANE_WIDTH: f64 = 3.5;
/// Shoulder width beyond the outermost lane (metres), drivable.
pub const SHOULDER: f64 = 1.5;

/// A drivable region.
#[derive(Debug, Clone)]
pub enum Area {
    /// All points within `half_width` of the polyline (between its ends).
    Strip(Polyline, f64),
    /// A rectangle.
    Rect(OBox),
}

/// The static world of one scene.
#[derive(Debug, Clone, Default)]
pub struct RoadMap {
    /// drivable regions (lanes, shoulders, intersection boxes)
    pub drivable: Vec<Area>,
    /// lane dividers and centre lines
    pub dividers: Vec<Polyline>,
    /// pedestrian crossings
    pub crossings: Vec<OBox>,
    /// road boundaries (kerbs)
    pub boundaries: Vec<Polyline>,
}

impl RoadMap {
    /// Whether `q` lies on the drivable area.
    pub fn is_drivable(&self, q: V2) -> bool {
        self.drivable.iter().any(|a| match a {
            Area::Strip(line, hw) => {
                let (s, d) = line.project(q);
                s >= -0.01 && s <= line.length() + 0.01 && d.abs() <= *hw + 1e-6
            }
            Area::Rect(b) => b.contains(q),
        })
    }

    /// Adds a straight or curved road along `reference` (driving direction of the forward
    /// lanes): `n_fwd` lanes to the right of it, `n_back` opposite lanes to its left,
    /// shoulders, dividers and boundaries. Returns the centre lines of the forward lanes
    /// (right-most last) and of the backward lanes (in their own direction).
    pub fn add_road(
        &mut self,
        reference: &Polyline,
        n_fwd: usize,
        n_back: usize,
    ) -> (Vec<Polyline>, Vec<Polyline>) {
        let right = n_fwd as f64 * LANE_WIDTH + SHOULDER;
        let left = n_back as f64 * LANE_WIDTH + SHOULDER;
        let centre = reference.offset((left - right) / 2.0);
        self.drivable
            .push(Area::Strip(centre, (left + right) / 2.0));
        self.boundaries.push(reference.offset(-right));
        self.boundaries.push(reference.offset(left));
        for k in 1..n_fwd {
            self.dividers
                .push(reference.offset(-(k as f64) * LANE_WIDTH));
        }
        for k in 1..n_back {
            self.dividers.push(reference.offset(k as f64 * LANE_WIDTH));
        }
        if n_fwd > 0 && n_back > 0 {
            self.dividers.push(reference.clone());
        }
        let fwd = (0..n_fwd)
            .map(|i| reference.offset(-(i as f64 + 0.5) * LANE_WIDTH))
            .collect();
        let back = (0..n_back)
            .map(|i| reference.offset((i as f64 + 0.5) * LANE_WIDTH).reversed())
            .collect();
        (fwd, back)
    }
}

/// Geometry of an ego-centred grid (what every grid of a bag uses by default).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridSpec {
    /// cells along x (columns)
    pub width: usize,
    /// cells along y (rows)
    pub height: usize,
    /// cell size (m)
    pub resolution: f64,
    /// base_link x of the grid's corner
    pub origin_x: f64,
    /// base_link y of the grid's corner
    pub origin_y: f64,
}

impl Default for GridSpec {
    fn default() -> Self {
        GridSpec {
            width: 200,
            height: 200,
            resolution: 0.5,
            origin_x: -50.0,
            origin_y: -50.0,
        }
    }
}

/// A row-major grid of cell values (`data[row * width + col]`, col along x).
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    /// geometry
    pub spec: GridSpec,
    /// values
    pub data: Vec<i8>,
}

impl Grid {
    /// All cells 0.
    pub fn new(spec: GridSpec) -> Self {
        Grid {
            spec,
            data: vec![0; spec.width * spec.height],
        }
    }

    /// Cell range (inclusive start, exclusive end) whose centres may lie in [lo, hi] along
    /// one axis.
    fn span(lo: f64, hi: f64, origin: f64, res: f64, n: usize) -> (usize, usize) {
        let a = ((lo - origin) / res - 0.5).ceil().max(0.0);
        let b = ((hi - origin) / res - 0.5).floor() + 1.0;
        let b = b.min(n as f64);
        if b <= a {
            (0, 0)
        } else {
            (a as usize, b as usize)
        }
    }

    /// Sets `value` (keeping the larger one) on every cell whose centre satisfies `inside`,
    /// within the local bounding box [x0,x1] x [y0,y1].
    pub fn fill_where(&mut self, bb: (f64, f64, f64, f64), value: i8, inside: impl Fn(V2) -> bool) {
        let s = self.spec;
        let (c0, c1) = Self::span(bb.0, bb.1, s.origin_x, s.resolution, s.width);
        let (r0, r1) = Self::span(bb.2, bb.3, s.origin_y, s.resolution, s.height);
        for r in r0..r1 {
            let y = s.origin_y + (r as f64 + 0.5) * s.resolution;
            for c in c0..c1 {
                let x = s.origin_x + (c as f64 + 0.5) * s.resolution;
                let cell = &mut self.data[r * s.width + c];
                if *cell < value && inside(crate::geom::v2(x, y)) {
                    *cell = value;
                }
            }
        }
    }

    /// Paints a box given in the grid's own frame; when no cell centre falls inside, the
    /// cell holding the box centre is painted (small objects such as pedestrians).
    pub fn paint_box(&mut self, b: &OBox, value: i8) {
        let cs = b.corners();
        let bb = bbox(&cs);
        self.fill_where(bb, value, |q| b.contains(q));
        let s = self.spec;
        let c = ((b.pose.p.x - s.origin_x) / s.resolution).floor();
        let r = ((b.pose.p.y - s.origin_y) / s.resolution).floor();
        if c >= 0.0 && r >= 0.0 && (c as usize) < s.width && (r as usize) < s.height {
            let cell = &mut self.data[r as usize * s.width + c as usize];
            if *cell < value {
                *cell = value;
            }
        }
    }

    /// Paints every cell within `hw` of a polyline given in the grid's frame.
    pub fn paint_strip(&mut self, pts: &[V2], hw: f64, value: i8) {
        let ext = self.extent();
        for w in pts.windows(2) {
            let (a, b) = (w[0], w[1]);
            let bb = (
                a.x.min(b.x) - hw,
                a.x.max(b.x) + hw,
                a.y.min(b.y) - hw,
                a.y.max(b.y) + hw,
            );
            if bb.1 < ext.0 || bb.0 > ext.1 || bb.3 < ext.2 || bb.2 > ext.3 {
                continue;
            }
            let d = b - a;
            let len2 = d.dot(d).max(1e-12);
            self.fill_where(bb, value, |q| {
                let t = ((q - a).dot(d) / len2).clamp(0.0, 1.0);
                (q - (a + d * t)).norm() <= hw
            });
        }
    }

    /// Local extent (x0, x1, y0, y1).
    pub fn extent(&self) -> (f64, f64, f64, f64) {
        let s = self.spec;
        (
            s.origin_x,
            s.origin_x + s.width as f64 * s.resolution,
            s.origin_y,
            s.origin_y + s.height as f64 * s.resolution,
        )
    }

    /// Value of the cell holding local point `q` (None outside).
    pub fn at(&self, q: V2) -> Option<i8> {
        let s = self.spec;
        let c = ((q.x - s.origin_x) / s.resolution).floor();
        let r = ((q.y - s.origin_y) / s.resolution).floor();
        if c < 0.0 || r < 0.0 || c as usize >= s.width || r as usize >= s.height {
            return None;
        }
        Some(self.data[r as usize * s.width + c as usize])
    }
}

/// Bounding box (x0, x1, y0, y1) of points.
pub fn bbox(pts: &[V2]) -> (f64, f64, f64, f64) {
    let mut bb = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for p in pts {
        bb.0 = bb.0.min(p.x);
        bb.1 = bb.1.max(p.x);
        bb.2 = bb.2.min(p.y);
        bb.3 = bb.3.max(p.y);
    }
    bb
}

/// The four BEV layers of the map around `ego`, in the order of the bag contract:
/// drivable, lane_divider, ped_crossing, boundary (values 0 or 100).
pub fn bev_layers(map: &RoadMap, ego: &Pose2, spec: GridSpec) -> [Grid; 4] {
    let local =
        |line: &Polyline| -> Vec<V2> { line.pts.iter().map(|p| ego.to_local(*p)).collect() };
    let local_box = |b: &OBox| OBox {
        pose: Pose2 {
            p: ego.to_local(b.pose.p),
            yaw: b.pose.yaw - ego.yaw,
        },
        ..*b
    };
    let mut drivable = Grid::new(spec);
    for a in &map.drivable {
        match a {
            Area::Strip(line, hw) => drivable.paint_strip(&local(line), *hw, 100),
            Area::Rect(b) => drivable.paint_box(&local_box(b), 100),
        }
    }
    let mut divider = Grid::new(spec);
    for l in &map.dividers {
        divider.paint_strip(&local(l), 0.3, 100);
    }
    let mut crossing = Grid::new(spec);
    for b in &map.crossings {
        crossing.paint_box(&local_box(b), 100);
    }
    let mut boundary = Grid::new(spec);
    for l in &map.boundaries {
        boundary.paint_strip(&local(l), 0.3, 100);
    }
    [drivable, divider, crossing, boundary]
}

/// Layer names in the bag contract's order.
pub const LAYER_NAMES: [&str; 4] = ["drivable", "lane_divider", "ped_crossing", "boundary"];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::v2;

    #[test]
    fn road_raster_has_lanes_where_expected() {
        let mut m = RoadMap::default();
        let reference = Polyline::line(v2(-100.0, 0.0), v2(100.0, 0.0), 5.0);
        let (fwd, back) = m.add_road(&reference, 2, 1);
        assert_eq!((fwd.len(), back.len()), (2, 1));
        assert!(m.is_drivable(v2(0.0, -8.4)) && !m.is_drivable(v2(0.0, -8.6)));
        assert!(m.is_drivable(v2(0.0, 4.9)) && !m.is_drivable(v2(0.0, 5.1)));
        let ego = Pose2 {
            p: v2(0.0, -1.75),
            yaw: 0.0,
        };
        let [d, div, _, b] = bev_layers(&m, &ego, GridSpec::default());
        assert_eq!(d.at(v2(10.0, 0.0)), Some(100));
        assert_eq!(d.at(v2(10.0, 8.0)), Some(0));
        // the centre line lies 1.75 m to the ego's left
        assert_eq!(div.at(v2(10.0, 1.75)), Some(100));
        assert_eq!(div.at(v2(10.0, 0.75)), Some(0));
        assert_eq!(b.at(v2(10.0, -6.75)), Some(100));
    }
}
