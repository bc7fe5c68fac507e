"""Launch the eye_dynamics node alone, with robot_state_publisher for RViz when it is installed.

    ros2 launch eye_orbit_ros eye_dynamics.launch.py [real_time_factor:=0.05] [log_enabled:=true] ...

One argument per node parameter whose default is fixed (eye_orbit_ros.parameters: the table
the node declares from; '.' in a parameter name becomes '_', so log.enabled is log_enabled).
Values are typed explicitly, so `real_time_factor:=1` is a double, not an integer.

robot_state_publisher gets the description `urdf/<robot_description>` (default: the eye's own,
<eye>_eye.urdf, whose joints are the node's joint_names) and the node's ~/joint_states, so /tf
holds the globe's frame; without robot_state_publisher the launch logs that and starts the node
alone. Launched in a namespace (two_eyes.launch.py), both follow it.
"""
import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, LogInfo, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from eye_orbit_ros.parameters import launch_arguments

# share/eye_orbit_ros/urdf in an install, urdf/ in the sources: beside this file's launch/
URDF_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir, "urdf")


def robot_state_publisher_installed():
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    try:
        get_package_share_directory("robot_state_publisher")
    except (PackageNotFoundError, OSError):  # OSError: no ament prefix at all (AMENT_PREFIX_PATH unset)
        return False
    return True


def _robot_state_publisher(context):
    name = context.launch_configurations["robot_description"] or f"{context.launch_configurations['eye']}_eye.urdf"
    path = os.path.normpath(os.path.join(URDF_DIR, name))
    if not robot_state_publisher_installed():
        return [LogInfo(msg=f"robot_state_publisher is not installed: no /tf for {name} "
                            "(apt install ros-jazzy-robot-state-publisher); starting the node alone")]
    with open(path) as f:
        description = f.read()
    return [Node(package="robot_state_publisher", executable="robot_state_publisher", name="robot_state_publisher",
                 output="screen", parameters=[{"robot_description": description}],
                 remappings=[("joint_states", "eye_dynamics/joint_states")])]


def generate_launch_description():
    arguments = launch_arguments()
    declared = [DeclareLaunchArgument(arg, default_value=default, description=desc)
                for arg, _, _, default, desc in arguments]
    declared.append(DeclareLaunchArgument(
        "robot_description", default_value="",
        description="URDF file in the package's urdf/ for robot_state_publisher ('' = <eye>_eye.urdf)"))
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
    return LaunchDescription(declared + [node, OpaqueFunction(function=_robot_state_publisher)])
