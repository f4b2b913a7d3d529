"""Episodes in the real highway-env with scripted planners (test doubles for the graph):
every keyframe gets a plan, and success / collision / off-road are counted right."""
import pytest

from highway_env_bridge.episode import ConstantVelocityPlanner, Reply, Setting, run_episode


class Scripted:
    """A test double of the planner: waypoints from a function of the keyframe."""

    def __init__(self, fn, source="embedded", safety=""):
        self.fn, self.source, self.safety, self.seen = fn, source, safety, []

    def plan(self, kf):
        self.seen.append(kf)
        return Reply(self.fn(kf), source=self.source, latency_ms=1.0, safety_candidate=self.safety)


class Missing:
    """A planner that never answers (every keyframe a miss)."""

    def plan(self, kf):
        return None


EMPTY = Setting(lanes=3, density=1.0, steps=5, vehicles=0)


def test_an_empty_road_at_constant_velocity_is_a_success_with_a_plan_per_keyframe():
    r = run_episode(EMPTY, 1, 0, "constant_velocity", ConstantVelocityPlanner())
    assert r["outcome"] == "success" and r["sim_time"] == 5.0
    assert (r["keyframes"], r["plans"], r["plan_misses"]) == (10, 10, 0)
    assert r["mean_speed"] == pytest.approx(25.0, abs=0.1)
    assert r["distance"] == pytest.approx(125.0, abs=1.0)
    assert r["lane_changes"] == 0 and r["lateral_error_max"] < 0.05


def test_driving_into_the_car_ahead_is_a_collision():
    # full speed ahead, whatever is there: dense traffic, 40 m/s plans
    crash = Scripted(lambda kf: [(20.0 * k, 0.0) for k in range(1, 7)])
    r = run_episode(Setting(lanes=3, density=3.0, steps=30), 5838, 0, "graph", crash)
    assert r["outcome"] == "collision"
    assert r["sim_time"] < 30.0
    assert r["plans"] == r["keyframes"] == len(crash.seen)
    assert r["sources"] == {"embedded": r["plans"]}


def test_steering_off_the_road_is_a_road_departure():
    # 3 m further left at every waypoint, on an empty road: it leaves the leftmost edge
    leave = Scripted(lambda kf: [(10.0 * k, 3.0 * k) for k in range(1, 7)])
    r = run_episode(Setting(lanes=2, density=1.0, steps=10, vehicles=0), 3, 0, "graph", leave)
    assert r["outcome"] == "off_road"
    assert r["sim_time"] < 10.0 and r["plans"] == r["keyframes"]


def test_misses_are_counted_and_the_car_keeps_its_lane_meanwhile():
    r = run_episode(EMPTY, 1, 0, "graph", Missing())
    assert r["outcome"] == "success"
    assert (r["plans"], r["plan_misses"]) == (0, 10)


def test_fallbacks_sources_and_safety_candidates_are_counted():
    fb = Scripted(lambda kf: [(12.5 * k, 0.0) for k in range(1, 7)], source="fallback", safety="braking")
    r = run_episode(EMPTY, 1, 0, "graph", fb)
    assert r["fallbacks"] == r["plans"] == 10 and r["sources"] == {"fallback": 10}
    assert r["safety_candidates"] == {"braking": 10}


def test_the_idm_baseline_drives_without_a_planner():
    r = run_episode(Setting(lanes=4, density=2.0, steps=10), 5838, 0, "idm", None)
    assert r["outcome"] == "success"
    assert r["plans"] == 0 and r["lateral_error_mean"] is None


def test_keyframes_carry_the_scene_and_stamps_half_a_second_apart():
    s = Scripted(lambda kf: [(12.5 * k, 0.0) for k in range(1, 7)])
    run_episode(EMPTY, 7, 2, "graph", s)
    stamps = [kf.stamp_ns for kf in s.seen]
    assert all(b - a == 500_000_000 for a, b in zip(stamps, stamps[1:]))
    assert stamps[0] == (1_600_000_000 + 2 * 1000) * 1_000_000_000
    assert s.seen[3].frame_token == "hw_l3_d1_s7_003"
    assert {len(kf.perception.occupancy) for kf in s.seen} == {5}


def test_recording_renders_frames_with_the_plan_drawn():
    frames = []
    s = Scripted(lambda kf: [(12.5 * k, 0.0) for k in range(1, 7)])
    run_episode(Setting(lanes=3, density=1.0, steps=2, vehicles=3), 1, 0, "graph", s, frames=frames)
    assert len(frames) == 5  # 4 keyframes and the end
    f = frames[1]
    assert f.ndim == 3 and f.shape[2] == 3 and f.mean() > 20  # the road, not a black frame
    red = (f[:, :, 0] > 200) & (f[:, :, 1] < 60) & (f[:, :, 2] < 60)
    assert red.sum() > 50  # the planned trajectory


def test_commands_map_onto_the_continuous_action_ranges():
    from highway_env_bridge.control import Command
    from highway_env_bridge.episode import to_action

    assert to_action(Command(0.0, 0.0, 0, 0))[0] == pytest.approx(2 * 9 / 14 - 1)
    assert to_action(Command(-9.0, 0.0, 0, 0)).tolist() == [-1.0, 0.0]
    assert to_action(Command(5.0, 0.2, 0, 0)).tolist() == pytest.approx([1.0, -0.2 / (3.141592653589793 / 4)])
    assert to_action(Command(-20.0, 3.0, 0, 0)).tolist() == [-1.0, -1.0]


def test_the_ego_brakes_as_hard_as_a_car_can():
    # a stop from 25 m/s within 2 s asks for 12.5 m/s²: the ego brakes at its 9 m/s² limit
    stop = Scripted(lambda kf: [(max(0.0, kf.speed * 0.5 * k - 6.25 * (0.5 * k) ** 2), 0.0)
                                 if 0.5 * k < kf.speed / 12.5 else (kf.speed ** 2 / 25.0, 0.0)
                                 for k in range(1, 7)])
    r = run_episode(EMPTY, 1, 0, "graph", stop)
    assert r["max_abs_accel"] == pytest.approx(9.0, abs=0.01)
