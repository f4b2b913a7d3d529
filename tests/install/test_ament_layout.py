"""The ament install layout (launch_scripts/install.sh) as `ros2 run` resolves it.

`ros2 run PKG EXE` finds PKG's prefix through ament_index_python (the marker file
share/ament_index/resource_index/packages/PKG under a prefix in AMENT_PREFIX_PATH),
then offers the executable files under PREFIX/lib/PKG. This test uses the real
ament_index_python from the ROS 2 Jazzy wheels on a freshly installed prefix.
"""
from __future__ import annotations

import os
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
EXPECTED_EXES = {"graph_probe"}


def sourced_env(prefix: Path) -> dict:
    out = subprocess.run(["bash", "-c", f'. "{prefix}/setup.bash" && env -0'],
                         capture_output=True, check=True,
                         env={"PATH": "/usr/bin:/bin", "AMENT_PREFIX_PATH": "/nonexistent"}).stdout
    return dict(item.split("=", 1) for item in out.decode().split("\0") if "=" in item)


def resolve_like_ros2_run(env: dict, package: str) -> list[str]:
    """What ros2cli's ros2pkg.api does: prefix via ament_index, then executables."""
    code = (
        "import os, sys\n"
        "from ament_index_python.packages import get_package_prefix\n"
        "prefix = get_package_prefix(sys.argv[1])\n"
        "d = os.path.join(prefix, 'lib', sys.argv[1])\n"
        "for f in sorted(os.listdir(d)):\n"
        "    p = os.path.join(d, f)\n"
        "    if os.path.isfile(p) and os.access(p, os.X_OK): print(p)\n"
    )
    run_env = {**os.environ, "AMENT_PREFIX_PATH": env["AMENT_PREFIX_PATH"]}
    out = subprocess.run([str(REPO / ".venv" / "bin" / "python3"), "-c", code, package],
                         capture_output=True, text=True, check=True, env=run_env).stdout
    return out.split()


def test_marker_package_xml_and_share(prefix):
    marker = prefix / "share/ament_index/resource_index/packages/agent_driver"
    assert marker.is_file() and marker.stat().st_size == 0
    root = ET.parse(prefix / "share/agent_driver/package.xml").getroot()
    assert root.findtext("name") == "agent_driver"
    assert root.find("export/build_type").text == "ament_cargo"
    assert (prefix / "share/agent_driver/params").is_dir()


def test_setup_bash_extends_paths(prefix):
    env = sourced_env(prefix)
    assert env["AMENT_PREFIX_PATH"].split(":")[:2] == [str(prefix), "/nonexistent"]
    assert str(prefix / "lib/agent_driver") in env["PATH"].split(":")


def test_ros2_run_resolution_finds_executables(prefix):
    exes = resolve_like_ros2_run(sourced_env(prefix), "agent_driver")
    names = {Path(p).name for p in exes}
    assert EXPECTED_EXES <= names, names
    for p in exes:
        assert Path(p).parent == prefix / "lib/agent_driver"


def test_unknown_package_is_not_found(prefix):
    env = sourced_env(prefix)
    with pytest.raises(subprocess.CalledProcessError):
        resolve_like_ros2_run(env, "agent_driver_does_not_exist")


def test_installed_executable_runs_and_rejects_bad_ros_args(prefix):
    exe = prefix / "lib/agent_driver/graph_probe"
    # malformed --ros-args must give a clear error and a non-zero exit, not a panic;
    # nothing DDS starts because parsing fails first
    res = subprocess.run([str(exe), "--ros-args", "-p", "novalue"], capture_output=True, text=True, timeout=60)
    assert res.returncode != 0
    assert "panicked" not in res.stderr
    assert "novalue" in res.stderr


def test_launch_file_and_params_are_installed_in_the_share_dir(prefix):
    # resolved as the launch file itself does, through the real ament_index_python
    code = ("from ament_index_python.packages import get_package_share_directory as g\n"
            "print(g('agent_driver'))\n")
    run_env = {**os.environ, "AMENT_PREFIX_PATH": sourced_env(prefix)["AMENT_PREFIX_PATH"]}
    share = Path(subprocess.run([str(REPO / ".venv" / "bin" / "python3"), "-c", code], capture_output=True,
                                text=True, check=True, env=run_env).stdout.strip())
    assert share == prefix / "share/agent_driver"
    launch = share / "launch/agent_driver.launch.py"
    assert launch.read_bytes() == (REPO / "launch_scripts/agent_driver.launch.py").read_bytes()
    params = sorted((REPO / "params").glob("*.yaml"))
    assert params
    for p in params:
        assert (share / "params" / p.name).read_bytes() == p.read_bytes(), p.name
    assert sorted(x.name for x in (share / "params/commonsense").iterdir()) == \
        sorted(x.name for x in (REPO / "params/commonsense").iterdir())


def test_installed_agent_driver_launch_finds_nodes_and_params_beside_it(prefix, tmp_path):
    # no $AGENT_DRIVER_BIN_DIR and no ./params: the defaults of an ament install
    exe = prefix / "lib/agent_driver/agent_driver"
    env = {k: v for k, v in os.environ.items() if k != "AGENT_DRIVER_BIN_DIR"}
    res = subprocess.run([str(exe), "launch", "--dry-run", "--skip", "planner", "-p", "use_sim_time:=true"],
                         capture_output=True, text=True, timeout=60, cwd=tmp_path, env=env)
    assert res.returncode == 0, res.stderr
    lines = dict(line.split(": ", 1) for line in res.stdout.splitlines())
    assert list(lines) == ["memory_service", "tool_server", "detection_adapter", "prediction_adapter",
                           "occupancy_adapter", "map_adapter"]
    for node, cmd in lines.items():
        assert cmd == (f"{prefix}/lib/agent_driver/{node} --ros-args --params-file "
                       f"{prefix}/share/agent_driver/params/{node}.yaml -p use_sim_time:=true")
