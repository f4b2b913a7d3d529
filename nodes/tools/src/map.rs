//! Map module: drivable area, lane categories, distances to the shoulder (the `boundary`
//! layer) and to lane dividers, and the nearest pedestrian crossing.

use serde_json::{json, Value};

use crate::frame::{layer, Frame, MapLayers, Vec2};
use crate::grid::Grid;
use crate::params::ToolParams;
use crate::textframe::{forward, num, point, round2};
use crate::ToolOutput;

fn map_or_none(frame: &Frame) -> Result<&MapLayers, ToolOutput> {
    frame
        .map
        .as_ref()
        .ok_or_else(|| ToolOutput::unavailable("map"))
}

fn layer_or_none<'a>(m: &'a MapLayers, name: &str) -> Result<&'a Grid, ToolOutput> {
    m.get(name).ok_or_else(|| ToolOutput {
        text: format!("None: the map of this frame has no {name} layer."),
        json: json!({"available": false, "missing_layer": name}),
    })
}

/// Drivability of one base_link point: Some(true/false), None when unknown, Err outside.
fn drivable(g: &Grid, p: &ToolParams, pos: Vec2) -> Result<Option<bool>, ()> {
    match g.at(pos, p.grid_offset_cells) {
        None => Err(()),
        Some(v) if v.is_nan() => Ok(None),
        Some(v) => Ok(Some(f64::from(v) > p.drivable_threshold)),
    }
}

fn drivable_phrase(d: Result<Option<bool>, ()>) -> (&'static str, Value) {
    match d {
        Err(()) => ("is outside the map", Value::Null),
        Ok(None) => ("has unknown drivability", Value::Null),
        Ok(Some(true)) => ("is drivable", Value::Bool(true)),
        Ok(Some(false)) => ("is not drivable", Value::Bool(false)),
    }
}

/// Whether each text-frame location is drivable.
pub fn get_drivable_at_locations(
    frame: &Frame,
    p: &ToolParams,
    locations: &[[f64; 2]],
) -> ToolOutput {
    let g = match map_or_none(frame).and_then(|m| layer_or_none(m, layer::DRIVABLE)) {
        Ok(g) => g,
        Err(o) => return o,
    };
    let mut text = String::from("Drivable information:");
    let mut out = Vec::new();
    for loc in locations {
        let (phrase, v) = drivable_phrase(drivable(g, p, p.text_frame.from_text(*loc)));
        text.push_str(&format!("\nLocation {} {phrase}", point(*loc)));
        out.push(json!({"location": [round2(loc[0]), round2(loc[1])], "drivable": v}));
    }
    ToolOutput {
        text,
        json: json!({"locations": out}),
    }
}

/// Whether every waypoint of a planned trajectory is drivable; lists those that are not.
pub fn check_drivable_of_planned_trajectory(
    frame: &Frame,
    p: &ToolParams,
    trajectory: &[[f64; 2]],
) -> ToolOutput {
    let g = match map_or_none(frame).and_then(|m| layer_or_none(m, layer::DRIVABLE)) {
        Ok(g) => g,
        Err(o) => return o,
    };
    let mut lines = Vec::new();
    let mut out = Vec::new();
    for (i, loc) in trajectory.iter().enumerate() {
        let d = drivable(g, p, p.text_frame.from_text(*loc));
        let (phrase, v) = drivable_phrase(d);
        if d != Ok(Some(true)) {
            lines.push(format!("Waypoint {} {} {phrase}", i + 1, point(*loc)));
        }
        out.push(
            json!({"waypoint": i + 1, "location": [round2(loc[0]), round2(loc[1])], "drivable": v}),
        );
    }
    let all = lines.is_empty();
    let text = if all {
        format!(
            "All {} waypoints of the planned trajectory are drivable.",
            trajectory.len()
        )
    } else {
        lines.join("\n")
    };
    ToolOutput {
        text,
        json: json!({"all_drivable": all, "waypoints": out}),
    }
}

/// The lane layers and the category names the text uses for them.
const LANE_LAYERS: [(&str, &str); 3] = [
    (layer::LANE_DIVIDER, "divider"),
    (layer::PED_CROSSING, "ped_crossing"),
    (layer::BOUNDARY, "boundary"),
];

/// Lane categories present at each location, optionally with their probabilities.
pub fn get_lane_category_at_locations(
    frame: &Frame,
    p: &ToolParams,
    locations: &[[f64; 2]],
    return_prob: bool,
) -> ToolOutput {
    let m = match map_or_none(frame) {
        Ok(m) => m,
        Err(o) => return o,
    };
    let present: Vec<(&Grid, &str)> = LANE_LAYERS
        .iter()
        .filter_map(|(l, name)| m.get(l).map(|g| (g, *name)))
        .collect();
    let missing: Vec<&str> = LANE_LAYERS
        .iter()
        .filter(|(l, _)| m.get(l).is_none())
        .map(|(l, _)| *l)
        .collect();
    if present.is_empty() {
        return ToolOutput {
            text: "None: the map of this frame has no lane layers.".into(),
            json: json!({"available": false, "missing_layers": missing}),
        };
    }
    let mut text = String::from("Lane category information:");
    let mut out = Vec::new();
    for loc in locations {
        let pos = p.text_frame.from_text(*loc);
        let mut cats = Vec::new();
        let mut outside = true;
        for (g, name) in &present {
            if let Some(v) = g.at(pos, p.grid_offset_cells) {
                outside = false;
                if f64::from(v) > p.lane_threshold {
                    cats.push((*name, f64::from(v)));
                }
            }
        }
        let line = if outside {
            format!("Location {} is outside the map", point(*loc))
        } else if cats.is_empty() {
            format!("Location {} has no lane category", point(*loc))
        } else {
            let names: Vec<&str> = cats.iter().map(|c| c.0).collect();
            let mut s = format!(
                "Location {} has lane category {}",
                point(*loc),
                names.join(", ")
            );
            if return_prob {
                let probs: Vec<String> = cats.iter().map(|c| num(c.1)).collect();
                s.push_str(&format!(" with probability {}", probs.join(", ")));
            }
            s
        };
        text.push('\n');
        text.push_str(&line);
        let cat_json: Vec<Value> = cats
            .iter()
            .map(|(n, v)| {
                if return_prob {
                    json!({"category": n, "probability": round2(*v)})
                } else {
                    json!({"category": n})
                }
            })
            .collect();
        out.push(json!({"location": [round2(loc[0]), round2(loc[1])],
            "outside_map": outside, "categories": cat_json}));
    }
    if !missing.is_empty() {
        text.push_str(&format!("\n(the map has no {} layer)", missing.join(", ")));
    }
    ToolOutput {
        text,
        json: json!({"locations": out, "missing_layers": missing}),
    }
}

/// Lateral distance from `pos` to the nearest cell of `g` on each side (left, right),
/// searched in a band from `lane_window_back` behind to `lane_window_front` ahead;
/// `None` when the search leaves the map or passes `lane_search_max`.
///
/// Same answer as probing every point of the band with [`Grid::at`] (which
/// `side_distances_walk` does, and which rotated grids still use): on an axis-aligned grid a
/// band point's column depends only on its forward offset and its row only on its lateral
/// offset, so the columns are computed once and each lateral step reads one row slice,
/// with the very float operations `GridMeta::cell_of` uses.
pub fn side_distances(g: &Grid, p: &ToolParams, pos: Vec2) -> (Option<f64>, Option<f64>) {
    if g.meta().origin_yaw != 0.0 {
        return side_distances_walk(g, p, pos);
    }
    let meta = g.meta();
    let res = meta.resolution;
    let off = p.grid_offset_cells;
    let thr = p.lane_threshold as f32;
    let max_k = (p.lane_search_max / res).ceil() as usize;
    let back = (p.lane_window_back / res).round() as i64;
    let front = (p.lane_window_front / res).round() as i64;
    // Mirrors cell_of's arithmetic on one axis: index of coordinate `v`, or None outside.
    let index = |v: f64, origin: f64, n: usize| -> Option<usize> {
        if !v.is_finite() {
            return None;
        }
        let i = ((v - origin) / res + off).floor();
        if i < 0.0 || i >= n as f64 {
            return None;
        }
        Some(i as usize)
    };
    // columns of the band, the same for every lateral step; a point whose x is not
    // finite is outside whatever its row
    let cols: Vec<usize> = (-back..=front)
        .filter_map(|f| index(pos.x + f as f64 * res, meta.origin.x, meta.width))
        .collect();
    // usually the columns are consecutive; then a row's test is a branch-free pass over
    // one run of cells (the compiler vectorises it), else a lookup per column
    let run = match (cols.first(), cols.last()) {
        (Some(&a), Some(&b))
            if b - a + 1 == cols.len() && cols.windows(2).all(|w| w[1] == w[0] + 1) =>
        {
            Some(a..b + 1)
        }
        _ => None,
    };
    let row_hit = |row: usize| -> bool {
        match &run {
            Some(r) => r
                .clone()
                .fold(false, |hit, c| hit | (g.at_cell(c, row) > thr)),
            None => cols.iter().any(|&c| g.at_cell(c, row) > thr),
        }
    };
    let search = |dir: f64| -> Option<f64> {
        if cols.is_empty() {
            // no band point is inside: the walk stops at k = 0 (or finds nothing)
            return None;
        }
        for k in 0..=max_k {
            let lat = dir * k as f64 * res;
            let row = index(pos.y + lat, meta.origin.y, meta.height)?;
            if row_hit(row) {
                return Some(k as f64 * res);
            }
        }
        None
    };
    (search(1.0), search(-1.0))
}

/// [`side_distances`] by probing every point of the band with [`Grid::at`]: the general
/// form, for grids rotated against base_link, and the oracle the fast form is tested against.
#[doc(hidden)]
pub fn side_distances_walk(g: &Grid, p: &ToolParams, pos: Vec2) -> (Option<f64>, Option<f64>) {
    let res = g.meta().resolution;
    let thr = p.lane_threshold as f32;
    let max_k = (p.lane_search_max / res).ceil() as usize;
    let back = (p.lane_window_back / res).round() as i64;
    let front = (p.lane_window_front / res).round() as i64;
    // left is +y in base_link, right is -y
    let search = |dir: f64| -> Option<f64> {
        for k in 0..=max_k {
            let lat = dir * k as f64 * res;
            let mut inside = false;
            for f in -back..=front {
                let q = Vec2::new(pos.x + f as f64 * res, pos.y + lat);
                if let Some(v) = g.at(q, p.grid_offset_cells) {
                    inside = true;
                    if v > thr {
                        return Some(k as f64 * res);
                    }
                }
            }
            if !inside {
                return None;
            }
        }
        None
    };
    (search(1.0), search(-1.0))
}

fn dist_text(d: Option<f64>) -> String {
    d.map_or("uncertain".to_string(), |d| format!("{} m", num(d)))
}

/// The side-distance search [`distances`] uses (a parameter so tests can run the walk).
type SideSearch = fn(&Grid, &ToolParams, Vec2) -> (Option<f64>, Option<f64>);

fn distances(
    frame: &Frame,
    p: &ToolParams,
    locations: &[[f64; 2]],
    layer_name: &str,
    thing: &str,
    current: bool,
) -> ToolOutput {
    distances_with(
        frame,
        p,
        locations,
        layer_name,
        thing,
        current,
        side_distances,
    )
}

fn distances_with(
    frame: &Frame,
    p: &ToolParams,
    locations: &[[f64; 2]],
    layer_name: &str,
    thing: &str,
    current: bool,
    search: SideSearch,
) -> ToolOutput {
    let g = match map_or_none(frame).and_then(|m| layer_or_none(m, layer_name)) {
        Ok(g) => g,
        Err(o) => return o,
    };
    let mut lines = Vec::new();
    let mut out = Vec::new();
    for loc in locations {
        let pos = p.text_frame.from_text(*loc);
        let subject = if current {
            "Current ego-vehicle".to_string()
        } else {
            format!("Location {}", point(*loc))
        };
        if g.at(pos, p.grid_offset_cells).is_none() {
            lines.push(format!("{subject} is outside the map"));
            out.push(
                json!({"location": [round2(loc[0]), round2(loc[1])], "outside_map": true,
                "left": null, "right": null}),
            );
            continue;
        }
        let (l, r) = search(g, p, pos);
        lines.push(format!(
            "{subject} distance to left {thing} is {} and right {thing} is {}",
            dist_text(l),
            dist_text(r)
        ));
        out.push(
            json!({"location": [round2(loc[0]), round2(loc[1])], "outside_map": false,
            "left": l.map(round2), "right": r.map(round2)}),
        );
    }
    ToolOutput {
        text: lines.join("\n"),
        json: json!({"locations": out}),
    }
}

/// Distances to the left and right shoulder (boundary layer) at each location.
pub fn get_distance_to_shoulder_at_locations(
    frame: &Frame,
    p: &ToolParams,
    locations: &[[f64; 2]],
) -> ToolOutput {
    distances(frame, p, locations, layer::BOUNDARY, "shoulder", false)
}

/// Distances to the left and right shoulder at the ego.
pub fn get_current_shoulder(frame: &Frame, p: &ToolParams) -> ToolOutput {
    distances(frame, p, &[[0.0, 0.0]], layer::BOUNDARY, "shoulder", true)
}

/// Distances to the left and right lane divider at each location.
pub fn get_distance_to_lane_divider_at_locations(
    frame: &Frame,
    p: &ToolParams,
    locations: &[[f64; 2]],
) -> ToolOutput {
    distances(
        frame,
        p,
        locations,
        layer::LANE_DIVIDER,
        "lane divider",
        false,
    )
}

/// Distances to the left and right lane divider at the ego.
pub fn get_current_lane_divider(frame: &Frame, p: &ToolParams) -> ToolOutput {
    distances(
        frame,
        p,
        &[[0.0, 0.0]],
        layer::LANE_DIVIDER,
        "lane divider",
        true,
    )
}

/// The nearest pedestrian-crossing cell level with or ahead of the ego.
pub fn get_nearest_pedestrian_crossing(frame: &Frame, p: &ToolParams) -> ToolOutput {
    let g = match map_or_none(frame).and_then(|m| layer_or_none(m, layer::PED_CROSSING)) {
        Ok(g) => g,
        Err(o) => return o,
    };
    let thr = p.lane_threshold as f32;
    let meta = g.meta();
    let half = meta.resolution / 2.0;
    let best = g
        .cells_above(thr)
        .map(|(c, r)| meta.centre_of(c, r))
        // a cell whose span reaches the ego's position counts as level
        .filter(|q| forward(*q) + half > 0.0)
        .map(|q| (q.x.hypot(q.y), q))
        .min_by(|a, b| a.0.total_cmp(&b.0));
    match best {
        None => ToolOutput {
            text: "None: no pedestrian crossing ahead.".into(),
            json: json!({"crossing": null}),
        },
        Some((d, q)) => {
            let t = p.text_frame.to_text(q);
            ToolOutput {
                text: format!(
                    "The nearest pedestrian crossing is at {}, {} m away",
                    point(t),
                    num(d)
                ),
                json: json!({"crossing": [round2(t[0]), round2(t[1])], "distance": round2(d)}),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    //! The row-slice search against the point-by-point walk it replaced, output for output.
    use super::*;
    use crate::grid::GridMeta;
    use crate::textframe::TextFrame;
    use proptest::prelude::*;

    /// Cell values: absent, faint, at and around the threshold, strong, unknown.
    const VALUES: [f32; 7] = [0.0, 0.3, 0.5, 0.500_001, 0.9, 1.0, f32::NAN];

    fn grid_strategy() -> impl Strategy<Value = Grid> {
        (
            1usize..48,
            1usize..48,
            prop_oneof![Just(0.5), Just(0.25), Just(1.0), 0.1f64..2.0],
            (-30.0f64..5.0, -30.0f64..5.0),
            0.0f64..0.2,
            any::<u64>(),
        )
            .prop_map(|(w, h, res, (ox, oy), density, seed)| {
                let mut s = seed | 1;
                let data = (0..w * h)
                    .map(|_| {
                        // xorshift: cheap, deterministic per seed
                        s ^= s << 13;
                        s ^= s >> 7;
                        s ^= s << 17;
                        let u = (s >> 11) as f64 / (1u64 << 53) as f64;
                        if u < density {
                            VALUES[(s % VALUES.len() as u64) as usize]
                        } else {
                            0.0
                        }
                    })
                    .collect();
                let meta = GridMeta {
                    resolution: res,
                    width: w,
                    height: h,
                    origin: Vec2::new(ox, oy),
                    origin_yaw: 0.0,
                };
                Grid::new(meta, data).unwrap()
            })
    }

    fn params_strategy() -> impl Strategy<Value = ToolParams> {
        (
            prop_oneof![Just(TextFrame::Paper), Just(TextFrame::Rep103)],
            prop_oneof![Just(0.0), Just(0.5), 0.0f64..0.99],
            prop_oneof![Just(0.5), 0.0f64..1.0],
            prop_oneof![Just(2.5), 0.0f64..6.0],
            prop_oneof![Just(2.0), 0.0f64..6.0],
            prop_oneof![Just(50.0), 0.1f64..60.0],
        )
            .prop_map(|(tf, off, thr, back, front, max)| ToolParams {
                text_frame: tf,
                grid_offset_cells: off,
                lane_threshold: thr,
                lane_window_back: back,
                lane_window_front: front,
                lane_search_max: max,
                ..ToolParams::default()
            })
    }

    /// Locations near and on cell edges (quarter cells of 0.5 m), anywhere, and far off.
    fn location() -> impl Strategy<Value = [f64; 2]> {
        prop_oneof![
            (-160i32..160, -160i32..160).prop_map(|(a, b)| [a as f64 * 0.125, b as f64 * 0.125]),
            (-40.0f64..40.0, -40.0f64..40.0).prop_map(|(a, b)| [a, b]),
            Just([0.0, 0.0]),
            Just([1e300, -1e300]),
        ]
    }

    fn frame_with(layer_name: &str, g: Grid) -> Frame {
        let mut map = MapLayers::default();
        map.layers.insert(layer_name.into(), g);
        Frame {
            map: Some(map),
            ..Frame::default()
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]

        #[test]
        fn fast_search_gives_the_walks_text_and_json(
            g in grid_strategy(),
            p in params_strategy(),
            locs in proptest::collection::vec(location(), 1..8),
            divider in any::<bool>(),
            current in any::<bool>(),
        ) {
            let (name, thing) = if divider {
                (layer::LANE_DIVIDER, "lane divider")
            } else {
                (layer::BOUNDARY, "shoulder")
            };
            let locs = if current { vec![[0.0, 0.0]] } else { locs };
            let f = frame_with(name, g);
            let fast = distances_with(&f, &p, &locs, name, thing, current, side_distances);
            let walk = distances_with(&f, &p, &locs, name, thing, current, side_distances_walk);
            prop_assert_eq!(fast.text, walk.text);
            prop_assert_eq!(fast.json, walk.json);
        }

        #[test]
        fn fast_search_gives_the_walks_distances_anywhere(
            g in grid_strategy(),
            p in params_strategy(),
            x in prop_oneof![-60.0f64..60.0, Just(f64::NAN), Just(f64::INFINITY), Just(-1e308)],
            y in prop_oneof![-60.0f64..60.0, Just(f64::NAN), Just(f64::NEG_INFINITY), Just(1e308)],
        ) {
            let pos = Vec2::new(x, y);
            let fast = side_distances(&g, &p, pos);
            let walk = side_distances_walk(&g, &p, pos);
            // bit for bit, so NaN-free results compare exactly
            prop_assert_eq!(format!("{fast:?}"), format!("{walk:?}"));
        }
    }

    #[test]
    fn reference_sized_frames_agree_with_the_walk() {
        // the reference's 200 x 200 grid, a boundary far off to one side only: the case
        // where the walk reads the most cells
        let meta = GridMeta::reference();
        let data = (0..40_000)
            .map(|i| if i / 200 == 190 { 0.9 } else { 0.0 })
            .collect();
        let f = frame_with(layer::BOUNDARY, Grid::new(meta, data).unwrap());
        let p = ToolParams::default();
        for x in -60..60 {
            let locs: Vec<[f64; 2]> = (-60..60)
                .map(|y| [x as f64 * 0.9, y as f64 * 0.9])
                .collect();
            let fast = distances_with(
                &f,
                &p,
                &locs,
                layer::BOUNDARY,
                "shoulder",
                false,
                side_distances,
            );
            let walk = distances_with(
                &f,
                &p,
                &locs,
                layer::BOUNDARY,
                "shoulder",
                false,
                side_distances_walk,
            );
            assert_eq!(fast, walk);
        }
        // and a rotated grid goes through the walk itself
        let rotated = Grid::new(
            GridMeta {
                origin_yaw: 0.3,
                ..meta
            },
            vec![0.9; 40_000],
        )
        .unwrap();
        assert_eq!(
            side_distances(&rotated, &p, Vec2::new(1.0, 2.0)),
            side_distances_walk(&rotated, &p, Vec2::new(1.0, 2.0))
        );
    }
}
