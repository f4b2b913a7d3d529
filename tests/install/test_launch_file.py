"""The ROS 2 launch file launch_scripts/agent_driver.launch.py, checked statically.

The test venv's Jazzy wheels provide ament_index_python but not `launch` / `launch_ros`,
so the launch description cannot be loaded here; the file is parsed with Python's `ast`
instead and its structure checked: the seven Node actions (package, executable, name,
params file first), the launch arguments (reasoner embedded/openai, params_dir from the
package share directory), the same node list as `agent_driver launch`, and that every
params file it names exists. test_ament_layout.py checks the installed copy.
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
LAUNCH_FILE = REPO / "launch_scripts" / "agent_driver.launch.py"
SEVEN = ["memory_service", "tool_server", "detection_adapter", "prediction_adapter",
         "occupancy_adapter", "map_adapter", "planner"]


@pytest.fixture(scope="module")
def tree() -> ast.Module:
    return ast.parse(LAUNCH_FILE.read_text(), filename=str(LAUNCH_FILE))


def module_constant(tree: ast.Module, name: str):
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == name for t in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError(f"no module constant {name}")


def calls(tree: ast.AST, func: str) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and isinstance(n.func, ast.Name) and n.func.id == func]


def kwargs(call: ast.Call) -> dict[str, ast.expr]:
    return {k.arg: k.value for k in call.keywords}


def test_imports_are_the_ros2_launch_api(tree):
    imports = {(n.module, a.name) for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names}
    assert {("ament_index_python.packages", "get_package_share_directory"),
            ("launch", "LaunchDescription"),
            ("launch.actions", "DeclareLaunchArgument"),
            ("launch_ros.actions", "Node")} <= imports
    funcs = [n.name for n in tree.body if isinstance(n, ast.FunctionDef)]
    assert "generate_launch_description" in funcs


def test_seven_nodes_same_as_the_plain_launcher(tree):
    nodes = list(module_constant(tree, "NODES"))
    assert sorted(nodes) == sorted(SEVEN)
    # agent_driver launch (nodes/launcher) starts the same nodes in the same order
    lib = (REPO / "nodes/launcher/src/lib.rs").read_text()
    m = re.search(r"pub const NODES: \[&str; 7\] = \[(.*?)\];", lib, re.S)
    assert m, "NODES not found in nodes/launcher/src/lib.rs"
    assert re.findall(r'"(\w+)"', m.group(1)) == nodes


def test_node_actions_take_package_executable_and_params_file(tree):
    assert module_constant(tree, "PACKAGE") == "agent_driver"
    (node,) = calls(tree, "Node")  # one Node(...) in the loop over NODES
    kw = kwargs(node)
    assert isinstance(kw["package"], ast.Name) and kw["package"].id == "PACKAGE"
    assert isinstance(kw["executable"], ast.Name) and kw["executable"].id == "name"
    assert isinstance(kw["name"], ast.Name) and kw["name"].id == "name"
    loops = [n for n in ast.walk(tree) if isinstance(n, ast.For)]
    assert any(isinstance(l.target, ast.Name) and l.target.id == "name"
               and isinstance(l.iter, ast.Name) and l.iter.id == "NODES" and node in list(ast.walk(l))
               for l in loops), "Node(...) must be created for every entry of NODES"
    # parameters: the params file <params_dir>/<name>.yaml first, overrides after it
    assign = next(n for n in ast.walk(tree) if isinstance(n, ast.Assign)
                  and any(isinstance(t, ast.Name) and t.id == "parameters" for t in n.targets))
    first = assign.value.elts[0]
    assert isinstance(first, ast.Call) and first.func.id == "PathJoinSubstitution"
    parts = first.args[0].elts
    assert isinstance(parts[0], ast.Name) and parts[0].id == "params_dir"
    assert ast.unparse(parts[1]) == "name + '.yaml'"
    assert ast.unparse(kw["parameters"]) == "parameters"


def test_launch_arguments(tree):
    declared = {ast.literal_eval(c.args[0]): kwargs(c) for c in calls(tree, "DeclareLaunchArgument")}
    assert set(declared) == {"params_dir", "reasoner", "use_sim_time", "log_level"}
    assert ast.literal_eval(declared["reasoner"]["default_value"]) == "embedded"
    assert ast.literal_eval(declared["reasoner"]["choices"]) == ["embedded", "openai"]
    # params_dir defaults to <share of agent_driver>/params
    assert ast.unparse(declared["params_dir"]["default_value"]) == "os.path.join(share, 'params')"
    share = next(n for n in ast.walk(tree) if isinstance(n, ast.Assign)
                 and any(isinstance(t, ast.Name) and t.id == "share" for t in n.targets))
    assert ast.unparse(share.value) == "get_package_share_directory(PACKAGE)"
    # the reasoner goes to the planner as its `reasoner` parameter
    src = LAUNCH_FILE.read_text()
    assert re.search(r'if name == "planner":\s+parameters\.append\(\{"reasoner": ParameterValue\(LaunchConfiguration\("reasoner"\)', src)


@pytest.mark.parametrize("node", SEVEN)
def test_every_params_file_the_launch_file_names_exists(node):
    f = REPO / "params" / f"{node}.yaml"
    assert f.is_file(), f"{f.relative_to(REPO)} missing: the launch file (and agent_driver launch) pass it to {node}"
    assert f.read_text().lstrip().startswith(("#", f"{node}:")), f"{f} does not start with {node}:"
