"""A `ros2 topic echo` stand-in: a real rclpy (Fast DDS) node that prints what it receives.

    python topic_echo.py --out FILE --count N TOPIC:TYPE [TOPIC:TYPE ...]

TYPE is written as `ros2 topic echo` takes it (`agent_driver_msgs/msg/PlanResult`). Every
message is printed to stdout and appended to FILE as

    === TOPIC (TYPE)
    <the message as YAML, fields in definition order>
    ---

which is the layout `ros2 topic echo` prints (rosidl_runtime_py's message_to_yaml is not
packaged as a wheel, so the YAML is made here from the message's own field list). The line
`# topic_echo: matched` says that every subscription has matched a publisher; the process
exits 0 once it has N messages on every topic, 2 when `--timeout` passes first.
"""

import argparse
import array
import importlib
import sys
import time

import rclpy
import yaml
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# ROS's default: what our nodes offer (reliable, volatile); deep enough for a burst
QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                 history=HistoryPolicy.KEEP_LAST, depth=100)


def message_type(name):
    """`pkg/msg/Name` -> the generated rclpy class."""
    pkg, kind, cls = name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), cls)


def plain(value):
    """A message (or field value) as dicts, lists and scalars, fields in definition order."""
    if hasattr(value, "get_fields_and_field_types"):
        return {f: plain(getattr(value, f)) for f in value.get_fields_and_field_types()}
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, (list, tuple, array.array)) or type(value).__name__ == "ndarray":
        return [plain(v) for v in value]
    if type(value).__module__ == "numpy":
        return value.item()
    return value


class _Dumper(yaml.SafeDumper):
    pass


def _str(dumper, s):
    # prompts and replies span lines: a literal block reads like the text itself
    return dumper.represent_scalar("tag:yaml.org,2002:str", s, style="|" if "\n" in s else None)


_Dumper.add_representer(str, _str)


def to_yaml(msg):
    return yaml.dump(plain(msg), Dumper=_Dumper, sort_keys=False, default_flow_style=False,
                     allow_unicode=True, width=120)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--count", type=int, required=True)
    ap.add_argument("--timeout", type=float, default=300.0)
    ap.add_argument("topics", nargs="+", metavar="TOPIC:TYPE")
    a = ap.parse_args()

    rclpy.init()
    node = rclpy.create_node("topic_echo")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    got = {}
    subs = []
    out = open(a.out, "w", encoding="utf-8")

    def printer(topic, type_name):
        def on_message(msg):
            got[topic] = got.get(topic, 0) + 1
            text = f"=== {topic} ({type_name})\n{to_yaml(msg)}---\n"
            sys.stdout.write(text)
            sys.stdout.flush()
            out.write(text)
            out.flush()
        return on_message

    for spec in a.topics:
        topic, type_name = spec.split(":", 1)
        got[topic] = 0
        subs.append(node.create_subscription(message_type(type_name), topic, printer(topic, type_name), QOS))

    deadline = time.monotonic() + a.timeout
    matched = False
    try:
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
            if not matched and all(s.get_publisher_count() > 0 for s in subs):
                matched = True
                print("# topic_echo: matched", flush=True)
            if all(n >= a.count for n in got.values()):
                print(f"# topic_echo: done {got}", flush=True)
                return 0
        print(f"# topic_echo: timed out after {a.timeout} s with {got}", flush=True)
        return 2
    finally:
        out.close()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
