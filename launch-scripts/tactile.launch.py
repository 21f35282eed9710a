"""ROS 2 launch file for the tactile inference daemon (`tactile run`), optionally with a bag
replay feeding it.

    ros2 launch launch-scripts/tactile.launch.py namespace:=/left_hand \
        object_model:=models/object.safetensors replay_bag:=models/demo/bowl_00

`tactile` is a plain executable (no ROS package): it is started with ExecuteProcess and takes
its settings as ROS 2 arguments (`--ros-args -p name:=value -r from:=to`), declared as ROS
parameters of the node (`ros2 param list /tactile`).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression

ARGS = {
    "tactile": ("tactile", "the tactile executable (path or name on PATH)"),
    "node_name": ("tactile", "node name"),
    "namespace": ("/", "namespace: outputs go to <namespace>/tactile/..."),
    "layout": ("allegro-uskin", "hand frame layout"),
    "preset": ("allegro-ros2", "joint-name and topic preset"),
    "object_model": ("", "object model file (empty: models/*object*.safetensors)"),
    "properties_model": ("", "properties model file (empty: models/*properties*.safetensors)"),
    "tactile_topic": ("/xServTopic", "XELA SensStream input topic"),
    "joint_topic": ("/joint_states", "JointState input topic"),
    "max_joint_age_ms": ("50.0", "newest joint state older than this is not paired"),
    "qos_reliability": ("best-effort", "input QoS: best-effort (sensor data) or reliable"),
    "publish_hand_frame": ("false", "also publish <namespace>/tactile/hand_frame"),
    "interfaces": ("", "comma-separated IP addresses of the interfaces to use (empty: all)"),
    "replay_bag": ("", "a rosbag2 bag to replay into the daemon (empty: none)"),
    "replay_rate": ("1.0", "replay speed"),
}

PARAMS = ["layout", "preset", "object_model", "properties_model", "tactile_topic", "joint_topic",
          "max_joint_age_ms", "qos_reliability", "publish_hand_frame", "interfaces"]


def generate_launch_description():
    cfg = {name: LaunchConfiguration(name) for name in ARGS}
    cmd = [cfg["tactile"], "run", "--ros-args",
           "-r", ["__node:=", cfg["node_name"]], "-r", ["__ns:=", cfg["namespace"]]]
    for p in PARAMS:
        cmd += ["-p", [p, ":=", cfg[p]]]
    daemon = ExecuteProcess(cmd=cmd, output="screen", sigterm_timeout="5")
    replay = ExecuteProcess(
        cmd=[cfg["tactile"], "replay", cfg["replay_bag"], "--rate", cfg["replay_rate"],
             "--wait-for-subscribers", "2"],
        output="screen",
        condition=IfCondition(PythonExpression(["'", cfg["replay_bag"], "' != ''"])),
    )
    return LaunchDescription(
        [DeclareLaunchArgument(n, default_value=d, description=h) for n, (d, h) in ARGS.items()]
        + [daemon, replay]
    )
