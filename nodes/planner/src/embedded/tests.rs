//! Unit tests of the embedded reasoner.

use super::motion::*;
use super::*;

fn ego(v: f64) -> EgoState {
    EgoState::straight_ahead(v)
}

fn car(id: u32, x: f64, y: f64, vx: f64) -> SeenObject {
    SeenObject {
        id,
        category: "car".into(),
        position: Vec2::new(x, y),
        length: 4.5,
        width: 1.9,
        yaw: 0.0,
        velocity: Vec2::new(vx, 0.0),
        future: (1..=6)
            .map(|k| Vec2::new(x + vx * 0.5 * k as f64, y))
            .collect(),
    }
}

#[test]
fn free_road_keeps_the_kinematic_plan() {
    let p = EmbeddedParams::default();
    let e = ego(10.0);
    let base = kinematic_plan(&e, &p);
    assert!((base[5].x - 30.0).abs() < 1e-6);
    let (w, note) = motion_plan(&e, &base, &[car(1, 20.0, 7.0, 0.0)], &p);
    assert_eq!(w, base);
    assert_eq!(note.object, None);
}

#[test]
fn a_stopped_car_ahead_brings_the_ego_to_a_stop_behind_it() {
    let p = EmbeddedParams::default();
    let e = ego(10.0);
    let base = kinematic_plan(&e, &p);
    let (w, note) = motion_plan(&e, &base, &[car(4, 25.0, 0.3, 0.0)], &p);
    assert_eq!(note.object, Some(4));
    // stays behind the car's rear (25 - 2.25) minus the ego's half length
    assert!(w[5].x < 25.0 - 2.25 - 2.04, "{w:?}");
    assert!(w.windows(2).all(|s| s[1].x >= s[0].x));
    // and the ego in front of a free lane keeps going
    let (w2, _) = motion_plan(&e, &base, &[car(4, 60.0, 0.3, 10.0)], &p);
    assert!((w2[5].x - 30.0).abs() < 1.0, "{w2:?}");
}

#[test]
fn a_pedestrian_about_to_cross_is_waited_for() {
    let p = EmbeddedParams::default();
    let e = ego(8.0);
    let base = kinematic_plan(&e, &p);
    // 15 m ahead, 4 m to the right, walking left at 1.5 m/s: in the path after ~2 s
    let ped = SeenObject {
        id: 9,
        category: "pedestrian".into(),
        position: Vec2::new(15.0, -4.0),
        length: 0.7,
        width: 0.7,
        yaw: 1.57,
        velocity: Vec2::new(0.0, 1.5),
        future: (1..=6)
            .map(|k| Vec2::new(15.0, -4.0 + 0.75 * k as f64))
            .collect(),
    };
    let (w, note) = motion_plan(&e, &base, &[ped], &p);
    assert_eq!(note.object, Some(9));
    assert!(w[5].x < 15.0 - 2.0, "{w:?}");
}

#[test]
fn notable_objects_and_their_text_round_trip() {
    let p = EmbeddedParams::default();
    let e = ego(5.0);
    let objs = [
        car(2, 12.0, 0.5, 0.0),
        car(3, -10.0, 0.0, 0.0),
        car(5, 10.0, 9.0, 0.0),
    ];
    let n = notable_objects(&e, &objs, &p);
    assert_eq!(n.len(), 1);
    assert_eq!(n[0].id, 2);
    // ahead 12 m: L/2 + l/2 + 6 = 10.29; the ego closes 2.5 m per step, so at step 1
    assert_eq!(n[0].time, 0.5);
    let text = cot_text(&n, TextFrame::Paper);
    assert_eq!(
        text,
        "Thoughts:\n - Notable Objects: car (id 2) at (-0.50,12.00), moving to (-0.50,12.00) at 0.50 second\n   Potential Effects: within the safe zone of the ego-vehicle at 0.50 second\n"
    );
    assert_eq!(parse_cot(&text).unwrap(), vec![("car".to_string(), 2, 0.5)]);
    assert_eq!(parse_cot(&cot_text(&[], TextFrame::Paper)).unwrap(), vec![]);
    assert!(parse_cot("I think we should go").is_err());
}

#[test]
fn tool_json_converts_back_to_base_link() {
    let v = json!({"objects": [{"id": 3, "category": "car", "position": [-0.5, 8.0],
        "size": [1.9, 4.5], "yaw": std::f64::consts::FRAC_PI_2, "velocity": [0.0, 2.0]}]});
    let mut o = objects_from_json(&v, TextFrame::Paper);
    assert_eq!(o[0].position, Vec2::new(8.0, 0.5));
    assert_eq!((o[0].length, o[0].width), (4.5, 1.9));
    assert!(o[0].yaw.abs() < 1e-6);
    let pv = json!({"objects": [{"id": 3, "waypoints": [[-0.5, 9.0], [-0.5, 10.0]], "dt": 0.5}]});
    attach_predictions(&mut o, &pv, TextFrame::Paper);
    assert_eq!(o[0].future, vec![Vec2::new(9.0, 0.5), Vec2::new(10.0, 0.5)]);
    assert_eq!(o[0].at(0.75), Vec2::new(9.5, 0.5));
    assert_eq!(o[0].at(1.5), Vec2::new(11.0, 0.5));
    let (name, args) = detection_call(&ego(0.0), TextFrame::Paper, &EmbeddedParams::default());
    assert_eq!(name, "get_object_detections_in_range");
    assert_eq!(
        args,
        r#"{"x_end":8.0,"x_start":-8.0,"y_end":25.0,"y_start":-8.0}"#
    );
}
