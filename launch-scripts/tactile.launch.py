"""ROS 2 launch file for the tactile inference daemon (`tactile run`), optionally with a bag
replay feeding it.

    ros2 launch launch-scripts/tactile.launch.py namespace:=/left_hand \
        object_model:=models/ms-cnn-iv-object.safetensors replay_bag:=models/demo/bowl_00

Where launch_ros is installed the daemon is a `launch_ros.actions.Node`, so what a ROS user's
launch files do applies to it: `PushRosNamespace`, `SetParameter` (e.g. `use_sim_time`),
`SetRemap`, and the parameters below, which launch_ros hands over as a params file
(`--ros-args -r __node:=NAME -r __ns:=NS --params-file FILE`, rcl's form, docs/ros.md).
Without launch_ros (a bare `launch`), the same command line is built by hand with
`ExecuteProcess` and parameters passed as `-p name:=value`.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression

try:
    from launch_ros.actions import Node
except ImportError:  # launch without launch_ros
    Node = None

ARGS = {
    "tactile": ("", "the tactile executable (empty: the `tactile` ROS package's, else `tactile` on PATH)"),
    "node_name": ("tactile", "node name"),
    "namespace": ("/", "namespace: outputs go to <namespace>/tactile/..."),
    "use_sim_time": ("false", "stamp outputs in ROS time from /clock"),
    "layout": ("allegro-uskin", "hand frame layout"),
    "preset": ("allegro-ros2", "joint-name and topic preset"),
    "object_model": ("", "object model file (empty: models/*object*.safetensors)"),
    "properties_model": ("", "properties model file (empty: models/*properties*.safetensors)"),
    "tactile_topic": ("/xServTopic", "XELA SensStream input topic"),
    "joint_topic": ("/joint_states", "JointState input topic"),
    "max_joint_age_ms": ("50.0", "newest joint state older than this is not paired"),
    "qos_reliability": ("best-effort", "input QoS: best-effort (sensor data) or reliable"),
    "publish_hand_frame": ("false", "also publish <namespace>/tactile/hand_frame"),
    "log_level": ("info", "log level: debug, info, warn, error"),
    "enclave": ("", "SROS2 enclave of the daemon and the replay, e.g. /tactile (used with "
                    "ROS_SECURITY_ENABLE=true, ROS_SECURITY_KEYSTORE, ROS_SECURITY_STRATEGY; "
                    "docs/security.md; empty: rcl's default /)"),
    "replay_bag": ("", "a rosbag2 bag to replay into the daemon (empty: none)"),
    "replay_rate": ("1.0", "replay speed"),
}

PARAMS = ["use_sim_time", "layout", "preset", "object_model", "properties_model", "tactile_topic",
          "joint_topic", "max_joint_age_ms", "qos_reliability", "publish_hand_frame"]


def installed_package(name):
    try:
        from ament_index_python.packages import get_package_prefix
        get_package_prefix(name)
        return True
    except Exception:  # not installed, or no ament index
        return False


def executable(context, cfg):
    return cfg["tactile"].perform(context) or "tactile"


def enclave_args(context, cfg, flag):
    """[flag, ENCLAVE] when the enclave argument is set, else nothing."""
    enclave = cfg["enclave"].perform(context)
    return [flag, enclave] if enclave else []


def daemon(context, cfg):
    if Node is not None:
        if not cfg["tactile"].perform(context) and installed_package("tactile"):
            where = dict(package="tactile", executable="tactile")  # ament/tactile's install
        else:
            where = dict(executable=executable(context, cfg))
        return Node(
            **where,
            arguments=["run"],
            name=cfg["node_name"],
            namespace=cfg["namespace"],
            parameters=[{p: cfg[p] for p in PARAMS}],
            ros_arguments=["--log-level", cfg["log_level"]] + enclave_args(context, cfg, "--enclave"),
            output="screen",
            sigterm_timeout="5",
        )
    cmd = [executable(context, cfg), "run", "--ros-args",
           "-r", ["__node:=", cfg["node_name"]], "-r", ["__ns:=", cfg["namespace"]],
           "--log-level", cfg["log_level"]] + enclave_args(context, cfg, "-e")
    for p in PARAMS:
        cmd += ["-p", [p, ":=", cfg[p]]]
    return ExecuteProcess(cmd=cmd, output="screen", sigterm_timeout="5")


def launch_setup(context):
    cfg = {name: LaunchConfiguration(name) for name in ARGS}
    replay = ExecuteProcess(
        cmd=[executable(context, cfg), "replay", cfg["replay_bag"], "--rate", cfg["replay_rate"],
             "--wait-for-subscribers", "2"] + enclave_args(context, cfg, "--enclave"),
        output="screen",
        condition=IfCondition(PythonExpression(["'", cfg["replay_bag"], "' != ''"])),
    )
    return [daemon(context, cfg), replay]


def generate_launch_description():
    return LaunchDescription(
        [DeclareLaunchArgument(n, default_value=d, description=h) for n, (d, h) in ARGS.items()]
        + [OpaqueFunction(function=launch_setup)]
    )
