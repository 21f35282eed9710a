#!/usr/bin/env python3
"""rclpy parameter client: lists the parameters of a node and gets their values through the
node's ROS 2 parameter services; prints one JSON object {"names": [...], "values": {...}}.

With --set NAME=FLOAT it then tries to change a double parameter and adds {"set": {...}}.

usage: ros_params.py NODE [--timeout S] [--set NAME=FLOAT]
"""
import argparse
import json
import sys

import rclpy
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters


def value(v):
    # rcl_interfaces/ParameterValue: type 1 bool, 2 int, 3 double, 4 string, 9 string[]
    return {1: v.bool_value, 2: v.integer_value, 3: v.double_value, 4: v.string_value,
            9: list(v.string_array_value)}.get(v.type)


def call(node, client, req, timeout):
    if not client.wait_for_service(timeout_sec=timeout):
        print(json.dumps({"error": f"no service {client.srv_name}"}))
        sys.exit(2)
    fut = client.call_async(req)
    rclpy.spin_until_future_complete(node, fut, timeout_sec=timeout)
    if fut.result() is None:
        print(json.dumps({"error": f"no answer from {client.srv_name}"}))
        sys.exit(2)
    return fut.result()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("node")
    ap.add_argument("--timeout", type=float, default=30.0)
    ap.add_argument("--set")
    args = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node("ros_params")
    lst = call(node, node.create_client(ListParameters, f"{args.node}/list_parameters"),
               ListParameters.Request(), args.timeout)
    names = sorted(lst.result.names)
    req = GetParameters.Request()
    req.names = names
    got = call(node, node.create_client(GetParameters, f"{args.node}/get_parameters"), req, args.timeout)
    out = {"names": names, "values": {n: value(v) for n, v in zip(names, got.values)}}
    if args.set:
        name, v = args.set.split("=", 1)
        req = SetParameters.Request()
        req.parameters = [Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                                    double_value=float(v)))]
        res = call(node, node.create_client(SetParameters, f"{args.node}/set_parameters"), req, args.timeout)
        out["set"] = {"successful": res.results[0].successful, "reason": res.results[0].reason}
    print(json.dumps(out))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
