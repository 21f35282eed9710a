#!/usr/bin/env python3
"""An rclpy (ROS 2 Jazzy, Fast DDS) subscriber: prints one JSON object with the `data` of every
std_msgs/String received on a topic, once `--count` arrived or `--timeout` passed. Prints
`ready` on stderr once the subscription exists.

usage: ros_listen.py TOPIC --count N [--timeout S] [--best-effort]
"""
import argparse
import json
import sys
import time

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("topic")
    ap.add_argument("--count", type=int, required=True)
    ap.add_argument("--timeout", type=float, default=60.0)
    ap.add_argument("--best-effort", action="store_true")
    args = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node("ros_listen")
    got = []
    rel = ReliabilityPolicy.BEST_EFFORT if args.best_effort else ReliabilityPolicy.RELIABLE
    node.create_subscription(String, args.topic, lambda m: got.append(m.data),
                             QoSProfile(depth=1000, reliability=rel))
    print("ready", file=sys.stderr, flush=True)
    end = time.monotonic() + args.timeout
    while len(got) < args.count and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    # A little longer: more than --count would be a failure too.
    stop = time.monotonic() + 0.5
    while time.monotonic() < stop:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(json.dumps({"data": got}))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
