"""Starting our Rust nodes (adapters, tool_server, memory_service) from interop tests.

Binaries come from $AGENT_DRIVER_BIN_DIR, else the patched-RustDDS debug build. The
`spawn` fixture of conftest.py runs them (own process group, log file, always killed).
`rmw` picks the service wire mapping of our nodes: None -> Fast DDS (Enhanced),
"rmw_cyclonedds_cpp" -> Cyclone.
"""

import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[3]
ADAPTERS = ["detection_adapter", "prediction_adapter", "occupancy_adapter", "map_adapter"]


def bin_dir() -> Path:
    return Path(os.environ.get("AGENT_DRIVER_BIN_DIR") or REPO / "target" / "rustdds-patched" / "debug")


def exe(name: str) -> Path:
    path = bin_dir() / name
    if not path.is_file():
        raise AssertionError(
            f"{path} does not exist; build it with launch_scripts/cargo_patched.sh build "
            "(or point AGENT_DRIVER_BIN_DIR at its directory)"
        )
    return path


def node_env(rmw):
    env = {"RUST_LOG": os.environ.get("RUST_LOG", "info")}
    # RMW_IMPLEMENTATION picks the mapping; an empty value counts as unset (Enhanced).
    env["RMW_IMPLEMENTATION"] = rmw or ""
    return env


def start_node(spawn, name, *params, rmw=None, ready_text=None, timeout=60.0):
    """Starts binary `name` with `-p` parameters ("key:=value"); waits for `ready_text`."""
    argv = [exe(name)]
    if params:
        argv += ["--ros-args"] + [a for p in params for a in ("-p", p)]
    proc = spawn(argv, env=node_env(rmw), name=name)
    if ready_text:
        proc.wait_for_output(ready_text, timeout)
    return proc


def start_world_graph(spawn, *, rmw=None, frame_wait_ms=200, ring_size=20):
    """The four adapters and tool_server; returns {name: Spawned}."""
    procs = {name: start_node(spawn, name, rmw=rmw) for name in ADAPTERS}
    procs["tool_server"] = start_node(
        spawn, "tool_server", f"frame_wait_ms:={frame_wait_ms}", f"ring_size:={ring_size}",
        rmw=rmw, ready_text="tool_server ready",
    )
    return procs


def describe(procs) -> str:
    """The tail of each node's log, for failure messages."""
    out = []
    for name, p in procs.items():
        state = "running" if p.proc.poll() is None else f"exited {p.proc.returncode}"
        out.append(f"--- {name} ({state}):\n{p.output()[-1500:]}")
    return "\n".join(out)
