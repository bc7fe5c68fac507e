"""Demo: the eye_dynamics node recording an MCAP bag, driven by the saccade_generator.

    ros2 launch eye_orbit_ros demo.launch.py [real_time_factor:=0.05] [log_path:=bags/]

The coarse model cannot step in real time on a laptop (20-700 ms per 1 ms step), so the
default real-time factor is 0.02; the bag lands in bags/eye_dynamics_<timestamp>.mcap.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description():
    rtf = LaunchConfiguration("real_time_factor")
    log_path = LaunchConfiguration("log_path")
    # the generator plans its activations on the same model as the node's
    same_model = {name: ParameterValue(LaunchConfiguration(name), value_type=str)
                  for name in ("model", "parameter_set", "eye")}
    eye = Node(
        package="eye_orbit_ros",
        executable="eye_dynamics",
        name="eye_dynamics",
        output="screen",
        emulate_tty=True,
        parameters=[same_model, {
            "real_time_factor": ParameterValue(rtf, value_type=float),
            "log.enabled": True,
            "log.path": ParameterValue(log_path, value_type=str),
            "publish_markers": True,
            # /clock every step: the generator publishes the profile at each tick, and 5 ms
            # jumps of a maximal burst are too violent for the solver (docs/validation.md)
            "output_rate_hz": 1000.0,
        }],
    )
    saccades = Node(
        package="eye_orbit_ros",
        executable="saccade_generator",
        name="saccade_generator",
        output="screen",
        emulate_tty=True,
        parameters=[same_model],  # publishes to /eye_dynamics/activations, follows /clock
    )
    return LaunchDescription([
        DeclareLaunchArgument("model", default_value="coarse", description="preset or model YAML"),
        DeclareLaunchArgument("parameter_set", default_value="calibrated", description="calibrated or seed"),
        DeclareLaunchArgument("eye", default_value="left", description="left or right"),
        DeclareLaunchArgument("real_time_factor", default_value="0.02",
                              description="simulated s per wall s (0 = as fast as possible)"),
        DeclareLaunchArgument("log_path", default_value="",
                              description="bag file or directory ('' = bags/eye_dynamics_<timestamp>.mcap)"),
        eye,
        saccades,
    ])
