"""Golden CDR and schema tests: our generated Rust types against the Python `rosbags`
package, an independent ROS 2 CDR implementation.

Standard types come from rosbags' own Jazzy typestore (independent of our vendored
.msg copies); agent_driver_msgs and the vendored Autoware types are registered into
rosbags from the .msg text, so rosbags' parser and encoder check the bytes our
generated structs produce (field order, alignment, sequences, fixed arrays, strings,
empty messages, service halves).
"""
from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore, get_types_from_msg
from rosbags.typesys.base import Nodetype

REPO = Path(__file__).resolve().parents[2]
SAMPLES_PER_TYPE = 5
STANDARD_PACKAGES = {
    "builtin_interfaces", "std_msgs", "geometry_msgs", "nav_msgs", "diagnostic_msgs",
    "rcl_interfaces", "rosgraph_msgs", "std_srvs", "unique_identifier_msgs",
}


def tool() -> str:
    bin_dir = Path(os.environ.get("AGENT_DRIVER_BIN_DIR", REPO / "target" / "debug"))
    path = bin_dir / "interfaces_tool"
    if not path.exists():
        pytest.fail(f"{path} missing: build with `cargo build -p agent_driver_interfaces`")
    return str(path)


def run_tool(*args: str, stdin: str | None = None) -> list[dict]:
    out = subprocess.run([tool(), *args], input=stdin, capture_output=True, text=True,
                         check=True, timeout=120).stdout
    return [json.loads(line) for line in out.splitlines() if line.strip()]


def split_srv(text: str) -> tuple[str, str]:
    lines = text.splitlines()
    sep = next(i for i, l in enumerate(lines) if l.split("#")[0].strip() == "---")
    return "\n".join(lines[:sep]) + "\n", "\n".join(lines[sep + 1:]) + "\n"


def interface_dirs():
    yield from sorted((REPO / "msgs" / "vendor").iterdir())
    yield REPO / "msgs" / "agent_driver_msgs"


@pytest.fixture(scope="module")
def store():
    ts = get_typestore(Stores.ROS2_JAZZY)
    add = {}
    for pkg_dir in interface_dirs():
        if not pkg_dir.is_dir():
            continue
        pkg = pkg_dir.name
        for f in sorted(pkg_dir.glob("msg/*.msg")):
            name = f"{pkg}/msg/{f.stem}"
            if pkg in STANDARD_PACKAGES and name in ts.types:
                continue  # keep rosbags' own, independent definition
            add.update(get_types_from_msg(f.read_text(), name))
        for f in sorted(pkg_dir.glob("srv/*.srv")):
            req, resp = split_srv(f.read_text())
            for half, text in (("Request", req), ("Response", resp)):
                # parse as pkg/msg/... so same-package names resolve, then file the
                # halves under pkg/srv/ as ROS names them
                types = get_types_from_msg(text, f"{pkg}/msg/{f.stem}_{half}")
                add.update({k.replace(f"{pkg}/msg/{f.stem}_", f"{pkg}/srv/{f.stem}_"): v
                            for k, v in types.items()})
    ts.register(add)
    return ts


NUMPY = {
    "bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8, "uint8": np.uint8,
    "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32,
    "int64": np.int64, "uint64": np.uint64, "float32": np.float32, "float64": np.float64,
}


def build(ts, typename: str, value: dict):
    """JSON value (field names as in .msg) -> rosbags message object."""
    _, fields = ts.fielddefs[typename]
    kwargs = {}
    for name, desc in fields:
        kwargs[name] = build_field(ts, desc, value[name])
    return ts.types[typename](**kwargs)


def build_field(ts, desc, v):
    kind, detail = desc
    if kind == Nodetype.BASE:
        # ROS 2 `byte` is an octet; rosbags models it as int8 (the ROS 1 meaning):
        # same wire byte, other reading.
        return v - 256 if detail[0] == "byte" and v > 127 else v
    if kind == Nodetype.NAME:
        return build(ts, detail, v)
    sub, _ = detail
    if sub[0] == Nodetype.BASE and sub[1][0] in NUMPY:
        return np.array(v, dtype=NUMPY[sub[1][0]]).view(NUMPY[sub[1][0]] if sub[1][0] != "byte" else np.int8)
    return [build_field(ts, sub, x) for x in v]


def to_plain(ts, typename: str, msg) -> dict:
    """rosbags message object -> JSON-like value, for comparison."""
    _, fields = ts.fielddefs[typename]
    return {name: plain_field(ts, desc, getattr(msg, name)) for name, desc in fields}


def plain_field(ts, desc, v):
    kind, detail = desc
    if kind == Nodetype.BASE:
        v = v.item() if hasattr(v, "item") else v
        return v & 0xFF if detail[0] == "byte" else v
    if kind == Nodetype.NAME:
        return to_plain(ts, detail, v)
    sub, _ = detail
    return [plain_field(ts, sub, x) for x in v]


@pytest.fixture(scope="module")
def samples():
    rows = run_tool("samples", str(SAMPLES_PER_TYPE))
    errors = [r for r in rows if "error" in r]
    assert not errors, errors[:3]
    return rows


def test_every_type_is_covered(samples, store):
    types = {r["type"] for r in samples}
    assert len(types) >= 90
    missing = [t for t in types if t not in store.types]
    assert not missing, f"rosbags does not know {missing}"
    for pkg in ("agent_driver_msgs", "autoware_perception_msgs", "autoware_planning_msgs",
                "nav_msgs", "rcl_interfaces", "std_srvs"):
        assert any(t.startswith(pkg + "/") for t in types), pkg


def test_rust_bytes_equal_rosbags_bytes(samples, store):
    mismatches = []
    for row in samples:
        msg = build(store, row["type"], row["value"])
        theirs = bytes(store.serialize_cdr(msg, row["type"])).hex()
        if theirs != row["cdr"]:
            mismatches.append((row["type"], row["k"], row["cdr"][:80], theirs[:80]))
    assert not mismatches, f"{len(mismatches)} mismatches, first: {mismatches[:3]}"


def test_rosbags_decodes_rust_bytes(samples, store):
    for row in samples:
        decoded = store.deserialize_cdr(bytes.fromhex(row["cdr"]), row["type"])
        assert to_plain(store, row["type"], decoded) == row["value"], (row["type"], row["k"])


def test_rust_decodes_rosbags_bytes(samples, store):
    requests = []
    for row in samples:
        msg = build(store, row["type"], row["value"])
        requests.append({"type": row["type"], "cdr": bytes(store.serialize_cdr(msg, row["type"])).hex()})
    answers = run_tool("decode", stdin="\n".join(json.dumps(r) for r in requests) + "\n")
    assert len(answers) == len(samples)
    for row, ans in zip(samples, answers):
        assert "error" not in ans, ans
        assert ans["value"] == row["value"], (row["type"], row["k"])


def test_big_endian_payloads_decode(store):
    ts = store
    msg = ts.types["geometry_msgs/msg/Point"](x=1.5, y=-2.0, z=3.25)
    be = bytes(ts.serialize_cdr(msg, "geometry_msgs/msg/Point", little_endian=False))
    assert be[:2] == b"\x00\x00"
    [ans] = run_tool("decode", stdin=json.dumps({"type": "geometry_msgs/msg/Point", "cdr": be.hex()}) + "\n")
    assert ans["value"] == {"x": 1.5, "y": -2.0, "z": 3.25}


def test_truncated_payload_is_an_error_not_a_crash(samples):
    row = next(r for r in samples if r["type"] == "nav_msgs/msg/Odometry")
    lines = [json.dumps({"type": row["type"], "cdr": row["cdr"][:n]}) for n in (0, 6, 40, len(row["cdr"]) - 2)]
    answers = run_tool("decode", stdin="\n".join(lines) + "\n")
    assert all("error" in a for a in answers), answers


PRIMITIVES = set(NUMPY) | {"string", "wstring"}


def qualify(typ: str, package: str) -> str:
    base = re.split(r"[\[<]", typ, maxsplit=1)[0]
    if base in PRIMITIVES or "/" in base:
        return typ
    return f"{package}/{typ}"


def normalize(definition: str, package: str) -> list[str]:
    """Schema text modulo comments, blank lines and default values (rosbags' typestore
    keeps no defaults); constants are listed first, as rosbags writes them, and
    same-package type names are qualified, as rosbags writes them (rosbag2 keeps the
    file text as is)."""
    blocks = re.split(r"\n?={80}\n", definition.strip("\n"))
    norm = []
    for block in blocks:
        m = re.match(r"MSG: ([^/\s]+)/", block)
        block_pkg = m.group(1) if m else package
        header, consts, fields = [], [], []
        for line in block.splitlines():
            line = line.split("#")[0].strip() if not re.match(r"^\s*string\s+\w+\s*=", line) else line.strip()
            if not line:
                continue
            if line.startswith("MSG: "):
                header.append(line)
            elif re.match(r"^\S+\s+[A-Z][A-Z0-9_]*\s*=", line):
                typ, rest = line.split(None, 1)
                name, val = rest.split("=", 1)
                val = val.strip().strip('"')
                consts.append(f"{typ} {name.strip()}={val}")
            else:
                parts = line.split()
                typ = qualify(parts[0], block_pkg)
                fields.append(f"{typ} {parts[1]}")
        norm.append("\n".join(header + consts + fields))
    return norm


def test_schema_text_equals_rosbags_msgdef(store):
    rows = run_tool("definitions")
    checked = 0
    for row in rows:
        if "/srv/" in row["type"]:
            continue
        theirs, _ = store.generate_msgdef(row["type"], ros_version=2)
        pkg = row["type"].split("/")[0]
        assert normalize(row["definition"], pkg) == normalize(theirs, pkg), row["type"]
        checked += 1
    assert checked >= 60


def test_dds_type_names(store):
    rows = {r["type"]: r["dds_type"] for r in run_tool("definitions")}
    assert rows["std_msgs/msg/Header"] == "std_msgs::msg::dds_::Header_"
    assert rows["agent_driver_msgs/srv/CallTool_Request"] == "agent_driver_msgs::srv::dds_::CallTool_Request_"
    assert rows["agent_driver_msgs/srv/CallTool_Response"] == "agent_driver_msgs::srv::dds_::CallTool_Response_"
