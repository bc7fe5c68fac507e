"""Launch the eye_dynamics node alone.

    ros2 launch eye_orbit_ros eye_dynamics.launch.py [real_time_factor:=0.05] [log_enabled:=true] ...

One argument per node parameter whose default is fixed (eye_orbit_ros.parameters: the table
the node declares from; '.' in a parameter name becomes '_', so log.enabled is log_enabled).
Values are typed explicitly, so `real_time_factor:=1` is a double, not an integer.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from eye_orbit_ros.parameters import launch_arguments


def generate_launch_description():
    arguments = launch_arguments()
    declared = [DeclareLaunchArgument(arg, default_value=default, description=desc)
                for arg, _, _, default, desc in arguments]
    params = {name: ParameterValue(LaunchConfiguration(arg), value_type=typ)
              for arg, name, typ, _, _ in arguments}
    node = Node(
        package="eye_orbit_ros",
        executable="eye_dynamics",
        name="eye_dynamics",
        output="screen",
        emulate_tty=True,
        parameters=[params],
    )
    return LaunchDescription(declared + [node])
