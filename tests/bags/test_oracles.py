"""Bags written by `agent_driver_bag` are read by independent implementations, and bags
written by independent implementations are read by `agent_driver_bag`.

Oracles: `rosbags` (AnyReader on the bag directory and on the bare .mcap, its CDR
deserializer and its msgdef generator) and `mcap` + `mcap-ros2-support` (which decodes CDR
with the schema text stored in the file, so it also checks our schema concatenation).
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

REPO = Path(__file__).resolve().parents[2]
T0 = 1_700_000_000_000_000_000
HALF = 500_000_000
MISSION_GOAL_MSG = (REPO / 'msgs/agent_driver_msgs/msg/MissionGoal.msg').read_text()

# What write_sample writes, stated independently of the Rust code.
EXPECTED_TOPICS = {
    '/chatter': ('std_msgs/msg/String', 4, QosReliability.RELIABLE, QosDurability.VOLATILE, 10),
    '/localization/kinematic_state': (
        'nav_msgs/msg/Odometry', 4, QosReliability.BEST_EFFORT, QosDurability.VOLATILE, 5),
    '/planning/goal_pose': (
        'geometry_msgs/msg/PoseStamped', 1, QosReliability.RELIABLE,
        QosDurability.TRANSIENT_LOCAL, 1),
    '/agent_driver/mission_goal': (
        'agent_driver_msgs/msg/MissionGoal', 4, QosReliability.RELIABLE,
        QosDurability.VOLATILE, 1),
}


def typestore_with_ours():
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(MISSION_GOAL_MSG, 'agent_driver_msgs/msg/MissionGoal'))
    return store


def stamp_of(t: int) -> tuple[int, int]:
    return t // 1_000_000_000, t % 1_000_000_000


def check_message(topic: str, log_time: int, publish_time: int, msg) -> None:
    """Checks one decoded message against what write_sample intended.

    `msg` may be a rosbags dataclass or an mcap_ros2 dynamic object: both expose fields as
    attributes, arrays as sequences.
    """
    if topic == '/chatter':
        i = (log_time - T0) // HALF
        assert log_time == publish_time == T0 + i * HALF
        assert msg.data == f'hello {i}'
        return
    i = (publish_time - T0) // HALF
    t = T0 + i * HALF
    assert publish_time == t
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == stamp_of(t)
    if topic == '/localization/kinematic_state':
        assert log_time == t + 1_000
        assert msg.header.frame_id == 'map'
        assert msg.child_frame_id == 'base_link'
        p = msg.pose.pose.position
        assert (p.x, p.y, p.z) == (5.0 * i, -1.25, 0.0)
        q = msg.pose.pose.orientation
        assert (q.x, q.y, q.z, q.w) == (0.0, 0.0, 0.0, 1.0)
        assert len(msg.pose.covariance) == 36
        assert [float(c) for c in msg.pose.covariance] == [k * 0.01 + i for k in range(36)]
        assert [float(c) for c in msg.twist.covariance] == [-float(k) for k in range(36)]
        assert msg.twist.twist.linear.x == 10.0
        assert math.isclose(msg.twist.twist.angular.z, 0.1 * i)
    elif topic == '/agent_driver/mission_goal':
        assert log_time == t + 2_000
        assert msg.header.frame_id == 'base_link'
        assert msg.command == i % 3
    elif topic == '/planning/goal_pose':
        assert i == 3
        assert log_time == t + 3_000
        assert msg.header.frame_id == 'map'
        p = msg.pose.position
        assert (p.x, p.y, p.z) == (100.5, -20.25, 0.0)
        q = msg.pose.orientation
        assert (q.z, q.w) == (0.7071067811865476, 0.7071067811865476)
    else:
        pytest.fail(f'unexpected topic {topic}')


# ---------------------------------------------------------------- our bags, read by others


@pytest.fixture(scope='module', params=['zstd', 'lz4', 'none'])
def our_bag(request, tools, tmp_path_factory) -> Path:
    # A small chunk size forces several chunks, so chunk boundaries are exercised too.
    out = tmp_path_factory.mktemp(f'ours-{request.param}') / 'sample'
    return tools.write(out, '--compression', request.param, '--chunk-size', '700')


@pytest.mark.parametrize('target', ['directory', 'bare_mcap'])
def test_rosbags_reads_and_decodes_every_message(our_bag: Path, target: str):
    paths = [our_bag] if target == 'directory' else [next(our_bag.glob('*.mcap'))]
    seen = {}
    with AnyReader(paths, default_typestore=typestore_with_ours()) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == {
            k: v[0] for k, v in EXPECTED_TOPICS.items()}
        for conn in reader.connections:
            _, count, reliability, durability, depth = EXPECTED_TOPICS[conn.topic]
            assert conn.msgcount == count
            qos = conn.ext.offered_qos_profiles
            assert len(qos) == 1
            assert qos[0].reliability == reliability
            assert qos[0].durability == durability
            assert qos[0].history == QosHistory.KEEP_LAST
            assert qos[0].depth == depth
            assert conn.ext.serialization_format == 'cdr'
        last = 0
        for conn, log_time, raw in reader.messages():
            assert log_time >= last, 'messages must come in log-time order'
            last = log_time
            msg = reader.deserialize(raw, conn.msgtype)
            # rosbags does not give publish_time; recover it from the header stamp.
            if conn.topic == '/chatter':
                publish = log_time
            else:
                publish = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            check_message(conn.topic, log_time, publish, msg)
            seen[conn.topic] = seen.get(conn.topic, 0) + 1
    assert seen == {k: v[1] for k, v in EXPECTED_TOPICS.items()}


def test_mcap_ros2_decodes_with_the_embedded_schemas(our_bag: Path):
    mcap_path = next(our_bag.glob('*.mcap'))
    store = typestore_with_ours()
    with mcap_path.open('rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert summary.statistics.message_count == 13
        assert summary.statistics.channel_count == 4
        assert summary.statistics.schema_count == 4
        assert summary.statistics.message_start_time == T0
        assert summary.statistics.message_end_time == T0 + 3 * HALF + 3_000
        assert len(summary.chunk_indexes) > 1
        for schema in summary.schemas.values():
            assert schema.encoding == 'ros2msg'
            # The schema text (root type plus one MSG: block per dependency) defines exactly
            # the types rosbags knows, field for field.
            defined = get_types_from_msg(schema.data.decode(), schema.name)
            assert schema.name in defined
            for name, fields in defined.items():
                assert fields == store.fielddefs[name], name
        for channel in summary.channels.values():
            assert channel.message_encoding == 'cdr'
            assert summary.schemas[channel.schema_id].name == EXPECTED_TOPICS[channel.topic][0]
            assert 'history: 1' in channel.metadata['offered_qos_profiles']
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        serialized = yaml.safe_load(metadata['rosbag2']['serialized_metadata'])
        assert serialized['version'] == 8
        assert serialized['message_count'] == 13
        count = 0
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert message.data[:4] == b'\x00\x01\x00\x00'
            check_message(channel.topic, message.log_time, message.publish_time, decoded)
            count += 1
        assert count == 13


def test_metadata_yaml_matches_what_rosbags_writes(sample_bag: Path, tmp_path: Path):
    """Write the same topics and messages with rosbags and compare the two metadata.yaml."""
    ours = yaml.safe_load((sample_bag / 'metadata.yaml').read_text())
    store = typestore_with_ours()
    ref_dir = tmp_path / 'ref'
    inf = QosTime(9223372036, 854775807)

    def qos(rel, dur, depth):
        return Qos(QosHistory.KEEP_LAST, depth, rel, dur, inf, inf, QosLiveliness.AUTOMATIC,
                   inf, False)

    with AnyReader([sample_bag], default_typestore=store) as reader, \
            Writer(ref_dir, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {}
        for topic, (msgtype, _, rel, dur, depth) in EXPECTED_TOPICS.items():
            conns[topic] = writer.add_connection(
                topic, msgtype, typestore=store, offered_qos_profiles=[qos(rel, dur, depth)])
        for conn, log_time, raw in reader.messages():
            writer.write(conns[conn.topic], log_time, raw)
    theirs = yaml.safe_load((ref_dir / 'metadata.yaml').read_text())

    a = ours['rosbag2_bagfile_information']
    b = theirs['rosbag2_bagfile_information']
    assert sorted(a) == sorted(b)
    for key in ('version', 'storage_identifier', 'duration', 'starting_time', 'message_count',
                'compression_format', 'compression_mode', 'custom_data'):
        assert a[key] == b[key], key
    assert a['relative_file_paths'] == ['sample_0.mcap']
    assert b['relative_file_paths'] == ['ref.mcap']
    for fa, fb in zip(a['files'], b['files'], strict=True):
        assert sorted(fa) == sorted(fb)
        assert {k: v for k, v in fa.items() if k != 'path'} == \
            {k: v for k, v in fb.items() if k != 'path'}
    ta = {t['topic_metadata']['name']: t for t in a['topics_with_message_count']}
    tb = {t['topic_metadata']['name']: t for t in b['topics_with_message_count']}
    assert ta.keys() == tb.keys()
    for name in ta:
        x, y = ta[name], tb[name]
        assert x['message_count'] == y['message_count']
        assert sorted(x['topic_metadata']) == sorted(y['topic_metadata'])
        for key in ('name', 'type', 'serialization_format'):
            assert x['topic_metadata'][key] == y['topic_metadata'][key]
        # Both are v8 strings with integer enums; the YAML layout differs, the content not.
        assert isinstance(x['topic_metadata']['offered_qos_profiles'], str)
        assert yaml.safe_load(x['topic_metadata']['offered_qos_profiles']) == \
            yaml.safe_load(y['topic_metadata']['offered_qos_profiles'])


# ---------------------------------------------------------------- others' bags, read by us


def _qos(depth, rel, dur):
    inf = QosTime(0, 0)
    return Qos(QosHistory.KEEP_LAST, depth, rel, dur, inf, inf, QosLiveliness.AUTOMATIC, inf,
               False)


def write_rosbags_bag(path: Path, version: int):
    """A rosbags-written bag; returns {topic: [(log_time, cdr bytes)]} as written."""
    store = typestore_with_ours()
    Odometry = store.types['nav_msgs/msg/Odometry']
    String = store.types['std_msgs/msg/String']
    Header = store.types['std_msgs/msg/Header']
    Time = store.types['builtin_interfaces/msg/Time']
    MissionGoal = store.types['agent_driver_msgs/msg/MissionGoal']
    PoseWithCovariance = store.types['geometry_msgs/msg/PoseWithCovariance']
    TwistWithCovariance = store.types['geometry_msgs/msg/TwistWithCovariance']
    Pose = store.types['geometry_msgs/msg/Pose']
    Point = store.types['geometry_msgs/msg/Point']
    Quaternion = store.types['geometry_msgs/msg/Quaternion']
    Twist = store.types['geometry_msgs/msg/Twist']
    Vector3 = store.types['geometry_msgs/msg/Vector3']
    import numpy as np

    written: dict[str, list[tuple[int, bytes]]] = {}
    with Writer(path, version=version, storage_plugin=StoragePlugin.MCAP) as writer:
        c_str = writer.add_connection(
            '/text', String.__msgtype__, typestore=store,
            offered_qos_profiles=[_qos(7, QosReliability.BEST_EFFORT, QosDurability.VOLATILE)])
        c_odom = writer.add_connection(
            '/odom', Odometry.__msgtype__, typestore=store,
            offered_qos_profiles=[_qos(3, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL)])
        c_goal = writer.add_connection('/goal', MissionGoal.__msgtype__, typestore=store)
        for i in range(5):
            t = T0 + i * HALF
            header = Header(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id='odom')
            items = [
                (c_str, t, String(data=f'text {i} ' + 'x' * i)),
                (c_odom, t + 10, Odometry(
                    header=header, child_frame_id='base_link',
                    pose=PoseWithCovariance(
                        pose=Pose(position=Point(x=float(i), y=2.0, z=3.0),
                                  orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                        covariance=np.arange(36, dtype=np.float64) * i),
                    twist=TwistWithCovariance(
                        twist=Twist(linear=Vector3(x=1.0, y=0.0, z=0.0),
                                    angular=Vector3(x=0.0, y=0.0, z=0.5)),
                        covariance=np.zeros(36, dtype=np.float64)))),
                (c_goal, t + 20, MissionGoal(header=header, command=2)),
            ]
            for conn, when, msg in items:
                raw = bytes(store.serialize_cdr(msg, conn.msgtype))
                writer.write(conn, when, raw)
                written.setdefault(conn.topic, []).append((when, raw))
    return written


@pytest.mark.parametrize('version', [8, 9])
@pytest.mark.parametrize('target', ['directory', 'bare_mcap'])
def test_we_read_bags_written_by_rosbags(tools, tmp_path: Path, version: int, target: str):
    bag = tmp_path / 'rb'
    written = write_rosbags_bag(bag, version)
    path = bag if target == 'directory' else next(bag.glob('*.mcap'))
    rc, dump = tools.dump(path)
    assert rc == 0, dump['damage']
    assert dump['damage'] == []
    topics = {t['name']: t for t in dump['topics']}
    assert {k: v['type'] for k, v in topics.items()} == {
        '/text': 'std_msgs/msg/String', '/odom': 'nav_msgs/msg/Odometry',
        '/goal': 'agent_driver_msgs/msg/MissionGoal'}
    assert {k: v['message_count'] for k, v in topics.items()} == {'/text': 5, '/odom': 5,
                                                                    '/goal': 5}
    # QoS: v8 stores integers in the channel metadata, v9 names; both must parse.
    assert topics['/text']['qos'] == [
        {'history': 'keep_last', 'depth': 7, 'reliability': 'best_effort',
         'durability': 'volatile'}]
    assert topics['/odom']['qos'] == [
        {'history': 'keep_last', 'depth': 3, 'reliability': 'reliable',
         'durability': 'transient_local'}]
    assert topics['/goal']['qos'] == []
    assert all(t['qos_error'] is None for t in dump['topics'])
    got: dict[str, list[tuple[int, bytes]]] = {}
    last = 0
    for m in dump['messages']:
        assert m['log_time'] >= last
        last = m['log_time']
        got.setdefault(m['topic'], []).append((m['log_time'], bytes.fromhex(m['data'])))
    assert got == written


def test_we_read_bags_written_by_mcap_ros2(tools, tmp_path: Path):
    from mcap_ros2.writer import Writer as McapRos2Writer

    store = typestore_with_ours()
    path = tmp_path / 'foreign.mcap'
    pose_def = store.generate_msgdef('geometry_msgs/msg/PoseStamped', ros_version=2)[0]
    goal_def = store.generate_msgdef('agent_driver_msgs/msg/MissionGoal', ros_version=2)[0]
    with path.open('wb') as f:
        writer = McapRos2Writer(f, chunk_size=256)
        pose_schema = writer.register_msgdef('geometry_msgs/msg/PoseStamped', pose_def)
        goal_schema = writer.register_msgdef('agent_driver_msgs/msg/MissionGoal', goal_def)
        # Written out of log-time order on purpose: our reader must sort.
        for i in reversed(range(6)):
            t = T0 + i * HALF
            hdr = {'stamp': {'sec': t // 10**9, 'nanosec': t % 10**9}, 'frame_id': f'f{i}'}
            writer.write_message('/pose', pose_schema, {
                'header': hdr,
                'pose': {'position': {'x': i * 1.5, 'y': -i, 'z': 0.25},
                         'orientation': {'x': 0.0, 'y': 0.0, 'z': 0.0, 'w': 1.0}}},
                log_time=t, publish_time=t - 7)
            if i % 2 == 0:
                writer.write_message('/goal', goal_schema,
                                     {'header': hdr, 'command': i // 2}, log_time=t + 1,
                                     publish_time=t)
        writer.finish()

    rc, dump = tools.dump(path)
    assert rc == 0, dump['damage']
    topics = {t['name']: t for t in dump['topics']}
    assert topics['/pose']['type'] == 'geometry_msgs/msg/PoseStamped'
    assert topics['/pose']['message_count'] == 6
    assert topics['/goal']['message_count'] == 3
    assert topics['/pose']['definition'] == pose_def
    times = [m['log_time'] for m in dump['messages']]
    assert times == sorted(times)
    assert len(times) == 9
    for m in dump['messages']:
        msg = store.deserialize_cdr(bytes.fromhex(m['data']), m['type'])
        i = (m['log_time'] - T0) // HALF
        assert msg.header.frame_id == f'f{i}'
        if m['topic'] == '/pose':
            assert m['publish_time'] == m['log_time'] - 7
            assert (msg.pose.position.x, msg.pose.position.y) == (i * 1.5, -i)
        else:
            assert msg.command == i // 2


# ---------------------------------------------------------------- filters, info, damage


def test_topic_filter_and_start_offset(tools, sample_bag: Path):
    _, dump = tools.dump(sample_bag, '--topic', '/chatter', '--start-offset', '0.6')
    assert [(m['topic'], m['log_time']) for m in dump['messages']] == [
        ('/chatter', T0 + 2 * HALF), ('/chatter', T0 + 3 * HALF)]


def test_bag_info_reports_counts_and_types(tools, sample_bag: Path):
    proc = tools.info(sample_bag)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert 'Messages:          13' in out
    assert 'Duration:          1.500003000s' in out
    assert 'Start:             Nov 14 2023 22:13:20.000000000 UTC (1700000000.000000000)' in out
    line = next(x for x in out.splitlines() if '/localization/kinematic_state' in x)
    assert 'Type: nav_msgs/msg/Odometry' in line
    assert 'Count: 4 ' in line
    assert 'Serialization Format: cdr' in line


def test_truncated_bag_keeps_a_prefix_and_reports_where(tools, sample_bag: Path,
                                                        tmp_path: Path):
    _, full = tools.dump(sample_bag)
    full_msgs = full['messages']
    src = next(sample_bag.glob('*.mcap'))
    data = src.read_bytes()
    for cut in (9, 40, len(data) // 3, len(data) // 2, len(data) - 30, len(data) - 1):
        bag = tmp_path / f'cut{cut}'
        bag.mkdir()
        (bag / src.name).write_bytes(data[:cut])
        rc, dump = tools.dump(bag)
        assert rc == 2, cut
        assert dump['damage'], cut
        assert all(d['offset'] <= cut for d in dump['damage'])
        # Every recovered message is one of the originals, byte for byte.
        recovered = [(m['topic'], m['log_time'], m['data']) for m in dump['messages']]
        originals = {(m['topic'], m['log_time'], m['data']) for m in full_msgs}
        assert set(recovered) <= originals
        assert tools.info(bag).returncode == 2


def test_recorder_crash_without_metadata_yaml_is_readable(tools, sample_bag: Path,
                                                          tmp_path: Path):
    bag = tmp_path / 'crashed'
    shutil.copytree(sample_bag, bag)
    (bag / 'metadata.yaml').unlink()
    rc, dump = tools.dump(bag)
    assert rc == 0
    assert len(dump['messages']) == 13
