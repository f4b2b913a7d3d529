"""/diagnostics from the Rust runtime, read by real rclpy: graph_probe's echo counter
shows up as a DiagnosticArray status and counts what it echoed."""
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from std_msgs.msg import Header
from geometry_msgs.msg import PoseStamped

from peers.probe_harness import GraphProbe


def test_echo_counter_reaches_rclpy_on_diagnostics(rclpy_context, ros_domain_id, tmp_path):
    with GraphProbe(domain_id=ros_domain_id, log_dir=tmp_path).start() as probe:
        probe.wait_for("ready")
        node = rclpy.create_node("diag_reader", context=rclpy_context)
        executor = SingleThreadedExecutor(context=rclpy_context)
        executor.add_node(node)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        arrays = []
        node.create_subscription(DiagnosticArray, "/diagnostics", arrays.append, qos)
        pub = node.create_publisher(PoseStamped, "/probe/pose", qos)

        def echoed_values():
            for arr in arrays:
                for st in arr.status:
                    if st.name == "graph_probe: echo":
                        yield st, {kv.key: kv.value for kv in st.values}

        deadline = time.monotonic() + 20
        # send only once the probe's subscription matched, so no pose is lost to discovery
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        time.sleep(0.3)
        sent = 0
        best = -1
        while time.monotonic() < deadline and best < 3:
            if sent < 3:
                pub.publish(PoseStamped(header=Header(frame_id=f"f{sent}")))
                sent += 1
            executor.spin_once(timeout_sec=0.2)
            for st, kv in echoed_values():
                assert st.level == DiagnosticStatus.OK
                best = max(best, int(kv.get("echoed", "-1")))
        executor.shutdown()
        node.destroy_node()
    assert arrays, "no DiagnosticArray arrived on /diagnostics"
    assert best == 3, f"echo counter reported {best}, expected the 3 poses sent"
