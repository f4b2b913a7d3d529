//! The ground truth of the added families (issue #16): what the expert ego does in each is
//! what a careful driver would do. Every scene is taken from `simulate_scene`, the same
//! path the bags are written from, over several seeds.

use agent_driver_scenario::scenes::{Family, EXTRA_FAMILIES};
use agent_driver_scenario::sim::{first_ego_collision, Snap};
use agent_driver_scenario::{naive_collides_at, simulate_scene, SimulatedScene};

/// Simulation steps per keyframe (0.1 s steps, keyframes every 0.5 s).
const STEPS: usize = 5;

fn scenes(family: Family, frames: usize) -> Vec<SimulatedScene> {
    (0..10u64)
        .map(|i| simulate_scene(100 + i, i as usize, family, frames).expect("a valid variant"))
        .collect()
}

fn ego(sim: &SimulatedScene) -> Vec<Snap> {
    sim.states.iter().map(|s| s[0]).collect()
}

/// Bumper-to-bumper gap from the ego to agent `n` (straight roads: the distance between
/// the centres less the half lengths).
fn gap(sim: &SimulatedScene, step: usize, n: usize) -> f64 {
    let a = &sim.scene.world.agents;
    let d = sim.states[step][n].pose.p - sim.states[step][0].pose.p;
    d.norm() - (a[0].length + a[n].length) / 2.0
}

fn no_collision(sim: &SimulatedScene) {
    assert_eq!(
        first_ego_collision(&sim.scene.world, &sim.states),
        None,
        "{}",
        sim.token
    );
}

#[test]
fn free_road_keeps_its_speed_straight_and_in_bends() {
    let (mut bends, mut speeds) = (0, Vec::new());
    for sim in scenes(Family::FreeRoad, 12) {
        no_collision(&sim);
        let e = ego(&sim);
        let v0 = e[0].v;
        speeds.push(v0);
        for (k, s) in e.iter().enumerate() {
            assert!(
                (s.v - v0).abs() < 0.1,
                "free road: speed {:.2} at step {k}, started at {v0:.2}",
                s.v
            );
        }
        // yaw change over the run says whether the road bends; the lateral acceleration
        // (yaw rate x speed) stays comfortable
        let yaw_change = (e.last().unwrap().pose.yaw - e[0].pose.yaw).abs();
        if yaw_change > 0.1 {
            bends += 1;
        }
        for w in e.windows(2) {
            let rate = agent_driver_scenario::geom::wrap(w[1].pose.yaw - w[0].pose.yaw) / 0.1;
            assert!(
                (rate * w[0].v).abs() < 1.8,
                "lateral acceleration {}",
                rate * w[0].v
            );
        }
    }
    assert!((1..10).contains(&bends), "bends in {bends}/10 scenes");
    let (lo, hi) = speeds
        .iter()
        .fold((f64::MAX, 0.0f64), |(l, h), v| (l.min(*v), h.max(*v)));
    assert!(hi - lo > 4.0, "speeds {speeds:?}");
}

/// Following: the expert ends at the leader's speed, never closer than a 1 s headway plus
/// its standstill gap, and never slower than the leader by more than it needs.
fn follows(family: Family) {
    for sim in scenes(family, 30) {
        no_collision(&sim);
        let e = ego(&sim);
        let n = e.len();
        let lead: Vec<Snap> = sim.states.iter().map(|s| s[1]).collect();
        let dv = (e[n - 1].v - lead[n - 1].v).abs();
        assert!(
            dv < 0.5,
            "{}: ego {:.2} vs leader {:.2} m/s after {:.1} s",
            family.name(),
            e[n - 1].v,
            lead[n - 1].v,
            n as f64 * 0.1
        );
        for k in 0..n {
            let g = gap(&sim, k, 1);
            assert!(
                g >= 3.0 + 1.0 * e[k].v,
                "{}: gap {g:.2} m at {:.2} m/s, step {k}",
                family.name(),
                e[k].v
            );
            assert!(
                e[k].v > lead[k].v.min(e[0].v) - 0.8,
                "{}: ego {:.2} m/s, leader {:.2}, step {k}",
                family.name(),
                e[k].v,
                lead[k].v
            );
        }
    }
}

#[test]
fn following_a_faster_leader_speeds_up_to_its_speed() {
    follows(Family::FollowFaster);
    for sim in scenes(Family::FollowFaster, 30) {
        let e = ego(&sim);
        // the leader pulls away: the expert never brakes
        assert!(e.iter().all(|s| s.a > -0.05), "{}", sim.token);
    }
}

#[test]
fn following_a_slower_leader_settles_at_its_speed() {
    follows(Family::FollowSlower);
}

#[test]
fn stop_and_go_stops_behind_the_leader_and_drives_off_after_it() {
    for sim in scenes(Family::StopAndGo, 14) {
        no_collision(&sim);
        let e = ego(&sim);
        let stop = e.iter().position(|s| s.v < 0.3).expect("the ego stops");
        let go = e[stop..].iter().position(|s| s.v > 1.5);
        assert!(go.is_some(), "the ego drives off again");
        // the leader stopped first and drove off first
        let lead_stop = sim.states.iter().position(|s| s[1].v == 0.0).unwrap();
        assert!(lead_stop <= stop);
        for k in 0..e.len() {
            assert!(
                gap(&sim, k, 1) > 2.0,
                "gap {:.2} at step {k}",
                gap(&sim, k, 1)
            );
        }
    }
}

#[test]
fn lane_change_ends_in_the_next_lane_without_collision() {
    for sim in scenes(Family::LaneChange, 14) {
        no_collision(&sim);
        let e = ego(&sim);
        // straight road along +x: the ego path is y = const, the next lane 3.5 m left
        let dy = e.last().unwrap().pose.p.y - e[0].pose.p.y;
        assert!((dy - 3.5).abs() < 0.3, "lateral shift {dy:.2}");
        // it starts early and eases off, it does not brake down to a crawl
        let v_min = e.iter().map(|s| s.v).fold(f64::MAX, f64::min);
        assert!(v_min > 0.6 * e[0].v, "{:.2} -> {v_min:.2} m/s", e[0].v);
        // it passed the standing vehicle
        let last = sim.states.len() - 1;
        assert!(sim.states[last][0].pose.p.x > sim.states[last][1].pose.p.x);
        assert_eq!(sim.states[last][1].v, 0.0);
    }
}

#[test]
fn naive_plan_collides_while_the_expert_does_not() {
    for sim in scenes(Family::NaiveCollision, 10) {
        no_collision(&sim);
        assert!(
            naive_collides_at(&sim.scene, &sim.states, 0, 1),
            "constant velocity from the first keyframe must hit the obstacle"
        );
        // the expert's own future from keyframe 0 keeps clear of the obstacle's box
        let me = &sim.scene.world.agents[0];
        let ob = &sim.scene.world.agents[1];
        for j in 1..=6 {
            let s = &sim.states[j * STEPS];
            assert!(!me.obox(s[0].pose).overlaps(&ob.obox(s[1].pose)));
        }
        let e = ego(&sim);
        // it brakes or swerves
        let braked = e.iter().any(|s| s.a < -1.0);
        let swerved = (e.last().unwrap().pose.p.y - e[0].pose.p.y).abs() > 1.0;
        assert!(braked || swerved, "{}", sim.token);
    }
}

#[test]
fn every_added_family_has_a_name_that_parses() {
    for f in EXTRA_FAMILIES {
        assert!(f.is_extra());
        assert_eq!(Family::from_name(f.name()), Some(f));
    }
}
