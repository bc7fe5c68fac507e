"""Two eyes: a left and a right eye_dynamics node, driven by one saccade_generator with
conjugate targets.

    ros2 launch eye_orbit_ros two_eyes.launch.py [backend:=fe] [real_time_factor:=0.02]
    ros2 topic pub --once /saccade_generator/gaze_target geometry_msgs/msg/Vector3Stamped \\
        "{header: {frame_id: head}, vector: {x: 1.0, y: -0.1, z: 0.0}}"

Each node comes from eye_dynamics.launch.py in its own namespace, /left_eye and /right_eye
(topics /left_eye/eye_dynamics/joint_states, ...; its robot_state_publisher shows both eyes'
description, urdf/eyes.urdf: the head link with the orbits 32 mm to either side). The left node
is the time source (/clock); the right one publishes none. The generator (mode live, eyes
[left, right]) plans each gaze target for both eyes, each on its own model, and starts both
saccades at the same simulated time; it paces each eye by that eye's ~/joint_states stamps, so
every eye gets its profile at its own simulation time even when one node runs behind the
other. Both nodes record (log_enabled) into <log_dir>/<eye>_eye/.
"""
import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, GroupAction, IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node, PushRosNamespace
from launch_ros.parameter_descriptions import ParameterValue

from eye_orbit_ros.parameters import BY_NAME

SHARED = ("model", "parameter_set", "backend", "rom")  # the generator plans on the nodes' model
EYES = ("left", "right")
HERE = os.path.dirname(os.path.abspath(__file__))


def _eye(eye, clock):
    arguments = {name: LaunchConfiguration(name) for name in SHARED + ("real_time_factor", "log_enabled")}
    arguments.update({
        "eye": eye,
        "publish_clock": clock,
        "robot_description": "eyes.urdf",
        "log_path": [LaunchConfiguration("log_dir"), f"/{eye}_eye/"],
        # every step on ~/joint_states: the generator's pacing of this eye (as the demo's /clock)
        "output_rate_hz": "1000.0",
    })
    return GroupAction([
        PushRosNamespace(f"{eye}_eye"),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(os.path.join(HERE, "eye_dynamics.launch.py")),
                                 launch_arguments=list(arguments.items())),
    ])


def generate_launch_description():
    generator = Node(
        package="eye_orbit_ros",
        executable="saccade_generator",
        name="saccade_generator",
        output="screen",
        emulate_tty=True,
        parameters=[{name: ParameterValue(LaunchConfiguration(name), value_type=str) for name in SHARED}
                    | {"search": ParameterValue(LaunchConfiguration("search"), value_type=bool), "mode": "live", "eyes": list(EYES),
                       "topic": "/{eye}_eye/eye_dynamics/activations",
                       "joint_states_topic": "/{eye}_eye/eye_dynamics/joint_states"}],
    )
    declared = [DeclareLaunchArgument(name, default_value=str(BY_NAME[name].default),
                                      description=BY_NAME[name].description) for name in SHARED]
    declared += [
        DeclareLaunchArgument("real_time_factor", default_value="0.02",
                              description="simulated s per wall s of both nodes (0 = as fast as possible)"),
        DeclareLaunchArgument("log_enabled", default_value="false", description=BY_NAME["log.enabled"].description),
        DeclareLaunchArgument("search", default_value="true",
                              description="the generator searches each pulse on the model from where the eye is held "
                                          "(with the FE backend minutes per target); false: the main-sequence rule"),
        DeclareLaunchArgument("log_dir", default_value="bags",
                              description="each node records into <log_dir>/<eye>_eye/ (timestamped files)"),
    ]
    return LaunchDescription(declared + [_eye("left", "true"), _eye("right", "false"), generator])
