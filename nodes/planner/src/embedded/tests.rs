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

/// A remembered trajectory that starts at `v` and changes speed by `accel` m/s^2 (never
/// below zero), straight ahead, sideways by `y_end` metres at 3 s (linearly).
fn experience(v: f64, accel: f64, y_end: f64) -> crate::motion::Waypoints {
    let (mut x, mut speed) = (0.0, v);
    std::array::from_fn(|i| {
        let next = (speed + accel * 0.5).max(0.0);
        x += 0.25 * (speed + next);
        speed = next;
        Vec2::new(x, y_end * (i + 1) as f64 / 6.0)
    })
}

fn speed_at_3s(w: &crate::motion::Waypoints) -> f64 {
    w[5].distance(w[4]) / 0.5
}

#[test]
fn a_braking_experience_does_not_brake_the_ego_on_a_free_road() {
    let p = EmbeddedParams::default();
    let e = ego(12.0);
    let kin = kinematic_plan(&e, &p);
    // the case of issue #16: a braking scene (12 -> ~8.9 m/s) recalled with score 0.95
    let exp = experience(12.0, -1.05, 0.0);
    assert!((speed_at_3s(&exp) - 8.9).abs() < 0.3, "{exp:?}");
    // ungated, the blend brakes the plan
    let ungated = blend(&kin, Some(&exp), p.experience_weight * 0.95);
    assert!(ungated[5].x < 34.5, "{ungated:?}");
    // an oncoming car in the other lane is no reason to brake; the remembered scene
    // braked for a car stopped in its lane
    let objects = [car(3, 30.0, 3.5, -10.0)];
    let remembered = [car(8, 35.0, 0.2, 0.0)];
    let gate = gate_experience(
        &e,
        (&kin, &objects),
        (&exp, &remembered),
        p.experience_weight * 0.95,
        &p,
    );
    assert!((gate.weight - 0.475).abs() < 1e-9);
    assert_eq!(gate.longitudinal, 0.0, "{gate:?}");
    assert!(gate.scene_dv.abs() < 1e-9, "{gate:?}");
    assert!(gate.experience_dv < -2.5, "{gate:?}");
    assert!(gate.reason.contains("free road"), "{}", gate.reason);
    assert!(
        gate.reason.contains("brakes more than the scene asks"),
        "{}",
        gate.reason
    );
    let base = blend_gated(&kin, Some(&exp), gate.lateral, gate.longitudinal);
    let (w, _) = motion_plan(&e, &base, &objects, &p);
    assert!((w[5].x - 36.0).abs() < 0.05, "{w:?}");
    assert!((speed_at_3s(&w) - 12.0).abs() < 0.05, "{w:?}");
    // deterministic: the same inputs give the same gate, note included
    assert_eq!(
        gate,
        gate_experience(
            &e,
            (&kin, &objects),
            (&exp, &remembered),
            p.experience_weight * 0.95,
            &p
        )
    );
    // a remembered scene that showed no reason for its braking either (the road layout,
    // something hidden) cannot be told apart from this one: its braking is kept
    let unexplained = gate_experience(&e, (&kin, &objects), (&exp, &[]), 0.475, &p);
    assert_eq!(unexplained.longitudinal, 0.475, "{unexplained:?}");
    assert!(
        unexplained.reason.contains("showed no reason either"),
        "{}",
        unexplained.reason
    );
    let off = EmbeddedParams {
        experience_keep_unexplained: false,
        ..EmbeddedParams::default()
    };
    let gated = gate_experience(&e, (&kin, &objects), (&exp, &[]), 0.475, &off);
    assert_eq!(gated.longitudinal, 0.0, "{gated:?}");
}

#[test]
fn a_braking_experience_is_kept_behind_a_leader_like_its_own() {
    let p = EmbeddedParams::default();
    let e = ego(10.0);
    let kin = kinematic_plan(&e, &p);
    let exp = experience(10.0, -1.5, 0.0);
    // a leader 25 m ahead at the ego's speed: the IDM alone hardly brakes
    let now = [car(2, 25.0 + 2.25 + 2.04, 0.0, 10.0)];
    // the remembered scene had one 22 m ahead at its own speed (then it braked)
    let like = [car(6, 22.0 + 2.25 + 2.04, 0.1, 10.0)];
    let kept = gate_experience(&e, (&kin, &now), (&exp, &like), 0.5, &p);
    assert!(kept.scene_dv > kept.experience_dv + 2.0, "{kept:?}");
    assert_eq!(kept.longitudinal, 0.5, "{kept:?}");
    assert!(
        kept.reason.contains("a leader like its own"),
        "{}",
        kept.reason
    );
    // one that stood in the remembered lane is another situation
    let standing = [car(6, 22.0 + 2.25 + 2.04, 0.1, 0.0)];
    let gated = gate_experience(&e, (&kin, &now), (&exp, &standing), 0.5, &p);
    assert_eq!(gated.longitudinal, 0.0, "{gated:?}");
    // and so is one much farther ahead
    let far = [car(6, 45.0 + 2.25 + 2.04, 0.1, 10.0)];
    let gated = gate_experience(&e, (&kin, &now), (&exp, &far), 0.5, &p);
    assert_eq!(gated.longitudinal, 0.0, "{gated:?}");
}

#[test]
fn a_pedestrian_or_a_parked_car_at_the_kerb_keeps_a_braking_experience() {
    let p = EmbeddedParams::default();
    let e = ego(8.0);
    let kin = kinematic_plan(&e, &p);
    let exp = experience(8.0, -2.0, 0.0);
    let remembered = [car(8, 30.0, 0.0, 0.0)];
    let mut ped = car(4, 25.0, -4.5, 0.0);
    ped.category = "pedestrian".into();
    (ped.length, ped.width) = (0.6, 0.6);
    let kept = gate_experience(&e, (&kin, &[ped]), (&exp, &remembered), 0.5, &p);
    assert_eq!(kept.longitudinal, 0.5, "{kept:?}");
    assert!(
        kept.reason.contains("pedestrian (id 4) may enter the path"),
        "{}",
        kept.reason
    );
    // a car parked there may hide one: a reason too
    let parked = car(5, 25.0, -4.5, 0.0);
    let kept = gate_experience(&e, (&kin, &[parked]), (&exp, &remembered), 0.5, &p);
    assert_eq!(kept.longitudinal, 0.5, "{kept:?}");
    // a car driving along the next lane is not
    let driving = car(5, 25.0, -4.5, 8.0);
    let gated = gate_experience(&e, (&kin, &[driving]), (&exp, &remembered), 0.5, &p);
    assert_eq!(gated.longitudinal, 0.0, "{gated:?}");
    // nor a pedestrian far off the road
    let mut far = car(6, 25.0, -12.0, 0.0);
    far.category = "pedestrian".into();
    let gated = gate_experience(&e, (&kin, &[far]), (&exp, &remembered), 0.5, &p);
    assert_eq!(gated.longitudinal, 0.0, "{gated:?}");
}

#[test]
fn a_braking_experience_is_kept_behind_a_braking_leader() {
    let p = EmbeddedParams::default();
    let e = ego(12.0);
    let kin = kinematic_plan(&e, &p);
    let exp = experience(12.0, -1.05, 0.0);
    // a car 25 m ahead in the lane, braking from 8 m/s to a stop within 2.5 s
    let mut leader = car(5, 25.0, 0.0, 8.0);
    leader.future = (1..=6)
        .map(|k| {
            let t = (0.5 * k as f64).min(2.0);
            Vec2::new(25.0 + 8.0 * t - 2.0 * t * t, 0.0)
        })
        .collect();
    let gate = gate_experience(&e, (&kin, &[leader.clone()]), (&exp, &[]), 0.475, &p);
    assert!(gate.scene_dv < gate.experience_dv, "{gate:?}");
    assert_eq!(gate.mismatch, 0.0, "{gate:?}");
    assert_eq!(gate.longitudinal, 0.475, "{gate:?}");
    assert!(
        gate.reason.contains("slowing for car (id 5)"),
        "{}",
        gate.reason
    );
    assert!(gate.reason.contains("matches the scene"), "{}", gate.reason);
    // and an accelerating experience behind it drops out of the timing
    let fast = experience(12.0, 1.0, 0.0);
    let g2 = gate_experience(&e, (&kin, &[leader]), (&fast, &[]), 0.475, &p);
    assert_eq!(g2.longitudinal, 0.0, "{g2:?}");
    assert!(
        g2.reason.contains("speeds up more than the scene allows"),
        "{}",
        g2.reason
    );
}

#[test]
fn a_remembered_lane_change_steers_only_around_what_stands_in_the_way() {
    let p = EmbeddedParams::default();
    let e = ego(10.0);
    let kin = kinematic_plan(&e, &p);
    let exp = experience(10.0, 0.0, 3.5);
    // clear lane: the sideways move has no weight
    let clear = gate_experience(&e, (&kin, &[]), (&exp, &[]), 0.5, &p);
    assert_eq!(clear.lateral, 0.0, "{clear:?}");
    let base = blend_gated(&kin, Some(&exp), clear.lateral, clear.longitudinal);
    assert!(base.iter().all(|q| q.y.abs() < 1e-9), "{base:?}");
    // a stopped car in the lane ahead: the path shape keeps its weight
    let blocked = gate_experience(&e, (&kin, &[car(4, 40.0, 0.0, 0.0)]), (&exp, &[]), 0.5, &p);
    assert_eq!(blocked.lateral, 0.5, "{blocked:?}");
    assert!(blocked.reason.contains("blocked"), "{}", blocked.reason);
    let base = blend_gated(&kin, Some(&exp), blocked.lateral, blocked.longitudinal);
    assert!((base[5].y - 1.75).abs() < 0.05, "{base:?}");
}

#[test]
fn gated_blend_with_equal_weights_is_the_plain_blend() {
    let p = EmbeddedParams::default();
    let kin = kinematic_plan(&ego(9.0), &p);
    let exp = experience(9.0, -2.0, 1.0);
    assert_eq!(
        blend_gated(&kin, Some(&exp), 0.3, 0.3),
        blend(&kin, Some(&exp), 0.3)
    );
    // timing from the kinematics alone: arc lengths of the kinematic forecast
    let w = blend_gated(&kin, Some(&exp), 0.3, 0.0);
    for (a, b) in w.iter().zip(&kin) {
        assert!((a.distance(Vec2::default()) - b.x).abs() < 0.2, "{w:?}");
    }
}

#[test]
fn following_a_faster_leader_converges_to_its_speed_and_gap() {
    let p = EmbeddedParams::default();
    // the case of issue #16: after a cut-in the ego is at 4.5 m/s, the car 12 m ahead
    // pulls away at 7 m/s
    let e = ego(4.5);
    let base = kinematic_plan(&e, &p);
    let leader = car(2, 12.0 + 2.25 + 2.04, 0.0, 7.0);
    let (w, note) = motion_plan(&e, &base, std::slice::from_ref(&leader), &p);
    assert_eq!(note.follows_at.map(|v| (v * 100.0).round()), Some(700.0));
    let v3 = speed_at_3s(&w);
    // speeds up towards the leader's speed, never past it by more than the margin,
    // and never closer than the IDM's gap
    assert!(v3 > 6.0 && v3 <= 7.0 + p.follow_speed_margin, "{w:?}");
    assert!(w[5].x > base[5].x + 3.0, "{w:?}");
    assert!(w.windows(2).all(|s| s[1].x > s[0].x));
    for (k, q) in w.iter().enumerate() {
        let lead_rear = leader.at(0.5 * (k + 1) as f64).x - 2.25;
        assert!(lead_rear - (q.x + 2.04) >= p.idm_min_gap, "step {k}: {w:?}");
    }
    // rolled out for long, the IDM settles at the leader's speed behind it
    let mut ego_v: f64 = 4.5;
    let mut gap: f64 = 12.0;
    for _ in 0..20 {
        let e = ego(ego_v);
        let b = kinematic_plan(&e, &p);
        let l = car(2, gap + 2.25 + 2.04, 0.0, 7.0);
        let (w, _) = motion_plan(&e, &b, &[l], &p);
        // advance one step (0.5 s)
        gap += 7.0 * 0.5 - w[0].x;
        ego_v = (w[1].x - w[0].x) / 0.5;
    }
    assert!((ego_v - 7.0).abs() < 0.3, "{ego_v}");
    let headway_gap = p.idm_min_gap + 7.0 * p.idm_headway;
    assert!(gap >= headway_gap - 0.5 && gap < 2.5 * headway_gap, "{gap}");
    // a slower leader still holds the ego behind it (no speeding up)
    let (w, note) = motion_plan(
        &ego(10.0),
        &kinematic_plan(&ego(10.0), &p),
        &[car(3, 20.0, 0.0, 4.0)],
        &p,
    );
    assert_eq!(note.follows_at, None);
    assert!(speed_at_3s(&w) < 10.0, "{w:?}");
}

#[test]
fn a_leader_still_cutting_in_or_forecast_to_slow_is_not_followed_faster() {
    let p = EmbeddedParams::default();
    let e = ego(4.5);
    let base = kinematic_plan(&e, &p);
    let x = 12.0 + 2.25 + 2.04;
    // moving sideways into the lane at 1 m/s (it may brake as it settles)
    let mut cutting = car(2, x, 0.4, 7.0);
    cutting.velocity.y = -1.0;
    cutting.future = (1..=6)
        .map(|k| Vec2::new(x + 3.5 * k as f64, (0.4 - 0.5 * k as f64).max(0.0)))
        .collect();
    let (_, note) = motion_plan(&e, &base, &[cutting], &p);
    assert_eq!(note.follows_at, None);
    // forecast to slow to the ego's speed by the end of the horizon
    let mut slowing = car(3, x, 0.0, 7.0);
    slowing.future = [3.5, 7.0, 10.0, 12.5, 14.75, 17.0]
        .iter()
        .map(|d| Vec2::new(x + d, 0.0))
        .collect();
    let (_, note) = motion_plan(&e, &base, &[slowing], &p);
    assert_eq!(note.follows_at, None);
}
