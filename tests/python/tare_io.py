#!/usr/bin/env python3
"""Checks `tactile run`'s calibration from outside: the `~/tare` service, the calibration
values of /diagnostics, the drift parameter, and the per-property answers.

- rclpy (Fast DDS) publishes sensor_msgs/JointState on /joint_states, calls the daemon's
  tare service (std_srvs/srv/Trigger) and sets `calibration_drift_tau_s` through its
  set_parameters service;
- Cyclone DDS publishes xela_server_ros2/SensStream on /xServTopic at --rate: first an idle
  hand (every taxel about 30 000 counts, a few counts of noise), then the index fingertip
  pressed (its z 3 000 counts higher), and reads /tactile/inference, /tactile/properties and
  /diagnostics.

Phases: idle (the daemon tares by itself at the first quiet window), then a tare request
("idle"), pressed, a tare request ("pressed"), then the drift parameter set to 30 s.
Prints one JSON object: {"idle", "pressed", "set_drift", "diagnostics", "inference",
"properties"}.

usage: tare_io.py --node /tactile [--rate HZ] [--timeout S]
"""
import argparse
import json
import os
import random
import sys
import threading
import time

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from hand_io import Classification, SensStream, SensorFull, Taxel, joint_state, wait_matched
from fault_inject import DiagnosticArray, TactileInference


def sens_stream(i, rng, press):
    sensors = []
    for pos in range(1, 16):
        taxels = []
        for _ in range(16):
            noise = rng.randrange(0, 9)
            z = 33000 if press and pos == 1 else 30000
            taxels.append(Taxel(30000 + noise, 29000 + noise, z + noise))
        sensors.append(SensorFull(message=i, time=time.time(), model="uSPa46" if pos < 13 else "uSCu",
                                  sensor_pos=pos, taxels=taxels, forces=[]))
    return SensStream(sensors=sensors)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--node", default="/tactile")
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--timeout", type=float, default=60.0)
    ap.add_argument("--hold", type=float, default=0.0,
                    help="seconds the tip stays pressed after the drift step")
    args = ap.parse_args()
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
    rng = random.Random(3)
    t_start = time.monotonic()

    def fail(what, **kw):
        print(json.dumps({"error": what, **kw}))
        sys.exit(2)

    rclpy.init()
    node = rclpy.create_node("tare_io")
    jpub = node.create_publisher(JointState, "/joint_states",
                                 QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                                            history=HistoryPolicy.KEEP_LAST))
    tare = node.create_client(Trigger, f"{args.node}/tare")
    set_params = node.create_client(SetParameters, f"{args.node}/set_parameters")
    spin = threading.Thread(target=rclpy.spin, args=(node,), daemon=True)
    spin.start()

    dp = DomainParticipant(domain)
    reliable = Qos(Policy.Reliability.Reliable(max_blocking_time=1_000_000_000), Policy.History.KeepLast(200))
    tpub = DataWriter(dp, Topic(dp, "rt/xServTopic", SensStream), qos=reliable)
    readers = {
        "inference": DataReader(dp, Topic(dp, "rt/tactile/inference", TactileInference), qos=reliable),
        "properties": DataReader(dp, Topic(dp, "rt/tactile/properties", Classification), qos=reliable),
        "diagnostics": DataReader(dp, Topic(dp, "rt/diagnostics", DiagnosticArray), qos=reliable),
    }
    phase = {"name": "match", "press": False}
    got = {"inference": [], "properties": [], "diagnostics": []}
    stop = threading.Event()

    def stamp(h):
        return h.stamp.sec * 10**9 + h.stamp.nanosec

    def read_loop():
        while not stop.is_set():
            any_ = False
            for s in readers["inference"].take(N=100):
                if isinstance(s, TactileInference):
                    any_ = True
                    got["inference"].append({
                        "phase": phase["name"], "stamp_ns": stamp(s.header),
                        "property_labels": list(s.property_labels),
                        "property_probabilities": list(s.property_probabilities),
                        "property_names": list(s.property_names),
                        "property_levels": list(s.property_levels),
                        "property_confidences": list(s.property_confidences),
                    })
            for s in readers["properties"].take(N=100):
                if isinstance(s, Classification):
                    any_ = True
                    got["properties"].append({
                        "phase": phase["name"], "stamp_ns": stamp(s.header),
                        "results": [[h.class_id, h.score] for h in s.results],
                    })
            for s in readers["diagnostics"].take(N=20):
                if isinstance(s, DiagnosticArray) and s.status:
                    any_ = True
                    st = s.status[0]
                    got["diagnostics"].append({
                        "phase": phase["name"], "level": st.level, "message": st.message,
                        "values": {kv.key: kv.value for kv in st.values},
                    })
            if not any_:
                time.sleep(0.001)

    reader = threading.Thread(target=read_loop, daemon=True)
    reader.start()

    # Wait until every peer matched, and the service is there.
    deadline = t_start + args.timeout
    missing = wait_matched(tpub, jpub, readers, deadline)
    if missing is not None:
        fail("no match", **missing)
    if not tare.wait_for_service(timeout_sec=max(1.0, deadline - time.monotonic())):
        fail(f"no service {args.node}/tare")
    time.sleep(1.0)  # the peers match back (volatile durability)

    def publish_loop():
        period = 1.0 / args.rate
        t0 = time.monotonic()
        i = 0
        while not stop.is_set():
            due = t0 + i * period
            while time.monotonic() < due:
                time.sleep(max(0.0, min(0.001, due - time.monotonic())))
            jpub.publish(joint_state())
            time.sleep(0.003)
            tpub.write(sens_stream(i, rng, phase["press"]))
            i += 1

    def call(client, req):
        fut = client.call_async(req)
        end = time.monotonic() + 20.0
        while not fut.done():
            if time.monotonic() > end or time.monotonic() > deadline:
                fail(f"no answer from {client.srv_name}")
            time.sleep(0.01)
        return fut.result()

    def tare_call():
        r = call(tare, Trigger.Request())
        return {"success": r.success, "message": r.message}

    def wait_diag(pred, what):
        end = time.monotonic() + 10.0
        while time.monotonic() < end:
            if any(pred(d) for d in list(got["diagnostics"])):
                return
            time.sleep(0.05)
        fail(f"no /diagnostics with {what}", diagnostics=got["diagnostics"][-3:])

    # A first joint state ahead of the first tactile message (two DDS implementations).
    jpub.publish(joint_state())
    time.sleep(0.02)
    publisher = threading.Thread(target=publish_loop, daemon=True)
    phase["name"] = "idle"
    publisher.start()
    wait_diag(lambda d: d["phase"] == "idle" and d["values"].get("calibration_tared") == "true",
              "the first tare")
    out = {"idle": tare_call()}

    phase["name"], phase["press"] = "pressed", True
    time.sleep(0.5)
    out["pressed"] = tare_call()
    wait_diag(lambda d: d["phase"] == "pressed" and d["values"].get("calibration_tares_refused", "0") != "0",
              "the refusal")

    phase["name"] = "drift"
    req = SetParameters.Request()
    req.parameters = [Parameter(name="calibration_drift_tau_s", value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=30.0))]
    res = call(set_params, req).results[0]
    out["set_drift"] = {"successful": res.successful, "reason": res.reason}
    if res.successful:
        wait_diag(lambda d: d["values"].get("calibration_drift_tau_s") == "30", "drift tau 30")

    time.sleep(args.hold)
    stop.set()
    publisher.join(timeout=2)
    time.sleep(0.3)
    reader.join(timeout=2)
    out.update(got)
    print(json.dumps(out))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
