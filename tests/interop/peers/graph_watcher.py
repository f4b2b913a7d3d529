"""A fresh rclpy process that watches for the launched graph, like a user's `ros2 node list`.

Spins one rclpy node (Fast DDS) and, every 0.1 s, checks rclpy's graph against an
expectation file (JSON, see EXPECTATION below): every expected node name in "/", and for
each node the topics it publishes and subscribes and the services it serves, as rclpy
attributes them to that node (through ros_discovery_info). Once a node's
`list_parameters` service is in the graph it calls it, `ros2 param list`-style
(rcl_interfaces/srv/ListParameters), and requires an answer that lists the expected
parameters. A call unanswered after 2 s is sent again, as a user would re-run the
command: a reply can be lost when the server answers before its reply writer has
matched the client's reply reader (docs/interop.md); "retries" in the output counts
those. Prints one JSON line when everything was seen or at the timeout:

  {"tag": ..., "start": wall time at process start, "complete": wall time all was seen
   (null if not), "nodes": {node: wall time that node was complete}, "missing": what was
   still missing at the end}

EXPECTATION = {"<node>": {"publishers": [topic, ...], "subscribers": [...],
                          "services": [...], "parameters": [name, ...]}, ...}

usage: graph_watcher.py EXPECTATION_FILE --tag TAG [--timeout S]   (ROS_DOMAIN_ID from env)
"""

import argparse
import json
import os
import time

START = time.time()
# A ListParameters call unanswered this long is sent again (see the module doc).
RETRY_S = 2.0

import rclpy  # noqa: E402  (the start time is taken before the slow imports)
from rcl_interfaces.srv import ListParameters  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("expectation")
    ap.add_argument("--tag", required=True)
    ap.add_argument("--timeout", type=float, default=30.0, help="seconds after process start")
    args = ap.parse_args()
    with open(args.expectation) as f:
        want = json.load(f)

    rclpy.init()
    node = rclpy.create_node(f"graph_watcher_{args.tag}_{os.getpid()}")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    clients = {}  # node -> (client, future or None)
    detail = {}  # node -> {"call_sent": wall time of the first ListParameters call, "answer": ...}
    sent_at = {}  # node -> monotonic time of the latest call
    answered = {}  # node -> parameter names answered
    complete = {}
    missing = {}

    def check(name):
        """What of node `name` rclpy does not show (yet); [] when complete."""
        gaps = []
        spec = want[name]
        try:
            pubs = {t for t, _ in node.get_publisher_names_and_types_by_node(name, "/")}
            subs = {t for t, _ in node.get_subscriber_names_and_types_by_node(name, "/")}
            srvs = {s for s, _ in node.get_service_names_and_types_by_node(name, "/")}
        except Exception as e:  # node not known yet: rclpy raises NodeNameNonExistentError
            return [f"node ({type(e).__name__})"]
        gaps += [f"pub {t}" for t in spec.get("publishers", []) if t not in pubs]
        gaps += [f"sub {t}" for t in spec.get("subscribers", []) if t not in subs]
        gaps += [f"srv {s}" for s in spec.get("services", []) if s not in srvs]
        if not gaps:
            detail.setdefault(name, {}).setdefault("graph", time.time())
        service = f"/{name}/list_parameters"
        if service in srvs and name not in answered:
            client, future = clients.get(name, (None, None))
            if client is None:
                client = node.create_client(ListParameters, service)
            if future is None:
                if client.service_is_ready():
                    future = client.call_async(ListParameters.Request(depth=0))
                    detail.setdefault(name, {}).setdefault("call_sent", time.time())
                    sent_at[name] = time.monotonic()
            elif future.done():
                result = future.result()
                if result is not None:
                    answered[name] = set(result.result.names)
                    detail.setdefault(name, {})["answer"] = time.time()
                future = None
            elif time.monotonic() - sent_at[name] > RETRY_S:
                # as a user re-runs `ros2 param list`; counted, so a lost reply stays visible
                future = client.call_async(ListParameters.Request(depth=0))
                sent_at[name] = time.monotonic()
                detail[name]["retries"] = detail[name].get("retries", 0) + 1
            clients[name] = (client, future)
        if name not in answered:
            gaps.append("list_parameters answer")
        else:
            gaps += [f"param {p}" for p in spec.get("parameters", []) if p not in answered[name]]
        return gaps

    deadline = START + args.timeout
    next_check = 0.0
    while time.time() < deadline:
        executor.spin_once(timeout_sec=0.02)
        if time.monotonic() < next_check:
            continue
        next_check = time.monotonic() + 0.1
        names = {n for n, ns in node.get_node_names_and_namespaces() if ns == "/"}
        for name in want:
            if name in complete:
                continue
            gaps = ["node name"] if name not in names else check(name)
            if gaps:
                missing[name] = gaps
            else:
                complete[name] = time.time()
                missing.pop(name, None)
        if len(complete) == len(want):
            break
    out = {
        "tag": args.tag,
        "pid": os.getpid(),
        "start": START,
        "complete": max(complete.values()) if len(complete) == len(want) else None,
        "nodes": complete,
        "missing": missing,
        "detail": detail,
    }
    print(json.dumps(out), flush=True)
    executor.shutdown()
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
