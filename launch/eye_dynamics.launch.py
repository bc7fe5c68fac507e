"""Launch the eye_dynamics node alone.

    ros2 launch eye_orbit_ros eye_dynamics.launch.py [real_time_factor:=0.05] [log_enabled:=true] ...

Every argument maps onto the node parameter of the same name (ros_interface.md); values are
typed explicitly, so `real_time_factor:=1` is a double, not an integer.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

# launch argument -> (node parameter, type, default, description)
ARGUMENTS = [
    ("model", "model", str, "coarse", "preset (coarse, paper) or model YAML path"),
    ("parameter_set", "parameter_set", str, "calibrated", "calibrated or seed"),
    ("eye", "eye", str, "left", "left or right"),
    ("real_time_factor", "real_time_factor", float, "1.0", "simulated s per wall s; 0 = as fast as possible"),
    ("output_rate_hz", "output_rate_hz", float, "200.0", "state topic rate, (0, 1000] Hz"),
    ("publish_clock", "publish_clock", bool, "true", "publish /clock"),
    ("start_paused", "start_paused", bool, "false", "start paused"),
    ("publish_markers", "publish_markers", bool, "false", "publish ~/markers"),
    ("command_timeout", "command_timeout", float, "0.0", "s without a command before timeout_behavior; 0 = never"),
    ("timeout_behavior", "timeout_behavior", str, "hold", "hold or rest"),
    ("log_enabled", "log.enabled", bool, "false", "built-in MCAP recorder"),
    ("log_path", "log.path", str, "", "bag file or directory ('' = bags/eye_dynamics_<timestamp>.mcap)"),
    ("log_compression", "log.compression", str, "zstd", "zstd, lz4 or none"),
]


def generate_launch_description():
    declared = [DeclareLaunchArgument(arg, default_value=default, description=desc)
                for arg, _, _, default, desc in ARGUMENTS]
    params = {name: ParameterValue(LaunchConfiguration(arg), value_type=typ)
              for arg, name, typ, _, _ in ARGUMENTS}
    node = Node(
        package="eye_orbit_ros",
        executable="eye_dynamics",
        name="eye_dynamics",
        output="screen",
        emulate_tty=True,
        parameters=[params],
    )
    return LaunchDescription(declared + [node])
