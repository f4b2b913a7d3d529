"""rosbag2 sqlite3 storage: bags written by `rosbags` (an independent writer) in sqlite3
are read by our reader exactly as their MCAP originals, and every consumer takes them.

The messages are the real ones of `bags/val` (ours, CDR), taken from the MCAP original,
checked against what `rosbags` reads from it, and written by `rosbags` into sqlite3 bags:
metadata versions 8 and 9 as rosbags writes them, zstd per message and per file, split
bags and older metadata versions (4 to 7) assembled from several rosbags-written `.db3`
files, and the older table layouts (no `message_definitions`/`metadata`/`schema`, no
`type_description_hash`, no `offered_qos_profiles`) made by dropping those from a
rosbags-written file. `rosbags`' own reader must accept every assembled bag too, so the
layouts are ones another implementation reads. `agent_driver info`, `eval`, `memory
build`, `export` and `ablate` give the same output on the sqlite3 copy as on the MCAP
original. Damaged `.db3` files (truncated, not a database, a table missing) give an error
that names the file, and never a panic.
"""

from __future__ import annotations

import json
import shutil
import sqlite3
import subprocess
import zlib
from pathlib import Path

import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore, get_types_from_msg
from conftest import agent_driver_binary

REPO = Path(__file__).resolve().parents[2]
VAL = REPO / 'bags/val'


def dump(tools, bag: Path, *args: str) -> tuple[int, dict]:
    return tools.dump(bag, '--crc', *args)


def message_key(m: dict) -> tuple:
    return (m['topic'], m['type'], m['log_time'], m['publish_time'], m['data_len'],
            m['data_crc32'])


def topic_view(t: dict) -> tuple:
    return (t['name'], t['type'], t['serialization_format'], t['message_count'],
            json.dumps(t['qos']), t['qos_error'])


@pytest.fixture(scope='module')
def val(tools):
    """bags/val as our MCAP reader yields it (messages in bag order), checked against
    rosbags' reading of the same file, plus each topic's definition and QoS from rosbags."""
    if not (VAL / 'metadata.yaml').is_file():
        pytest.skip('bags/val is not there')
    rc, ours = dump(tools, VAL)
    assert rc == 0, ours['damage']
    with AnyReader([VAL]) as reader:
        conns = {c.topic: c for c in reader.connections}
        theirs = sorted((c.topic, t, len(raw), zlib.crc32(raw))
                        for c, t, raw in reader.messages())
        raw_by_key = {}
        for c, t, raw in reader.messages():
            raw_by_key.setdefault((c.topic, t), []).append(bytes(raw))
    assert sorted((m['topic'], m['log_time'], m['data_len'], m['data_crc32'])
                  for m in ours['messages']) == theirs
    # rosbags needs a type hash (our bags leave it empty): computed from the definitions.
    store = get_typestore(Stores.EMPTY)
    for c in conns.values():
        store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
    hashes = {c.topic: store.hash_rihs01(c.msgtype) for c in conns.values()}
    return ours, conns, raw_by_key, hashes, store


def write_sqlite(path: Path, val, version: int = 9, compression: CompressionMode | None = None,
                 keep=lambda m: True) -> list[dict]:
    """Writes val's messages (those `keep` accepts, in bag order) with rosbags in sqlite3."""
    ours, conns, raw_by_key, hashes, _ = val
    taken = [m for m in ours['messages'] if keep(m)]
    writer = Writer(path, version=version, storage_plugin=StoragePlugin.SQLITE3)
    if compression is not None:
        writer.set_compression(compression, CompressionFormat.ZSTD)
    with writer:
        out = {}
        topics = {m['topic'] for m in taken}
        for t in ours['topics']:
            if t['name'] not in topics:
                continue
            c = conns[t['name']]
            out[t['name']] = writer.add_connection(
                c.topic, c.msgtype, msgdef=c.msgdef.data, rihs01=c.digest or hashes[c.topic],
                offered_qos_profiles=c.ext.offered_qos_profiles)
        seen: dict[tuple, int] = {}
        for m in taken:
            key = (m['topic'], m['log_time'])
            i = seen.get(key, 0)
            seen[key] = i + 1
            raw = raw_by_key[key][i]
            assert (len(raw), zlib.crc32(raw)) == (m['data_len'], m['data_crc32'])
            writer.write(out[m['topic']], m['log_time'], raw)
    return taken


def assert_same_as_original(tools, bag: Path, val, taken=None):
    ours = val[0]
    rc, got = dump(tools, bag)
    assert rc == 0, got['damage']
    assert got['damage'] == []
    assert got['storage_id'] == 'sqlite3'
    taken = ours['messages'] if taken is None else taken
    assert [message_key(m) for m in got['messages']] == [message_key(m) for m in taken]
    names = {m['topic'] for m in taken}
    want = [t for t in ours['topics'] if t['name'] in names]
    counts = {}
    for m in taken:
        counts[m['topic']] = counts.get(m['topic'], 0) + 1
    want = [dict(t, message_count=counts[t['name']]) for t in want]
    assert [topic_view(t) for t in got['topics']] == [topic_view(t) for t in want]
    # The definitions rosbags stored in message_definitions come back.
    for t in got['topics']:
        assert t['definition'] == val[1][t['name']].msgdef.data
        assert t['schema_encoding'] == 'ros2msg'
    return got


@pytest.mark.parametrize('version', [8, 9])
@pytest.mark.parametrize('compression', [None, CompressionMode.MESSAGE, CompressionMode.FILE],
                         ids=['plain', 'zstd-message', 'zstd-file'])
def test_rosbags_sqlite_copy_of_val_reads_like_the_original(tools, tmp_path, val, version,
                                                            compression):
    bag = tmp_path / 'copy'
    write_sqlite(bag, val, version, compression)
    files = sorted(p.name for p in bag.iterdir())
    if compression == CompressionMode.FILE:
        assert files == ['copy.db3.zstd', 'metadata.yaml']
    else:
        assert files == ['copy.db3', 'metadata.yaml']
    assert_same_as_original(tools, bag, val)
    if compression is None:
        # The bare .db3, without metadata.yaml, reads the same.
        assert_same_as_original(tools, bag / 'copy.db3', val)


def split_bag(tmp_path: Path, val, version: int, parts: int = 3) -> tuple[Path, list[dict]]:
    """A split sqlite3 bag: `parts` rosbags-written .db3 files of consecutive time ranges
    and one metadata.yaml of the given version."""
    ours = val[0]
    times = sorted({m['log_time'] for m in ours['messages']})
    bounds = [times[len(times) * i // parts] for i in range(parts)] + [times[-1] + 1]
    bag = tmp_path / f'split_v{version}'
    bag.mkdir()
    taken_all = []
    metas = []
    for i in range(parts):
        lo, hi = bounds[i], bounds[i + 1]
        part = tmp_path / f'part_v{version}_{i}'
        taken = write_sqlite(part, val, 9 if version >= 9 else 8,
                             keep=lambda m, lo=lo, hi=hi: lo <= m['log_time'] < hi)
        shutil.move(str(part / f'{part.name}.db3'), str(bag / f'split_v{version}_{i}.db3'))
        metas.append(yaml.safe_load((part / 'metadata.yaml').read_text())[
            'rosbag2_bagfile_information'])
        taken_all += taken
    info = metas[0]
    info['version'] = version
    info['relative_file_paths'] = [f'split_v{version}_{i}.db3' for i in range(parts)]
    info['message_count'] = len(taken_all)
    info['starting_time'] = {'nanoseconds_since_epoch': times[0]}
    info['duration'] = {'nanoseconds': times[-1] - times[0]}
    info['files'] = [{'path': f'split_v{version}_{i}.db3', 'starting_time': m['starting_time'],
                      'duration': m['duration'], 'message_count': m['message_count']}
                     for i, m in enumerate(metas)]
    counts = {}
    for m in taken_all:
        counts[m['topic']] = counts.get(m['topic'], 0) + 1
    for t in info['topics_with_message_count']:
        t['message_count'] = counts[t['topic_metadata']['name']]
        if version < 7:
            t['topic_metadata'].pop('type_description_hash', None)
    # Keys each version has (rosbag2's metadata_io): files from 5, custom_data from 6,
    # type_description_hash from 7, ros_distro from 8; the parts are written as version 8
    # (QoS as a YAML string) below 9.
    if version < 5:
        info.pop('files')
    if version < 6:
        info.pop('custom_data', None)
    if version < 8:
        info.pop('ros_distro', None)
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(
        {'rosbag2_bagfile_information': info}, sort_keys=False))
    return bag, taken_all


@pytest.mark.parametrize('version', [4, 5, 6, 7, 8, 9])
def test_split_bags_in_older_metadata_versions(tools, tmp_path, val, version):
    bag, taken = split_bag(tmp_path, val, version)
    # rosbags reads the assembled bag too, in the same time order.
    with AnyReader([bag]) as reader:
        assert len(reader.connections) == len(val[0]['topics'])
        assert sorted(t for _, t, _ in reader.messages()) == [m['log_time'] for m in taken]
    got = assert_same_as_original(tools, bag, val, taken)
    assert [Path(f).name for f in got['files']] == [f'split_v{version}_{i}.db3'
                                                    for i in range(3)]
    info = tools.info(bag)
    assert info.returncode == 0, info.stderr
    assert 'Storage id:        sqlite3' in info.stdout
    assert f'Messages:          {len(taken)}' in info.stdout


LAYOUT_CHANGES = {
    # Humble: no message_definitions, no metadata table, no type hash column.
    'humble': ['DROP TABLE message_definitions', 'DROP TABLE metadata',
               'ALTER TABLE topics DROP COLUMN type_description_hash',
               'UPDATE schema SET schema_version = 3'],
    # Foxy/Galactic: no schema table either.
    'foxy': ['DROP TABLE message_definitions', 'DROP TABLE metadata', 'DROP TABLE schema',
             'ALTER TABLE topics DROP COLUMN type_description_hash'],
    # Eloquent: no offered_qos_profiles.
    'eloquent': ['DROP TABLE message_definitions', 'DROP TABLE metadata', 'DROP TABLE schema',
                 'ALTER TABLE topics DROP COLUMN type_description_hash',
                 'ALTER TABLE topics DROP COLUMN offered_qos_profiles'],
}


@pytest.mark.parametrize('layout', sorted(LAYOUT_CHANGES))
def test_older_db3_layouts_as_bare_files(tools, tmp_path, val, layout):
    ours = val[0]
    first_scene = ours['messages'][0]['log_time'] + 20 * 500_000_000
    bag = tmp_path / 'copy'
    taken = write_sqlite(bag, val, keep=lambda m: m['log_time'] < first_scene)
    db = bag / 'copy.db3'
    con = sqlite3.connect(db)
    for sql in LAYOUT_CHANGES[layout]:
        con.execute(sql)
    con.commit()
    con.close()
    rc, got = dump(tools, db)
    assert rc == 0, got['damage']
    assert [message_key(m) for m in got['messages']] == [message_key(m) for m in taken]
    for t in got['topics']:
        assert t['definition'] == ''
        assert t['qos_error'] is None
        want_qos = [] if layout == 'eloquent' else next(
            x['qos'] for x in ours['topics'] if x['name'] == t['name'])
        assert t['qos'] == want_qos
    # rosbags reads the same file (older layouts are its business too); without stored
    # definitions it needs the types given.
    if layout != 'eloquent':
        with AnyReader([db.parent], default_typestore=val[4]) as reader:
            assert sum(1 for _ in reader.messages()) == len(taken)


def run_agent_driver(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(agent_driver_binary()), *args], capture_output=True, text=True,
                          cwd=REPO, timeout=600)


def without_storage_lines(text: str) -> list[str]:
    """`info` output without the lines that name the files, their size and the storage."""
    skip = ('Files:', 'Bag size:', 'Storage id:')
    lines = text.splitlines()
    out = []
    in_files = False
    for line in lines:
        if line.startswith('Files:'):
            in_files = True
            continue
        if in_files and line.startswith(' '):
            continue
        in_files = False
        if not line.startswith(skip):
            out.append(line)
    return out


@pytest.fixture(scope='module')
def val_sqlite(tmp_path_factory, val) -> Path:
    bag = tmp_path_factory.mktemp('sqlite') / 'val'
    write_sqlite(bag, val, 8)
    return bag


def test_agent_driver_info_is_the_same_on_the_sqlite_copy(val_sqlite):
    a, b = run_agent_driver('info', str(VAL)), run_agent_driver('info', str(val_sqlite))
    assert a.returncode == b.returncode == 0, b.stderr
    assert 'Storage id:        mcap' in a.stdout
    assert 'Storage id:        sqlite3' in b.stdout
    assert 'val.db3' in b.stdout
    assert without_storage_lines(b.stdout) == without_storage_lines(a.stdout)
    assert len(without_storage_lines(a.stdout)) > 10


def test_agent_driver_eval_is_the_same_on_the_sqlite_copy(tmp_path, val_sqlite):
    ja, jb = tmp_path / 'a.json', tmp_path / 'b.json'
    a = run_agent_driver('eval', '--scenario', str(VAL), '--baselines', '--json', str(ja))
    b = run_agent_driver('eval', '--scenario', str(val_sqlite), '--baselines', '--json',
                         str(jb))
    assert a.returncode == 0, a.stderr
    assert b.returncode == 0, b.stderr
    assert b.stdout == a.stdout
    ra, rb = json.loads(ja.read_text()), json.loads(jb.read_text())
    assert (ra.pop('scenario'), rb.pop('scenario')) == (str(VAL), str(val_sqlite))
    assert rb == ra
    assert ra['frames'] > 0 and ra['damage'] == [] and len(ra['runs']) == 3
    assert '| constant_velocity |' in a.stdout


def test_memory_build_and_export_are_the_same_on_the_sqlite_copy(tmp_path, val_sqlite):
    outs = {}
    for name, bag in (('mcap', VAL), ('sqlite', val_sqlite)):
        jsonl, store = tmp_path / f'{name}.jsonl', tmp_path / f'{name}.sqlite'
        r = run_agent_driver('memory', 'build', '--bags', str(bag), '--out', str(store),
                             '--jsonl', str(jsonl))
        assert r.returncode == 0, r.stderr
        export = tmp_path / f'{name}.export.jsonl'
        e = run_agent_driver('export', str(bag), '--out', str(export))
        assert e.returncode == 0, e.stderr
        outs[name] = (jsonl.read_text(), export.read_text())
    assert outs['sqlite'] == outs['mcap']
    assert outs['mcap'][0].count('\n') > 100
    assert outs['mcap'][1].count('\n') > 100


def test_ablate_is_the_same_on_the_sqlite_copy(val_sqlite):
    train = REPO / 'bags/train'
    if not (train / 'metadata.yaml').is_file():
        pytest.skip('bags/train is not there')
    outs = []
    for bag in (VAL, val_sqlite):
        r = run_agent_driver('ablate', '--bag', str(bag), '--train-bags', str(train))
        assert r.returncode == 0, r.stderr
        first, rest = r.stdout.split('\n', 1)
        assert str(bag) in first
        outs.append(rest)
    assert outs[1] == outs[0]
    assert '\nfull ' in outs[0]


# ------------------------------------------------------------------ damaged files

@pytest.fixture
def small_db3(tmp_path, val) -> Path:
    ours = val[0]
    first = ours['messages'][0]['log_time'] + 10 * 500_000_000
    bag = tmp_path / 'small'
    write_sqlite(bag, val, keep=lambda m: m['log_time'] < first)
    return bag / 'small.db3'


def assert_clear_error(tools, path: Path, *, expect: str):
    """dump_bag and bag_info fail or report damage, name the file, and do not panic."""
    info = tools.info(path)
    assert info.returncode in (1, 2), (info.returncode, info.stderr)
    assert 'panicked' not in info.stderr
    text = info.stdout + info.stderr
    assert str(path) in text, text
    assert expect in text, text
    r = run_agent_driver('info', str(path))
    assert r.returncode in (1, 2) and 'panicked' not in r.stderr
    assert str(path) in r.stdout + r.stderr


def test_not_a_database(tools, tmp_path):
    junk = tmp_path / 'junk.db3'
    junk.write_bytes(b'definitely not sqlite ' * 100)
    assert_clear_error(tools, junk, expect='not an SQLite 3 database')


def test_table_missing(tools, small_db3):
    con = sqlite3.connect(small_db3)
    con.execute('DROP TABLE messages')
    con.commit()
    con.close()
    assert_clear_error(tools, small_db3, expect='no `messages` table')


@pytest.mark.parametrize('fraction', [0.0, 0.01, 0.3, 0.6, 0.95])
def test_truncated_db3(tools, tmp_path, small_db3, fraction):
    data = small_db3.read_bytes()
    cut = tmp_path / 'cut.db3'
    cut.write_bytes(data[:int(len(data) * fraction)])
    proc = subprocess.run([str(tools.dump_bag), str(cut), '--crc'], capture_output=True,
                          text=True)
    assert 'panicked' not in proc.stderr
    if proc.returncode == 2:
        got = json.loads(proc.stdout)
        assert got['damage'] and all(d['file'] == str(cut) for d in got['damage'])
        assert any('truncated' in d['kind'] for d in got['damage'])
        # Whatever was kept is from the original, unchanged.
        rc, whole = dump(tools, small_db3)
        kept = {message_key(m) for m in whole['messages']}
        assert all(message_key(m) in kept for m in got['messages'])
    else:
        assert proc.returncode == 1, proc.stderr
        assert str(cut) in proc.stderr
    assert_clear_error(tools, cut, expect='sqlite3 storage')
