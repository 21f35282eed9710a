#!/usr/bin/env python3
"""rclpy alone around `tactile run`, every message in its ROS type: the project's own
tactile_msgs and the test-only vision_msgs and xela_server_ros2 as colcon built them
(tests/colcon/build-workspace.sh; PYTHONPATH and LD_LIBRARY_PATH name its install), the rest
from PyPI. No Cyclone DDS, no hand-written IDL.

- publishes /clock (rosgraph_msgs/Clock, sim time from --sim-start s on, 10 ms a tick),
  sensor_msgs/JointState and xela_server_ros2/SensStream (3 ms after each joint state);
- subscribes /tactile/object and /tactile/properties (vision_msgs/Classification),
  /tactile/inference (tactile_msgs/TactileInference) and /diagnostics
  (diagnostic_msgs/DiagnosticArray).

Prints one JSON object: what was sent and what came back, per topic.
usage: ros_typed.py [--frames N] [--timeout S] [--sim-start S]
"""
import argparse
import json
import random
import sys
import threading
import time

import rclpy
import rclpy.executors
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from tactile_msgs.msg import TactileInference
from vision_msgs.msg import Classification
from xela_server_ros2.msg import SensorFull, SensStream, Taxel

JOINTS = [f"ah_joint{f}{j}" for f in (1, 2, 3, 0) for j in range(4)]


def stamp_ns(h):
    return h.stamp.sec * 10**9 + h.stamp.nanosec


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--sim-start", type=float, default=7000.0)
    ap.add_argument("--timeout", type=float, default=60.0)
    args = ap.parse_args()
    rng = random.Random(7)
    deadline = time.monotonic() + args.timeout

    def fail(what, **kw):
        print(json.dumps({"error": what, **kw}))
        sys.exit(2)

    rclpy.init()
    node = rclpy.create_node("ros_typed")
    reliable = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
    got = {"object": [], "properties": [], "inference": [], "diagnostics": []}
    lock = threading.Lock()

    def keep(topic, fn):
        def cb(msg):
            with lock:
                got[topic].append(fn(msg))
        return cb

    classification = lambda m: {"stamp_ns": stamp_ns(m.header),  # noqa: E731
                                "results": [[h.class_id, h.score] for h in m.results]}
    node.create_subscription(Classification, "/tactile/object", keep("object", classification), reliable)
    node.create_subscription(Classification, "/tactile/properties", keep("properties", classification), reliable)
    node.create_subscription(TactileInference, "/tactile/inference", keep("inference", lambda m: {
        "stamp_ns": stamp_ns(m.header), "object_labels": list(m.object_labels),
        "object_probabilities": list(m.object_probabilities),
        "property_names": list(m.property_names), "property_levels": list(m.property_levels),
        "property_confidences": list(m.property_confidences),
        "layout": m.layout, "object_model_id": m.object_model_id,
        "receive_to_publish_ns": m.receive_to_publish_ns}), reliable)
    node.create_subscription(DiagnosticArray, "/diagnostics", keep("diagnostics", lambda m: {
        "stamp_ns": stamp_ns(m.header),
        "status": [{"level": int.from_bytes(s.level, "little") if isinstance(s.level, bytes) else s.level,
                    "name": s.name, "message": s.message,
                    "values": {kv.key: kv.value for kv in s.values}} for s in m.status]}), reliable)
    clock_pub = node.create_publisher(Clock, "/clock", QoSProfile(
        depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST))
    jpub = node.create_publisher(JointState, "/joint_states", reliable)
    tpub = node.create_publisher(SensStream, "/xServTopic", reliable)
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    spin = threading.Thread(target=executor.spin, daemon=True)
    spin.start()

    # Wait until the daemon subscribed our inputs and we matched its outputs.
    while not (jpub.get_subscription_count() and tpub.get_subscription_count()
               and node.count_publishers("/tactile/inference") and node.count_publishers("/diagnostics")):
        if time.monotonic() > deadline:
            fail("no match", joints=jpub.get_subscription_count(), tactile=tpub.get_subscription_count(),
                 inference=node.count_publishers("/tactile/inference"))
        time.sleep(0.05)
    # The daemon's /clock reader too: a tick sent before it matched is lost (best effort),
    # and frames before the first tick are stamped 0, as rclcpp stamps them.
    while not clock_pub.get_subscription_count():
        if time.monotonic() > deadline:
            fail("no /clock subscriber")
        time.sleep(0.05)
    time.sleep(1.0)

    sim = int(args.sim_start * 1e9)
    sent = []
    for i in range(args.frames):
        sim += 10_000_000
        c = Clock()
        c.clock.sec, c.clock.nanosec = sim // 10**9, sim % 10**9
        clock_pub.publish(c)
        js = JointState()
        now = time.time_ns()
        js.header.stamp.sec, js.header.stamp.nanosec = now // 10**9, now % 10**9
        js.name = list(JOINTS)
        js.position = [0.1 + 0.01 * k for k in range(16)]
        jpub.publish(js)
        time.sleep(0.003)
        msg = SensStream()
        for pos in range(1, 16):
            s = SensorFull()
            s.message, s.time, s.sensor_pos = i, time.time(), pos
            s.model = "uSPa46" if pos < 13 else "uSCu"
            s.taxels = [Taxel(x=rng.randrange(20000, 40000), y=rng.randrange(20000, 40000),
                              z=rng.randrange(20000, 40000)) for _ in range(16)]
            msg.sensors.append(s)
        tpub.publish(msg)
        sent.append(sim)
        time.sleep(0.017)
    # The last outputs and a /diagnostics period after them.
    time.sleep(1.5)
    with lock:
        out = {k: list(v) for k, v in got.items()}
    print(json.dumps({"sent_clock": [sent[0], sent[-1]], "frames": args.frames, **out}), flush=True)
    # Stop the spinning thread before the node goes (a callback running while it is destroyed
    # aborts the process).
    executor.shutdown(timeout_sec=5)
    spin.join(timeout=5)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
