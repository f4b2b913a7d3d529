//! The objects of an experience's scenario text (`QueryMemoryResponse.chosen.description`:
//! the ego prompt and the perception text the memory builder stored with it), read back
//! so the experience gating can compare the remembered scene with the current one.
//!
//! The text is the tool library's: detection lines
//! `- car (id 3): position (-0.50, 8.00), size (1.90, 4.50)` and prediction lines
//! `- car (id 3): future waypoints in 3.00 s: [(-0.50, 9.00), ...]`, in the paper's text
//! frame, which is the one `memory build` writes (as it writes the keys). Lines of any
//! other form are skipped: a description that says nothing about objects gives none.

use agent_driver_tools::frame::Vec2;
use agent_driver_tools::textframe::TextFrame;

use super::SeenObject;

/// `(a, b)` pairs in order of appearance in `s`.
fn pairs(s: &str) -> Vec<[f64; 2]> {
    let mut out = Vec::new();
    let mut rest = s;
    while let Some(open) = rest.find('(') {
        let Some(close) = rest[open..].find(')') else {
            break;
        };
        let inner = &rest[open + 1..open + close];
        if let Some((a, b)) = inner.split_once(',') {
            if let (Ok(a), Ok(b)) = (a.trim().parse::<f64>(), b.trim().parse::<f64>()) {
                out.push([a, b]);
            }
        }
        rest = &rest[open + close + 1..];
    }
    out
}

/// `category` and `id` of a line `- category (id N): ...`, with what follows the colon.
fn head(line: &str) -> Option<(&str, u32, &str)> {
    let body = line.trim().strip_prefix("- ")?;
    let (category, rest) = body.split_once(" (id ")?;
    let (id, rest) = rest.split_once("):")?;
    Some((category, id.trim().parse().ok()?, rest))
}

/// The objects a scenario text describes (base_link of the remembered frame), with their
/// predicted futures where the text has them.
pub fn described_objects(text: &str) -> Vec<SeenObject> {
    let tf = TextFrame::Paper;
    let mut objects: Vec<SeenObject> = Vec::new();
    for line in text.lines() {
        let Some((category, id, rest)) = head(line) else {
            continue;
        };
        if let Some(after) = rest.trim_start().strip_prefix("position ") {
            let p = pairs(after);
            if p.len() < 2 {
                continue;
            }
            let position = tf.from_text(p[0]);
            // the paper's size is (width, length)
            let (width, length) = (p[1][0], p[1][1]);
            if !(position.is_finite() && width.is_finite() && length.is_finite()) {
                continue;
            }
            objects.retain(|o| o.id != id);
            objects.push(SeenObject {
                id,
                category: category.to_string(),
                position,
                length,
                width,
                yaw: 0.0,
                velocity: Vec2::default(),
                future: Vec::new(),
            });
        } else if rest.contains("future waypoints in") {
            let Some((_, list)) = rest.split_once(": [") else {
                continue;
            };
            let future: Vec<Vec2> = pairs(list)
                .into_iter()
                .map(|t| tf.from_text(t))
                .filter(|p| p.is_finite())
                .collect();
            if let Some(o) = objects.iter_mut().find(|o| o.id == id) {
                o.future = future;
            }
        }
    }
    objects
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stored_description_reads_back_into_objects() {
        let text = "*****Ego States:*****\nCurrent State:\n - Heading Speed: (4.40)\n\
            Object detections in X range -8.00 to 8.00 and Y range -8.00 to 51.38:\n\
            - car (id 0): position (0.39, 26.13), size (1.85, 4.47)\n\
            - pedestrian (id 4): position (-3.23, 4.42), size (0.60, 0.60)\n\
            Future trajectories of specific objects:\n\
            - car (id 0): future waypoints in 3.00 s: [(0.39, 31.52), (0.39, 36.91)]\n\
            - truck (id 9): future waypoints in 3.00 s: [(1.00, 2.00)]\n\
            - pedestrian (id 4): no predicted future\n";
        let o = described_objects(text);
        assert_eq!(o.len(), 2);
        assert_eq!((o[0].id, o[0].category.as_str()), (0, "car"));
        assert_eq!(o[0].position, Vec2::new(26.13, -0.39));
        assert_eq!((o[0].length, o[0].width), (4.47, 1.85));
        assert_eq!(
            o[0].future,
            vec![Vec2::new(31.52, -0.39), Vec2::new(36.91, -0.39)]
        );
        // 5.39 m in 0.5 s
        assert!((o[0].at(0.5).x - o[0].at(0.0).x - 5.39).abs() < 1e-9);
        assert_eq!(o[1].category, "pedestrian");
        assert!(o[1].future.is_empty());
        assert!(described_objects("no objects here\n- odd line").is_empty());
        assert!(described_objects("").is_empty());
    }
}
