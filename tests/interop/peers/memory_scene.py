"""Experiences and queries for the memory_service interop tests, with hand-computed answers.

Stage one ranks by distance = 1 * |d ego|^2 + 10 * |d goal|^2 + 1 * |d history|^2 (the
node's default weights), score = exp(-distance). For QUERY below:
  E1 (ego v 1.0, forward):  2 x 1.0^2 (vx and v0)              = 2.0
  E2 (ego v 2.0, left):     10 x ((1-0)^2 + (0-1)^2)            = 20.0
  E3 (ego v 2.5, forward):  2 x 0.5^2 + its history's 13.75     = 14.25
so the order is E1, E3, E2 and E1 is chosen.
"""

import math
from pathlib import Path

import yaml

FORWARD = [0.0, 0.0, 1.0]
LEFT = [0.0, 1.0, 0.0]


def ego(v0):
    return [v0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, v0, 0.0]


def trajectory(step):
    return [(0.0, step * (i + 1), 0.0) for i in range(6)]


EXPERIENCES = [
    {"name": "E1", "ego_state": ego(1.0), "mission_goal": FORWARD, "history": [0.0] * 10,
     "description": "Ego at 2 m/s on a straight road, a parked car on the right.",
     "driving_plan": "MOVE FORWARD WITH A CONSTANT SPEED", "trajectory": trajectory(1.0),
     "source_bag": "bags/train_a.mcap", "source_stamp": (1_700_000_001, 5)},
    {"name": "E2", "ego_state": ego(2.0), "mission_goal": LEFT, "history": [0.0] * 10,
     "description": "Ego at 4 m/s before a junction, turning left — ünïcode kept.",
     "driving_plan": "TURN LEFT", "trajectory": [(0.0, 2.0, 0.0), (0.5, 4.0, 0.0), (1.5, 5.5, 0.0),
                                                  (3.0, 6.5, 0.0), (4.5, 7.0, 0.0), (6.0, 7.2, 0.0)],
     "source_bag": "bags/train_b.mcap", "source_stamp": (1_700_000_002, 999_999_999)},
    {"name": "E3", "ego_state": ego(2.5), "mission_goal": FORWARD, "history": [0.0, -2.5, 0.0, -2.0, 0.0, -1.5,
                                                                              0.0, -1.0, 0.0, -0.5],
     "description": "Ego at 5 m/s, a cyclist ahead in the lane.",
     "driving_plan": "MOVE FORWARD WITH A DECELERATION", "trajectory": trajectory(2.25),
     "source_bag": "", "source_stamp": (0, 0)},
]
# E3's history differs from the query's zeros: 2.5^2 + 2^2 + 1.5^2 + 1^2 + 0.5^2 = 13.75
QUERY = {"ego_state": ego(2.0), "mission_goal": FORWARD, "history": [0.0] * 10}
DISTANCES = {"E1": 2.0, "E2": 20.0, "E3": 0.5 + 13.75}
ORDER = ["E1", "E3", "E2"]
SCORES = {k: math.exp(-d) for k, d in DISTANCES.items()}


def commonsense_text(repo: Path, *set_names):
    """The node's commonsense text for these sets: `*****Title:*****` then `- rule` lines."""
    sets = {}
    for f in sorted((repo / "params" / "commonsense").glob("*.yaml")):
        sets.update(yaml.safe_load(f.read_text())["sets"])
    blocks = []
    for name in set_names:
        s = sets[name]
        blocks.append(f"*****{s['title']}:*****\n" + "".join(f"- {r}\n" for r in s["rules"]))
    return "\n".join(blocks)
