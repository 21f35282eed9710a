#!/usr/bin/env python3
"""Injects faults into `tactile run` while valid hand frames keep flowing, with DDS
implementations nobody here wrote, and records what comes out.

- rclpy (Fast DDS) publishes sensor_msgs/JointState on /joint_states: valid ones, NaN and
  infinite positions, raw random bytes, header stamps that jump back; it also stops for a
  while (a joint stream that stalls) and comes back;
- Cyclone DDS publishes xela_server_ros2/SensStream on /xServTopic: valid frames at 100 Hz,
  random bytes (a second participant with a same-named type of raw octets), wrong taxel
  counts, unknown and duplicated sensor_pos, a frozen patch and an all-zero patch, SensorFull
  times that jump back, and a burst at 10x the rate;
- Cyclone DDS readers take /tactile/inference (every prediction, with the model ids) and
  /diagnostics.

Every valid frame's taxels are written out, so the caller can recompute the predictions.
Prints one JSON object: {"phases", "valid", "injected", "inference", "diagnostics"}.

usage: fault_inject.py [--timeout S] [--drain-timeout S] [--seed N] [--phases a,b,...] [--at PHASE=SHELL]...
  --phases: run only these phases, in this order (steady1..steady4: valid frames only;
            until:FILE: valid frames until FILE exists, e.g. the output of an --at command)
  --at PHASE=SHELL: start SHELL (in the background) when PHASE starts, e.g. a SIGHUP
"""
import argparse
import json
import math
import os
import random
import subprocess
import sys
import threading
import time
from dataclasses import dataclass

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from sensor_msgs.msg import JointState

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.annotations import final
from cyclonedds.idl.types import array, float32, int32, sequence, uint8, uint64
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from hand_io import Header, SensStream, SensorFull, Taxel, JOINTS


@final
@dataclass
class RawSensStream(IdlStruct, typename="xela_server_ros2::msg::dds_::SensStream_"):
    """Same DDS type name as SensStream, but 96 raw octets: plain CDR of a fixed array is
    the bytes themselves, so the daemon reads random bytes after the encapsulation."""
    data: array[uint8, 96]


@final
@dataclass
class TactileInference(IdlStruct, typename="tactile_msgs::msg::dds_::TactileInference_"):
    header: Header
    layout: str
    object_model_id: str
    properties_model_id: str
    object_labels: sequence[str]
    object_probabilities: sequence[float32]
    object_class: int32
    object_confidence: float32
    property_labels: sequence[str]
    property_probabilities: sequence[float32]
    property_names: sequence[str]
    property_levels: sequence[str]
    property_confidences: sequence[float32]
    receive_to_publish_ns: uint64


@final
@dataclass
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str
    value: str


@final
@dataclass
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: uint8
    name: str
    message: str
    hardware_id: str
    values: sequence[KeyValue]


@final
@dataclass
class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header
    status: sequence[DiagnosticStatus]


JOINT_POSITIONS = [0.1 + 0.01 * k for k in range(16)]
FROZEN_POS, ZERO_POS = 6, 14  # middle.p1, thumb.p1


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--timeout", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--at", action="append", default=[])
    ap.add_argument("--drain-timeout", type=float, default=60.0)
    ap.add_argument("--phases", default="")
    args = ap.parse_args()
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
    rng = random.Random(args.seed)

    rclpy.init()
    node = rclpy.create_node("fault_inject_joints")
    jpub = node.create_publisher(JointState, "/joint_states",
                                 QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                                            history=HistoryPolicy.KEEP_LAST))
    spin = threading.Thread(target=rclpy.spin, args=(node,), daemon=True)
    spin.start()

    reliable = Qos(Policy.Reliability.Reliable(max_blocking_time=1_000_000_000), Policy.History.KeepLast(2000))
    dp = DomainParticipant(domain)
    tpub = DataWriter(dp, Topic(dp, "rt/xServTopic", SensStream), qos=reliable)
    dp_raw = DomainParticipant(domain)
    rawpub = DataWriter(dp_raw, Topic(dp_raw, "rt/xServTopic", RawSensStream), qos=reliable)
    inference_reader = DataReader(dp, Topic(dp, "rt/tactile/inference", TactileInference), qos=reliable)
    diag_reader = DataReader(dp, Topic(dp, "rt/diagnostics", DiagnosticArray), qos=reliable)
    phase = {"name": "match"}
    inference, diagnostics = [], []
    stop = threading.Event()

    def read_loop():
        while not stop.is_set():
            got = False
            for s in inference_reader.take(N=200):
                if not isinstance(s, TactileInference):
                    continue
                got = True
                inference.append({
                    "phase": phase["name"],
                    "object_model_id": s.object_model_id,
                    "properties_model_id": s.properties_model_id,
                    "object": dict(zip(s.object_labels, s.object_probabilities)),
                    "properties": list(s.property_probabilities),
                })
            for s in diag_reader.take(N=20):
                if not isinstance(s, DiagnosticArray):
                    continue
                got = True
                st = s.status[0]
                diagnostics.append({"phase": phase["name"], "level": st.level, "message": st.message,
                                    "values": {kv.key: kv.value for kv in st.values}})
            if not got:
                time.sleep(0.001)

    reader = threading.Thread(target=read_loop, daemon=True)
    reader.start()

    deadline = time.monotonic() + args.timeout
    while True:
        ok = (len(tpub.get_matched_subscriptions()) >= 1 and len(rawpub.get_matched_subscriptions()) >= 1
              and jpub.get_subscription_count() >= 1
              and len(inference_reader.get_matched_publications()) >= 1
              and len(diag_reader.get_matched_publications()) >= 1)
        if ok:
            break
        if time.monotonic() > deadline:
            print(json.dumps({"error": "no match"}))
            sys.exit(2)
        time.sleep(0.05)
    time.sleep(1.0)

    valid = []  # per valid SensStream sent: {"phase", "taxels": {pos: [[x,y,z]*16]}}
    injected = {}
    header_back = {"offset_ns": 0}

    def count(kind, n=1):
        injected[kind] = injected.get(kind, 0) + n

    def joint_state(positions=None, stamp_offset_ns=0):
        js = JointState()
        now = time.time_ns() + stamp_offset_ns
        js.header.stamp.sec, js.header.stamp.nanosec = now // 10**9, now % 10**9
        js.name = list(JOINTS)
        js.position = list(positions or JOINT_POSITIONS)
        return js

    def taxels_for(pos, mode):
        if mode == "frozen" and pos == FROZEN_POS:
            return [(30000 + k, 31000, 32000) for k in range(16)]
        if mode == "zero" and pos == ZERO_POS:
            return [(0, 0, 0)] * 16
        return [(rng.randrange(20000, 40000), rng.randrange(20000, 40000), rng.randrange(20000, 40000))
                for _ in range(16)]

    def send_valid(i, mode="", time_offset_s=0.0):
        tax = {}
        sensors = []
        t = time.time() + time_offset_s
        for pos in range(1, 16):
            m = "frozen" if mode == "dead" and pos == FROZEN_POS else "zero" if mode == "dead" and pos == ZERO_POS else ""
            tv = taxels_for(pos, m)
            tax[pos] = tv
            sensors.append(SensorFull(message=i, time=t, model="uSPa46" if pos < 13 else "uSCu",
                                      sensor_pos=pos, taxels=[Taxel(*x) for x in tv], forces=[]))
        tpub.write(SensStream(sensors=sensors))
        valid.append({"phase": phase["name"], "taxels": {str(p): v for p, v in tax.items()}})

    def bad_stream(kind, i):
        sensors = []
        for pos in range(1, 16):
            n = 15 if kind == "taxel_count" and pos == 3 else 16
            p = 99 if kind == "unknown_sensor_pos" and pos == 15 else 3 if kind == "duplicate_sensor_pos" and pos == 4 else pos
            sensors.append(SensorFull(message=i, time=time.time(), model="uSPa46", sensor_pos=p,
                                      taxels=[Taxel(25000, 25000, 25000)] * n, forces=[]))
        tpub.write(SensStream(sensors=sensors))
        count(kind)

    period = 0.01
    frame = [0]

    def run_phase(name, frames, rate_factor=1, joints_every=1, extra=None, mode="", joints=True,
                  time_offset=None, joint_offset=None):
        phase["name"] = name
        for a in args.at:
            at, cmd = a.split("=", 1)
            if at == name:
                subprocess.Popen(["bash", "-c", cmd])
        p = period / rate_factor
        t0 = time.monotonic()
        for k in range(frames):
            due = t0 + k * p
            while time.monotonic() < due:
                time.sleep(max(0.0, min(0.0005, due - time.monotonic())))
            i = frame[0]
            frame[0] += 1
            if joints and k % joints_every == 0:
                off = joint_offset(k) if joint_offset else 0
                if off:
                    count("joint_header_backwards")
                jpub.publish(joint_state(stamp_offset_ns=off))
                if rate_factor == 1:
                    time.sleep(0.003)
            toff = time_offset(k) if time_offset else 0.0
            if toff:
                count("tactile_time_backwards")
            send_valid(i, mode, toff)
            if extra:
                extra(k, i)

    def garbage(k, i):
        rawpub.write(RawSensStream(data=[rng.randrange(256) for _ in range(96)]))
        count("tactile_random_bytes")
        jpub.publish(bytes(rng.randrange(256) for _ in range(rng.randrange(4, 200))))
        count("joint_random_bytes")

    def wrong_taxels(k, i):
        bad_stream("taxel_count", i)

    def sensor_pos(k, i):
        bad_stream("unknown_sensor_pos" if k % 2 == 0 else "duplicate_sensor_pos", i)

    def bad_joints(k, i):
        pos = list(JOINT_POSITIONS)
        pos[k % 16] = float("nan") if k % 2 == 0 else float("inf") * (1 if k % 4 == 1 else -1)
        jpub.publish(joint_state(pos))
        count("joint_nan" if k % 2 == 0 else "joint_inf")

    phases = [
        ("warmup", dict(frames=100)),
        ("random_bytes", dict(frames=100, extra=garbage)),
        ("taxel_count", dict(frames=50, extra=wrong_taxels)),
        ("sensor_pos", dict(frames=100, extra=sensor_pos)),
        ("joint_not_finite", dict(frames=100, extra=bad_joints)),
        ("joint_stall", dict(frames=150, joints=False)),
        ("joint_resume", dict(frames=100)),
        ("dead_patch", dict(frames=250, mode="dead")),
        ("patch_recovery", dict(frames=150)),
        ("stamps_backwards", dict(frames=100, time_offset=lambda k: -5.0 if k % 20 == 10 else 0.0,
                                  joint_offset=lambda k: -5 * 10**9 if k % 20 == 5 else 0)),
        ("burst_10x", dict(frames=1000, rate_factor=10, joints_every=10)),
        ("tail", dict(frames=150)),
    ]
    if args.phases:
        known = dict(phases)
        known.update({f"steady{n}": dict(frames=150) for n in range(1, 5)})
        phases = [(name, known.get(name, {})) for name in args.phases.split(",")]
    started = {}
    for name, kw in phases:
        started[name] = len(valid)
        if name.startswith("until:"):
            # Valid frames, 50 at a time, until the file exists (an --at command finished),
            # for at most 30 s.
            path = name.split(":", 1)[1]
            end = time.monotonic() + 30
            while not (os.path.exists(path) and os.path.getsize(path) > 0) and time.monotonic() < end:
                run_phase(name, frames=50)
            continue
        run_phase(name, **kw)
    phase["name"] = "end"
    # Until the daemon has published every frame it made and they all arrived (its queue
    # may hold a backlog), then two more diagnostics periods so the totals include all.
    drain_end = time.monotonic() + args.drain_timeout
    while time.monotonic() < drain_end:
        d = diagnostics[-1]["values"] if diagnostics else {}
        made, published = int(d.get("frames_made", -1)), int(d.get("frames_published", -2))
        if diagnostics and diagnostics[-1]["phase"] == "end" and made == published and len(inference) >= published:
            break
        time.sleep(0.1)
    time.sleep(2.2)
    stop.set()
    reader.join(timeout=2)
    print(json.dumps({"phases": started, "valid": valid, "injected": injected,
                      "inference": inference, "diagnostics": diagnostics}))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
