"""Demo: the eye_dynamics node recording an MCAP bag, driven by the saccade_generator.

    ros2 launch eye_orbit_ros demo.launch.py [real_time_factor:=0.05] [log_path:=bags/]

The node comes from eye_dynamics.launch.py (included, so its arguments and defaults are the
node's parameter table); this file only sets what the demo needs. The coarse model cannot step
in real time on a laptop (20-700 ms per 1 ms step), so the demo's real-time factor is 0.02;
the bag lands in bags/eye_dynamics_<timestamp>.mcap.
"""
import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from eye_orbit_ros.parameters import BY_NAME

# what the demo sets on the node, as launch argument text
DEMO = {
    "log_enabled": "true",
    "publish_markers": "true",
    # /clock every step: the generator publishes the profile at each tick, and 5 ms
    # jumps of a maximal burst are too violent for the solver (docs/validation.md)
    "output_rate_hz": "1000.0",
}
SHARED = ("model", "parameter_set", "eye", "backend", "rom")  # the generator plans on the node's model


def generate_launch_description():
    passed = SHARED + ("real_time_factor", "log_path")
    node = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                                   "eye_dynamics.launch.py")),
        launch_arguments=[(name, LaunchConfiguration(name)) for name in passed] + list(DEMO.items()),
    )
    saccades = Node(
        package="eye_orbit_ros",
        executable="saccade_generator",
        name="saccade_generator",
        output="screen",
        emulate_tty=True,
        # publishes to /eye_dynamics/activations, follows /clock
        parameters=[{name: ParameterValue(LaunchConfiguration(name), value_type=str) for name in SHARED}],
    )
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=str(BY_NAME[name].default), description=BY_NAME[name].description)
         for name in SHARED]
        + [DeclareLaunchArgument("real_time_factor", default_value="0.02",
                                 description="simulated s per wall s (0 = as fast as possible); the demo's 0.02 "
                                             "is what the coarse model can keep up with"),
           DeclareLaunchArgument("log_path", default_value=str(BY_NAME["log.path"].default),
                                 description=BY_NAME["log.path"].description),
           node, saccades])
