"""Learning from driving: a finished episode's keyframes as AddExperience requests.

The memory key of a keyframe is taken from the planner's own ReasoningTrace (its
``memory`` step carries the ego-state, mission-goal and history vectors it queried the
memory with), so the bridge never re-derives the planner's encoding; the stored
trajectory is what the ego then actually drove over the next 3 s, in base_link of that
keyframe.
"""

from __future__ import annotations

import json
from typing import Iterable, Optional

#: Waypoints of an experience: 0.5 ... 3.0 s after its keyframe.
HORIZON = 6


def memory_key(trace) -> Optional[dict]:
    """The ``ego_state`` / ``mission_goal`` / ``history`` the planner queried with, from a
    ReasoningTrace (None when it has no memory step, e.g. with experience off)."""
    for step in trace.steps:
        if step.stage == "memory" and step.tool_name.startswith("query_memory"):
            try:
                args = json.loads(step.arguments)
            except ValueError:
                return None
            if all(k in args for k in ("ego_state", "mission_goal", "history")):
                return args
    return None


def describe(kf) -> str:
    """A short scenario text for the stored experience."""
    ahead = [b for b in kf.perception.boxes if b.x > 0 and abs(b.y) < 2.0]
    lead = min(ahead, key=lambda b: b.x, default=None)
    lead_text = (f"leading {lead.label} {lead.x:.1f} m ahead at {lead.speed:.1f} m/s"
                 if lead else "no vehicle ahead in the ego lane")
    return (f"highway-env {kf.scene_token} keyframe {kf.index}: ego at {kf.speed:.1f} m/s, "
            f"{len(kf.perception.boxes)} vehicles perceived, {lead_text}.")


def driven_waypoints(kfs: list, k: int) -> Optional[list]:
    """The ego's positions at keyframes k+1 .. k+6 in base_link of keyframe k."""
    if k + HORIZON >= len(kfs):
        return None
    origin = kfs[k][0].ego
    return [origin.to_local(kfs[k + j][0].ego.x, kfs[k + j][0].ego.y) for j in range(1, HORIZON + 1)]


def request_token(record: dict, kf) -> str:
    """AddExperience ``request_token`` of a keyframe: the variant, the scene token (which
    names lanes, density and the episode seed) and the keyframe index. It depends only
    on what was driven, not on when or in which run position, so a learning step that is
    retried (a lost answer, a restarted memory_service, the same episode learnt again)
    is stored once and answered with the original id."""
    return f"highway-env:{record.get('variant', '')}:{kf.scene_token}:kf{kf.index}"


def experiences_of(kfs: list, record: dict, keys: dict) -> Iterable:
    """AddExperience requests for every keyframe with a memory key and a full driven
    future. ``kfs``: (Keyframe, Reply | None) pairs in order; ``keys``: memory keys by stamp."""
    from agent_driver_msgs.srv import AddExperience
    from geometry_msgs.msg import Point

    from .messages import stamp

    for k, (kf, reply) in enumerate(kfs):
        key = keys.get(kf.stamp_ns)
        driven = driven_waypoints(kfs, k)
        if key is None or driven is None:
            continue
        req = AddExperience.Request()
        req.ego_state = [float(v) for v in key["ego_state"]]
        req.mission_goal = [float(v) for v in key["mission_goal"]]
        req.history = [float(v) for v in key["history"]]
        req.description = describe(kf)
        req.driving_plan = reply.driving_plan if reply is not None else ""
        req.trajectory = [Point(x=float(x), y=float(y), z=0.0) for x, y in driven]
        req.source_bag = f"highway-env:{record.get('variant', '')}:{kf.scene_token}"
        req.source_stamp = stamp(kf.stamp_ns)
        req.request_token = request_token(record, kf)
        yield req
