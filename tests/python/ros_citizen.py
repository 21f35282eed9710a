#!/usr/bin/env python3
"""Looks at `tactile run` as a ROS 2 user's tools do, with rclpy (Fast DDS) and Cyclone DDS:

- rclpy publishes /clock (rosgraph_msgs/msg/Clock, sim time from --sim-start s on, 10 ms a
  tick) and sensor_msgs/JointState; Cyclone publishes xela_server_ros2/SensStream;
- rclpy subscribes /rosout (rcl's QoS: reliable, transient local) and Cyclone reads the
  node's /tactile/inference and /diagnostics (stamps only);
- the graph API: the node's subscriptions and publishers with their types, every type on
  /clock;
- the parameter services: list, describe every parameter, set a read-only one (refused) and
  --set-model's file as object_model (accepted).

Prints one JSON object. usage: ros_citizen.py --node /ns/name --set-model FILE [--timeout S]
"""
import argparse
import json
import os
import random
import sys
import threading
import time

import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rcl_interfaces.msg import Log, Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from hand_io import SensStream, joint_state, sens_stream, wait_matched
from fault_inject import DiagnosticArray, TactileInference


def call(node, client, req, timeout, fail):
    if not client.wait_for_service(timeout_sec=timeout):
        fail(f"no service {client.srv_name}")
    fut = client.call_async(req)
    deadline = time.monotonic() + timeout
    while not fut.done() and time.monotonic() < deadline:
        time.sleep(0.01)
    if fut.result() is None:
        fail(f"no answer from {client.srv_name}")
    return fut.result()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--node", required=True)
    ap.add_argument("--set-model", required=True)
    ap.add_argument("--sim-start", type=float, default=5000.0)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--timeout", type=float, default=60.0)
    ap.add_argument("--set-sim-time", action="store_true",
                    help="set use_sim_time true through set_parameters before sending")
    args = ap.parse_args()
    ns, name = args.node.rsplit("/", 1)
    ns = ns or "/"
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
    rng = random.Random(5)
    t_start = time.monotonic()
    deadline = t_start + args.timeout

    def fail(what, **kw):
        print(json.dumps({"error": what, **kw}))
        sys.exit(2)

    rclpy.init()
    node = rclpy.create_node("ros_citizen")
    logs = []
    rosout_qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL,
                            history=HistoryPolicy.KEEP_LAST)
    node.create_subscription(Log, "/rosout", lambda m: logs.append(
        {"name": m.name, "msg": m.msg, "level": m.level, "file": m.file, "function": m.function,
         "line": m.line, "stamp_ns": m.stamp.sec * 10**9 + m.stamp.nanosec}), rosout_qos)
    clock_pub = node.create_publisher(Clock, "/clock", QoSProfile(
        depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST))
    jpub = node.create_publisher(JointState, "/joint_states",
                                 QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                                            history=HistoryPolicy.KEEP_LAST))
    spin = threading.Thread(target=rclpy.spin, args=(node,), daemon=True)
    spin.start()

    dp = DomainParticipant(domain)
    reliable = Qos(Policy.Reliability.Reliable(max_blocking_time=1_000_000_000), Policy.History.KeepLast(200))
    tpub = DataWriter(dp, Topic(dp, "rt/xServTopic", SensStream), qos=reliable)
    prefix = "" if ns == "/" else ns
    readers = {
        "inference": DataReader(dp, Topic(dp, f"rt{prefix}/tactile/inference", TactileInference), qos=reliable),
        "diagnostics": DataReader(dp, Topic(dp, "rt/diagnostics", DiagnosticArray), qos=reliable),
    }
    missing = wait_matched(tpub, jpub, readers, deadline)
    if missing is not None:
        fail("no match", **missing)
    time.sleep(0.5)
    before = {"subscriptions": [[t, list(ty)] for t, ty in node.get_subscriber_names_and_types_by_node(name, ns)]}
    if args.set_sim_time:
        req = SetParameters.Request()
        req.parameters = [Parameter(name="use_sim_time", value=ParameterValue(
            type=ParameterType.PARAMETER_BOOL, bool_value=True))]
        res = call(node, node.create_client(SetParameters, f"{args.node}/set_parameters"), req,
                   max(1.0, deadline - time.monotonic()), fail)
        before["set_sim_time"] = {"successful": res.results[0].successful, "reason": res.results[0].reason}
        time.sleep(0.5)
    # The daemon's /clock reader (made once use_sim_time is on): a tick sent before it matched
    # is lost (best effort), and frames before the first tick are stamped 0, as in rclcpp.
    while not clock_pub.get_subscription_count():
        if time.monotonic() > deadline:
            fail("no /clock subscriber")
        time.sleep(0.05)

    def stamp(h):
        return h.stamp.sec * 10**9 + h.stamp.nanosec

    got = {"inference": [], "diagnostics": []}
    sim_ns = int(args.sim_start * 1e9)
    sent_clock = []
    for i in range(args.frames):
        sim_ns += 10_000_000
        c = Clock()
        c.clock.sec, c.clock.nanosec = sim_ns // 10**9, sim_ns % 10**9
        clock_pub.publish(c)
        sent_clock.append(sim_ns)
        jpub.publish(joint_state())
        time.sleep(0.003)
        tpub.write(sens_stream(i, rng))
        time.sleep(0.017)
        for s in readers["inference"].take(N=100):
            if isinstance(s, TactileInference):
                got["inference"].append(stamp(s.header))
        for s in readers["diagnostics"].take(N=20):
            if isinstance(s, DiagnosticArray) and s.status:
                st = s.status[0]
                got["diagnostics"].append({"stamp_ns": stamp(s.header), "level": st.level,
                                           "message": st.message,
                                           "values": {kv.key: kv.value for kv in st.values}})
    time.sleep(1.2)
    for s in readers["inference"].take(N=100):
        if isinstance(s, TactileInference):
            got["inference"].append(stamp(s.header))
    for s in readers["diagnostics"].take(N=20):
        if isinstance(s, DiagnosticArray) and s.status:
            st = s.status[0]
            got["diagnostics"].append({"stamp_ns": stamp(s.header), "level": st.level,
                                       "message": st.message,
                                       "values": {kv.key: kv.value for kv in st.values}})

    # The graph, as `ros2 node info` and `ros2 topic list -t` ask it.
    graph = {
        "nodes": [[n, s] for n, s in node.get_node_names_and_namespaces()],
        "subscriptions": [[t, list(ty)] for t, ty in node.get_subscriber_names_and_types_by_node(name, ns)],
        "publishers": [[t, list(ty)] for t, ty in node.get_publisher_names_and_types_by_node(name, ns)],
        "services": [[t, list(ty)] for t, ty in node.get_service_names_and_types_by_node(name, ns)],
        "topics": [[t, list(ty)] for t, ty in node.get_topic_names_and_types()],
    }

    # The parameters, as `ros2 param list/describe/set` ask them.
    timeout = max(1.0, deadline - time.monotonic())
    lst = call(node, node.create_client(ListParameters, f"{args.node}/list_parameters"),
               ListParameters.Request(), timeout, fail)
    names = sorted(lst.result.names)
    req = DescribeParameters.Request()
    req.names = names
    desc = call(node, node.create_client(DescribeParameters, f"{args.node}/describe_parameters"),
                req, timeout, fail)
    described = {d.name: {"type": d.type, "description": d.description, "read_only": d.read_only,
                          "constraints": d.additional_constraints,
                          "integer_range": [[r.from_value, r.to_value, r.step] for r in d.integer_range],
                          "floating_point_range": [[r.from_value, r.to_value, r.step]
                                                   for r in d.floating_point_range]}
                 for d in desc.descriptors}
    req = GetParameters.Request()
    req.names = names
    got_values = call(node, node.create_client(GetParameters, f"{args.node}/get_parameters"),
                      req, timeout, fail)
    # rcl_interfaces/ParameterValue: type 1 bool, 2 int, 3 double, 4 string, 9 string[]
    values = {n: {1: v.bool_value, 2: v.integer_value, 3: v.double_value, 4: v.string_value,
                  9: list(v.string_array_value)}.get(v.type)
              for n, v in zip(names, got_values.values)}
    set_client = node.create_client(SetParameters, f"{args.node}/set_parameters")
    req = SetParameters.Request()
    req.parameters = [
        Parameter(name="queue_depth", value=ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=8)),
        Parameter(name="object_model", value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                            string_value=args.set_model)),
        Parameter(name="calibration_drift_tau_s", value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                                       double_value=-5.0)),
    ]
    res = call(node, set_client, req, timeout, fail)
    sets = {p.name: {"successful": r.successful, "reason": r.reason}
            for p, r in zip(req.parameters, res.results)}
    time.sleep(0.5)

    print(json.dumps({"before": before, "sent_clock": [sent_clock[0], sent_clock[-1]], "inference": got["inference"],
                      "diagnostics": got["diagnostics"], "graph": graph, "parameters": described, "values": values,
                      "sets": sets, "rosout": logs}))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
