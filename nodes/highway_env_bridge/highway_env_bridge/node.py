"""The bridge node (real rclpy): perception out, plans in, lockstep on simulated time.

Per keyframe it publishes, in docs/bags.md's order, odometry, acceleration, the mission
goal, detections, predictions, the occupancy forecast, the BEV map and last the
SceneFrame, all stamped with the keyframe's simulated time, then waits (bounded by
``--plan-timeout``; a timeout is counted as a miss, never a hang) for the PlanResult of
that stamp, and tracks the planner's ``/planning/trajectory`` of that stamp. ``/clock``
advances with every simulation step.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time
from pathlib import Path
from typing import Optional

# Only the standard library at import time: the command line (and its usage errors)
# works with any python3; numpy, highway-env and rclpy are loaded once they are needed.

#: The graph's input topics (the bridge waits for a subscriber on each before starting).
TOPICS = {
    "odom": "/localization/kinematic_state",
    "accel": "/localization/acceleration",
    "goal": "/planning/mission_goal",
    "det": "/perception/object_recognition/detection/objects",
    "pred": "/perception/object_recognition/objects",
    "occ": "/perception/occupancy/forecast",
    "map": "/perception/map/bev",
    "scene": "/agent_driver/scene",
}
PLAN_TOPIC = "/agent_driver/plan"
TRAJECTORY_TOPIC = "/planning/trajectory"
TRACE_TOPIC = "/agent_driver/trace"
ADD_EXPERIENCE = "/agent_driver/memory/add_experience"
#: While the graph has answered nothing yet, the first keyframe is sent again this often
#: (its first copy can reach a planner whose subscriptions are not matched yet).
FIRST_RESEND_S = 2.0


def parse_args(argv: list[str]) -> argparse.Namespace:
    """The bridge's command line (docs/closed_loop.md, "the bridge contract")."""
    p = argparse.ArgumentParser(prog="highway_env_bridge", description=__doc__.splitlines()[0])
    p.add_argument("--seeds", help="episode seeds, comma-separated, in order")
    p.add_argument("--lanes", type=int, default=4)
    p.add_argument("--density", type=float, default=2.0)
    p.add_argument("--steps", type=int, default=30, help="decision seconds per episode")
    p.add_argument("--policy", choices=["graph", "idm", "constant_velocity"], default="graph")
    p.add_argument("--variant", default=None, help="label written into the results")
    p.add_argument("--out", type=Path, help="directory for episodes.jsonl (and recordings)")
    p.add_argument("--plan-timeout", type=float, default=10.0)
    p.add_argument("--startup-timeout", type=float, default=60.0)
    p.add_argument("--max-misses", type=int, default=6,
                   help="keyframes in a row without a plan that end the episode as an error "
                        "(the graph is not answering)")
    p.add_argument("--record", action="store_true", help="an animated GIF per episode")
    p.add_argument("--learn", action="store_true",
                   help="add each finished episode's keyframes to the experience memory")
    p.add_argument("--sim-hz", type=int, default=10)
    # perception errors (perception.NoiseModel's defaults)
    p.add_argument("--position-noise", type=float, default=0.1, help="m, Gaussian sigma")
    p.add_argument("--speed-noise", type=float, default=0.2, help="m/s, Gaussian sigma")
    p.add_argument("--yaw-noise", type=float, default=0.01, help="rad, Gaussian sigma")
    p.add_argument("--miss-rate", type=float, default=0.0, help="probability an object is missed")
    p.add_argument("--plot-summary", type=Path, help="draw OUT/summary.json as a PNG (with --out FILE)")
    a = p.parse_args(argv)
    if a.plot_summary is None and (a.seeds is None or a.out is None):
        p.error("--seeds and --out are required")
    return a


def main(argv: Optional[list[str]] = None) -> int:
    """Entry point of the ``highway_env_bridge`` executable."""
    argv = sys.argv[1:] if argv is None else argv
    # rclpy's own arguments (--ros-args ...) are not ours
    ours = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    a = parse_args(ours)
    if a.plot_summary is not None:
        from .plot import plot_summary
        plot_summary(a.plot_summary, a.out)
        return 0
    from . import episode as ep
    from .perception import NoiseModel

    seeds = [int(s) for s in a.seeds.split(",") if s.strip()]
    a.out.mkdir(parents=True, exist_ok=True)
    setting = ep.Setting(lanes=a.lanes, density=a.density, steps=a.steps, sim_hz=a.sim_hz)
    noise = NoiseModel(a.position_noise, a.speed_noise, a.yaw_noise, a.miss_rate)
    variant = a.variant or a.policy
    bridge = None
    if a.policy == "graph":
        bridge = GraphBridge(argv, a.plan_timeout, a.startup_timeout, keep_answers=a.record,
                             max_misses=a.max_misses)
    signal.signal(signal.SIGALRM, _on_alarm)
    results = a.out / "episodes.jsonl"
    failures = 0
    try:
        for i, seed in enumerate(seeds):
            frames = [] if a.record else None
            kfs = [] if (a.record or (a.learn and bridge is not None)) else None
            planner = bridge if bridge is not None else (
                ep.ConstantVelocityPlanner() if a.policy == "constant_velocity" else None)
            on_step = bridge.publish_clock if bridge is not None else None
            # a watchdog: every wait inside is bounded, but should anything hang anyway the
            # episode ends as an error instead of the run never ending
            signal.alarm(int(episode_budget_s(a)))
            try:
                record = ep.run_episode(setting, seed, i, a.policy, planner, noise=noise,
                                        on_step=on_step, frames=frames, keyframes_out=kfs)
            except Exception as e:  # noqa: BLE001 — one broken episode must not end the run
                record = {"seed": seed, "policy": a.policy, "lanes": a.lanes,
                          "density": a.density, "steps": a.steps, "outcome": "error",
                          "error": f"{type(e).__name__}: {e}"}
            finally:
                signal.alarm(0)
            record["variant"] = variant
            record["experiences"] = bridge.experiences if (bridge and a.learn) else 0
            if record["outcome"] == "error":
                failures += 1
            if a.record:
                # OUT/episode-<seed>/: the GIF, the keyframe log, the scenario and plan bags
                ep_dir = a.out / f"episode-{seed}"
                ep_dir.mkdir(parents=True, exist_ok=True)
                answers = bridge.take_answers() if bridge is not None else {}
                try:
                    if frames:
                        write_gif(frames, ep_dir / "episode.gif")
                    if kfs:
                        write_keyframe_log(kfs, ep_dir / "keyframes.jsonl")
                        from .recording import write_episode_bags
                        from .perception import GridSpec
                        write_episode_bags(ep_dir, kfs, answers, GridSpec())
                except Exception as e:  # noqa: BLE001 — a failed recording loses only itself
                    print(f"highway_env_bridge: recording seed {seed} failed: {type(e).__name__}: {e}",
                          file=sys.stderr, flush=True)
            if bridge is not None:
                if a.learn and kfs is not None and record["outcome"] != "error":
                    bridge.learn(kfs, record)
                bridge.memory_keys.clear()
            with results.open("a") as f:
                f.write(json.dumps(record) + "\n")
            print(f"highway_env_bridge: episode {i + 1}/{len(seeds)} seed {seed} {record['outcome']} "
                  f"{record.get('sim_time', 0.0):.1f} s {record.get('mean_speed') or 0.0:.1f} m/s",
                  flush=True)
    finally:
        if bridge is not None:
            bridge.close()
    return 1 if failures else 0


class GraphNotAnswering(Exception):
    """The graph answered none of the last few keyframes."""


class MissesInARow:
    """Counts keyframes in a row without a plan; past the limit the episode ends as an
    error (a car tracking a plan seconds old is not driving, and a dead graph must not
    keep a run waiting a plan timeout per keyframe)."""

    def __init__(self, limit: int):
        self.limit = max(1, int(limit))
        self.count = 0

    def miss(self) -> None:
        """One more miss; raises GraphNotAnswering at the limit."""
        self.count += 1
        if self.count >= self.limit:
            n, self.count = self.count, 0
            raise GraphNotAnswering(f"the graph answered none of the last {n} keyframes")

    def answer(self) -> None:
        """A plan came: the count starts again."""
        self.count = 0


class EpisodeTimeout(Exception):
    """An episode ran past its watchdog budget."""


def _on_alarm(signum, frame):
    raise EpisodeTimeout("the episode ran past its watchdog budget")


def episode_budget_s(a: argparse.Namespace) -> float:
    """Generous wall-clock budget of one episode: every keyframe's plan timeout, one second
    of simulation per keyframe, and a minute."""
    return 2 * a.steps * (a.plan_timeout + 1.0) + 60.0


def write_gif(frames: list, path: Path) -> None:
    """An animated GIF of the rendered keyframes (0.25 s each: twice real time)."""
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=250, loop=0,
                   optimize=True)


def write_keyframe_log(kfs: list, path: Path) -> None:
    """One JSON line per keyframe: the ego, what perception reported, and the plan that
    came back (with its source and reason), so a recorded episode can be read afterwards."""
    with path.open("w") as f:
        for kf, reply in kfs:
            f.write(json.dumps({
                "index": kf.index, "stamp_ns": kf.stamp_ns, "sim_time": kf.sim_time,
                "ego": {"x": kf.ego.x, "y": kf.ego.y, "yaw": kf.ego.yaw, "speed": kf.speed,
                        "acceleration": kf.acceleration, "lane_lateral": kf.lane_lateral},
                "objects": [{"id": b.object_id, "x": round(b.x, 2), "y": round(b.y, 2),
                             "yaw": round(b.yaw, 3), "speed": round(b.speed, 2)}
                            for b in kf.perception.boxes],
                "plan": None if reply is None else {
                    "waypoints": [[round(x, 3), round(y, 3)] for x, y in reply.waypoints],
                    "source": reply.source, "reason": reply.reason,
                    "driving_plan": reply.driving_plan, "latency_ms": reply.latency_ms},
            }) + "\n")


class GraphBridge:
    """rclpy node: publishes keyframes, waits for their plans (the ``Planner`` of episode)."""

    def __init__(self, argv: list[str], plan_timeout: float, startup_timeout: float,
                 keep_answers: bool = False, max_misses: int = 6):
        from .perception import GridSpec

        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy, HistoryPolicy

        from agent_driver_msgs.msg import (BevMap, MissionGoal, OccupancyForecast, PlanResult,
                                           ReasoningTrace, SceneFrame)
        from agent_driver_msgs.srv import AddExperience
        from autoware_perception_msgs.msg import DetectedObjects, PredictedObjects
        from autoware_planning_msgs.msg import Trajectory
        from geometry_msgs.msg import AccelWithCovarianceStamped
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock

        rclpy.init(args=["highway_env_bridge"] + (argv[argv.index("--ros-args"):] if "--ros-args" in argv else []))
        self._rclpy = rclpy
        self.node = rclpy.create_node("highway_env_bridge")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
        types = {"odom": Odometry, "accel": AccelWithCovarianceStamped, "goal": MissionGoal,
                 "det": DetectedObjects, "pred": PredictedObjects, "occ": OccupancyForecast,
                 "map": BevMap, "scene": SceneFrame}
        self.pubs = {k: self.node.create_publisher(types[k], TOPICS[k], qos) for k in TOPICS}
        self.clock_pub = self.node.create_publisher(Clock, "/clock", qos)
        self.plans: dict[int, object] = {}
        self.trajectories: dict[int, object] = {}
        self.node.create_subscription(PlanResult, PLAN_TOPIC, self._on_plan, qos)
        self.node.create_subscription(Trajectory, TRAJECTORY_TOPIC, self._on_trajectory, qos)
        # the planner's memory keys by stamp (learning stores experiences under them)
        self.memory_keys: dict[int, dict] = {}
        self.node.create_subscription(ReasoningTrace, TRACE_TOPIC, self._on_trace, qos)
        self.add_experience = self.node.create_client(AddExperience, ADD_EXPERIENCE)
        self.plan_timeout = plan_timeout
        self.misses = MissesInARow(max_misses)
        # with --record: every answer (PlanResult, Trajectory) and trace by stamp
        self.keep_answers = keep_answers
        self.answers: dict[int, list] = {}
        self.traces: dict[int, object] = {}
        self.answered_any = False
        self.experiences = 0
        self.grid = GridSpec()
        self._wait_for_graph(startup_timeout)

    # ------------------------------------------------------------------ DDS plumbing
    def _on_plan(self, msg) -> None:
        self.plans[msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec] = msg

    def _on_trace(self, msg) -> None:
        from .learning import memory_key

        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        key = memory_key(msg)
        if key is not None:
            self.memory_keys[stamp] = key
        if self.keep_answers:
            self.traces[stamp] = msg

    def take_answers(self) -> dict:
        """The kept answers since the last call: stamp -> (PlanResult, Trajectory or None,
        ReasoningTrace or None)."""
        self._spin_for(0.2)  # the last trace may still be on its way
        out = {s: (r, t, self.traces.get(s)) for s, (r, t) in self.answers.items()}
        self.answers.clear()
        self.traces.clear()
        return out

    def _on_trajectory(self, msg) -> None:
        self.trajectories[msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec] = msg

    def _wait_for_graph(self, timeout: float) -> None:
        """Until every input topic has a subscriber and the plan topic a publisher (or
        ``timeout``: then it goes on, and the first keyframe is resent until answered)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            missing = [t for t in TOPICS.values() if self.node.count_subscribers(t) == 0]
            if self.node.count_publishers(PLAN_TOPIC) == 0:
                missing.append(PLAN_TOPIC)
            if not missing:
                # discovery done; give the matched endpoints a moment to exchange data
                self._spin_for(1.0)
                return
            self._spin_for(0.1)
        print(f"highway_env_bridge: the graph is not complete after {timeout:.0f} s "
              f"(missing {missing}); starting anyway", file=sys.stderr, flush=True)

    def _spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return
            self.executor.spin_once(timeout_sec=min(left, 0.05))

    def publish_clock(self, stamp_ns: int) -> None:
        """/clock at a simulation step's time."""
        from rosgraph_msgs.msg import Clock

        from .messages import stamp

        self.clock_pub.publish(Clock(clock=stamp(stamp_ns)))

    def close(self) -> None:
        """Ends the node."""
        self.node.destroy_node()
        self._rclpy.try_shutdown()

    # ------------------------------------------------------------------ lockstep
    def plan(self, kf):
        """Publishes ``kf`` (an ``episode.Keyframe``) and waits for its PlanResult: an
        ``episode.Reply``, or None after the timeout."""
        from . import episode as ep

        from .messages import keyframe_messages

        msgs = keyframe_messages(kf, self.grid)
        stamp = kf.stamp_ns
        self.publish_clock(stamp)
        sent = time.monotonic()
        self._publish(msgs)
        deadline = sent + self.plan_timeout
        last_send = sent
        while stamp not in self.plans:
            now = time.monotonic()
            if now >= deadline:
                print(f"highway_env_bridge: no plan for {kf.frame_token} within "
                      f"{self.plan_timeout:.1f} s (a miss)", file=sys.stderr, flush=True)
                self.misses.miss()
                return None
            if not self.answered_any and now - last_send >= FIRST_RESEND_S:
                self._publish(msgs)
                last_send = now
            self.executor.spin_once(timeout_sec=0.01)
        latency_ms = (time.monotonic() - sent) * 1000.0
        self.answered_any = True
        self.misses.answer()
        # the trajectory of the same stamp is published next to the PlanResult
        grace = time.monotonic() + 0.2
        while stamp not in self.trajectories and time.monotonic() < grace:
            self.executor.spin_once(timeout_sec=0.01)
        result = self.plans.pop(stamp)
        traj = self.trajectories.pop(stamp, None)
        if self.keep_answers:
            self.answers[stamp] = (result, traj)
        for old in [s for s in self.plans if s < stamp]:
            del self.plans[old]
        for old in [s for s in self.trajectories if s < stamp]:
            del self.trajectories[old]
        if traj is not None and len(traj.points) >= 7:
            waypoints = [(p.pose.position.x, p.pose.position.y) for p in traj.points[1:7]]
        else:
            waypoints = [(p.x, p.y) for p in result.waypoints]
        if len(waypoints) != 6 or not all(math.isfinite(c) for w in waypoints for c in w):
            print(f"highway_env_bridge: unusable plan for {kf.frame_token} "
                  f"({len(waypoints)} waypoints); a miss", file=sys.stderr, flush=True)
            return None
        return ep.Reply(waypoints, source=result.source, reason=result.reason,
                        driving_plan=result.driving_plan, latency_ms=latency_ms,
                        safety_candidate=getattr(result, "safety_candidate", ""))

    def _publish(self, msgs: list) -> None:
        for key, msg in msgs:
            self.pubs[key].publish(msg)

    # ------------------------------------------------------------------ learning
    def learn(self, kfs: list, record: dict) -> None:
        """Adds the episode's keyframes with a full 3 s driven future to the experience
        memory (AddExperience), unless the episode ended in a collision or off the road
        (its last 3 s would teach what led there)."""
        try:
            if record["outcome"] == "success":
                self._learn(kfs, record)
        finally:
            self.memory_keys.clear()

    def _add_experience(self, req, attempts: int = 3, timeout: float = 10.0):
        """One AddExperience call, sent again (the same request, so the same
        ``request_token``) when no answer came, e.g. memory_service was restarted: the
        token makes the retry store the experience once. None when no attempt was answered."""
        for attempt in range(attempts):
            if attempt and not self.add_experience.wait_for_service(timeout_sec=5.0):
                continue
            future = self.add_experience.call_async(req)
            end = time.monotonic() + timeout
            while not future.done() and time.monotonic() < end:
                self.executor.spin_once(timeout_sec=0.05)
            if future.done():
                return future.result()
            self.add_experience.remove_pending_request(future)
        return None

    def _learn(self, kfs: list, record: dict) -> None:
        from .learning import experiences_of

        if not self.add_experience.wait_for_service(timeout_sec=5.0):
            print("highway_env_bridge: no AddExperience service; nothing learnt",
                  file=sys.stderr, flush=True)
            return
        added = 0
        # the trace of the last keyframe may still be on its way
        self._spin_for(0.2)
        for req in experiences_of(kfs, record, self.memory_keys):
            r = self._add_experience(req)
            if r is not None and r.ok:
                added += 1
            elif r is not None:
                print(f"highway_env_bridge: experience {req.request_token} refused: {r.error}",
                      file=sys.stderr, flush=True)
        if added:  # an episode of experience only when something was stored
            self.experiences += 1
        print(f"highway_env_bridge: learnt {added} keyframes of seed {record['seed']}",
              file=sys.stderr, flush=True)


if __name__ == "__main__":
    sys.exit(main())
