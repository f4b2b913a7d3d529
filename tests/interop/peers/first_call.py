"""A fresh rclpy client process that makes exactly one service call, like `ros2 service call`.

Creates a node and a std_srvs/srv/SetBool client, waits for the service, sends ONE request
and prints one JSON line: {"ok": bool, "call_s": seconds from call_async to the response,
"wait_s": seconds spent in wait_for_service, "success": ..., "message": ...}.
The first call of a fresh Fast DDS client is where stock RustDDS stalls for one 3 s
heartbeat period; the test that runs this script checks that the patched build does not.

usage: first_call.py SERVICE [--timeout SECONDS]   (ROS_DOMAIN_ID from the environment)
"""

import argparse
import json
import os
import sys
import time

import rclpy
from std_srvs.srv import SetBool


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("service")
    ap.add_argument("--timeout", type=float, default=6.0, help="call timeout (above the 3 s stall)")
    args = ap.parse_args()

    rclpy.init()
    out = {"ok": False}
    try:
        node = rclpy.create_node(f"first_call_{os.getpid()}")
        client = node.create_client(SetBool, args.service)
        t_wait = time.monotonic()
        # Same order as ros2service's call verb: wait only when not ready yet, then call.
        if not client.service_is_ready() and not client.wait_for_service(timeout_sec=10.0):
            out["error"] = f"service {args.service} not available after 10 s"
        else:
            out["wait_s"] = time.monotonic() - t_wait
            t_call = time.monotonic()
            future = client.call_async(SetBool.Request(data=True))
            rclpy.spin_until_future_complete(node, future, timeout_sec=args.timeout)
            out["call_s"] = time.monotonic() - t_call
            if future.done():
                response = future.result()
                out.update(ok=True, success=response.success, message=response.message)
            else:
                out["error"] = f"no response within {args.timeout} s"
        node.destroy_node()
    finally:
        rclpy.shutdown()
    print(json.dumps(out), flush=True)
    return 0 if out["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
