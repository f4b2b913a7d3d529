"""Smoke run of the probe graph: Rust graph_probe <-> a real rclpy node over DDS."""
import json
import os
import subprocess
import sys
import threading
import time

import rclpy
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from std_msgs.msg import String
from std_srvs.srv import SetBool

exe = os.path.join(os.environ["AGENT_DRIVER_BIN_DIR"], "graph_probe")
probe = subprocess.Popen([exe, "--ros-args", "-p", "greeting:=hello"], stdout=subprocess.PIPE, text=True)
threading.Thread(target=lambda: [None for _ in probe.stdout], daemon=True).start()
rclpy.init()
node = rclpy.create_node("demo_peer")
heard = []
node.create_subscription(String, "/chatter", lambda m: heard.append(m.data), 10)


def spin_until(cond, timeout):
    end = time.monotonic() + timeout
    while not cond() and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    return cond()


ok = spin_until(lambda: len(heard) >= 3, 15)
print(f"rclpy heard from Rust: {heard[:3]}")
cli = node.create_client(SetBool, "/probe/set_flag")
cli.wait_for_service(timeout_sec=10)
t0 = time.monotonic()
fut = cli.call_async(SetBool.Request(data=True))
spin_until(fut.done, 10)
print(f"service /probe/set_flag -> {fut.result()} in {1000 * (time.monotonic() - t0):.1f} ms")
params = node.create_client(SetParameters, "/graph_probe/set_parameters")
params.wait_for_service(timeout_sec=10)
value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="bonjour")
fut = params.call_async(SetParameters.Request(parameters=[Parameter(name="greeting", value=value)]))
spin_until(fut.done, 10)
heard.clear()
spin_until(lambda: any(h.startswith("bonjour") for h in heard), 10)
print(f"after ros2-param-style set: {heard[-1] if heard else None}")
probe.terminate()
probe.wait(10)
node.destroy_node()
rclpy.shutdown()
sys.exit(0 if ok and heard else 1)
