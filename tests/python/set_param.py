#!/usr/bin/env python3
"""rclpy parameter client: sets one string parameter of a node through its set_parameters
service and prints {"successful": bool, "reason": str}.

usage: set_param.py NODE NAME VALUE [--timeout S]
"""
import argparse
import json
import sys

import rclpy
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("node")
    ap.add_argument("name")
    ap.add_argument("value")
    ap.add_argument("--timeout", type=float, default=30.0)
    args = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node("set_param")
    client = node.create_client(SetParameters, f"{args.node}/set_parameters")
    if not client.wait_for_service(timeout_sec=args.timeout):
        print(json.dumps({"error": f"no service {client.srv_name}"}))
        sys.exit(2)
    req = SetParameters.Request()
    req.parameters = [Parameter(name=args.name, value=ParameterValue(
        type=ParameterType.PARAMETER_STRING, string_value=args.value))]
    fut = client.call_async(req)
    rclpy.spin_until_future_complete(node, fut, timeout_sec=args.timeout)
    if fut.result() is None:
        print(json.dumps({"error": "no answer"}))
        sys.exit(2)
    r = fut.result().results[0]
    print(json.dumps({"successful": r.successful, "reason": r.reason}))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
