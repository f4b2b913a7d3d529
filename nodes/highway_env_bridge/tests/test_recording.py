"""Recorded episodes: the ground truth from what happened next, and the bags written by
rosbags read back with the independent mcap + mcap-ros2-support reader.

Needs our interface packages on the Python path (tests/env.sh)."""
import math

import numpy as np
import pytest

from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402

from highway_env_bridge.episode import Keyframe, Reply  # noqa: E402
from highway_env_bridge.frames import Pose2D  # noqa: E402
from highway_env_bridge.perception import GridSpec, Perception  # noqa: E402
from highway_env_bridge.recording import ground_truth, write_episode_bags  # noqa: E402

BASE = 1_600_000_000 * 1_000_000_000


def keyframes(n=8):
    """The ego at 20 m/s along map +y (yaw pi/2); one car 30 m ahead of it at 15 m/s."""
    out = []
    for k in range(n):
        t = 0.5 * k
        ego = Pose2D(0.0, 20.0 * t, math.pi / 2)
        grid = GridSpec()
        perception = Perception(occupancy=[np.zeros((grid.height, grid.width), np.int8)] * 5,
                                layers={"drivable": np.zeros((grid.height, grid.width), np.int8)})
        kf = Keyframe(k, t, BASE + int(t * 1e9), "hw_test", ego, 20.0, 0.0, 0.0, perception, 0.0, 0.0,
                      truth=[(0.0, 30.0 + 15.0 * t, math.pi / 2, 5.0, 2.0)])
        out.append((kf, Reply([(10.0 * j, 0.0) for j in range(1, 7)], source="embedded")))
    return out


def cell(g, x, y):
    return int((y - g.y_min) // g.resolution), int((x - g.x_min) // g.resolution)


def test_the_ground_truth_is_what_happened_next_in_base_link():
    kfs, g = keyframes(), GridSpec()
    future, vehicles, pedestrians = ground_truth(kfs, 0, g)
    assert len(future.poses) == 6
    # the ego drove 10 m per half second straight ahead of itself
    assert [(round(p.pose.position.x, 6), round(p.pose.position.y, 6)) for p in future.poses] == \
        [(10.0 * j, 0.0) for j in range(1, 7)]
    assert future.poses[0].header.stamp.nanosec == 500_000_000
    # the car ahead: 30 m + 7.5 m per half second, in base_link of keyframe 0
    assert list(vehicles.frame_times) == pytest.approx([0.5, 1.0, 1.5, 2.0, 2.5, 3.0])
    f1 = np.frombuffer(bytes(vehicles.frames[0].data), np.int8).reshape(g.height, g.width)
    assert f1[cell(g, 37.5, 0.0)] == 100 and f1[cell(g, 30.0, 0.0)] == 0
    assert not any(bytes(f.data).strip(b"\0") for f in pedestrians.frames)
    # the last 3 s of an episode have no complete future
    assert ground_truth(kfs, 2, g) is None and ground_truth(kfs, 1, g) is not None


def test_the_bags_read_back_with_mcap_ros2(tmp_path):
    kfs = keyframes()
    write_episode_bags(tmp_path / "ep", kfs, {}, GridSpec())
    assert not (tmp_path / "ep" / "plans").exists()  # no answers, no plan bag
    [mcap_file] = (tmp_path / "ep" / "scenario").glob("*.mcap")
    seen = []
    with mcap_file.open("rb") as f:
        for schema, channel, message, decoded in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            stamp = decoded.header.stamp.sec * 1_000_000_000 + decoded.header.stamp.nanosec
            assert message.log_time == stamp  # log time = the keyframe stamp
            seen.append((stamp, channel.topic))
    topics = [t for _, t in seen]
    assert topics.count("/agent_driver/scene") == 8
    assert topics.count("/ground_truth/ego_future") == 2
    # within a keyframe: odometry first, the SceneFrame last
    first = [t for s, t in seen if s == BASE]
    assert first[0] == "/localization/kinematic_state" and first[-1] == "/agent_driver/scene"
    assert "/ground_truth/occupancy/vehicles" in first
