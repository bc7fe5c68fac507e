"""Packaging for eye-orbit: the FE core (eye_orbit_core) and its ROS 2 layer (eye_orbit_ros).

One distribution serves two installs:
  * ``pip install -e .`` into a plain virtualenv: the core and the ``eye-orbit`` CLI, no ROS needed;
  * ``colcon build`` (ament_python, see package.xml): the ROS 2 package ``eye_orbit_ros`` with its
    executables under ``lib/eye_orbit_ros/`` (setup.cfg) so ``ros2 run eye_orbit_ros ...`` finds them.
Runtime Python dependencies are pinned in requirements.txt, not here, so that installing this
package never pulls or upgrades anything on its own.
"""
from glob import glob
import os

from setuptools import find_packages, setup

PACKAGE = 'eye_orbit_ros'
HERE = os.path.dirname(os.path.abspath(__file__))


def rel_glob(pattern):
    """Files matching ``pattern`` (relative to this file), as paths relative to this file."""
    return sorted(
        os.path.relpath(p, HERE)
        for p in glob(os.path.join(HERE, pattern))
        if os.path.isfile(p)
    )


setup(
    name=PACKAGE,
    version='0.1.0',
    description='Dynamic finite-element eye-orbit model served as a ROS 2 Jazzy node',
    maintainer='eye-orbit team',
    maintainer_email='eye-orbit@example.org',
    license='MIT',
    python_requires='>=3.10',
    packages=find_packages(
        include=['eye_orbit_core', 'eye_orbit_core.*', 'eye_orbit_ros', 'eye_orbit_ros.*'],
        exclude=['test', 'test.*'],
    ),
    # Everything under eye_orbit_core/data/, subfolders included, ships inside the package and is
    # read with importlib.resources: the meshes, and the parameter sets through data/config, a
    # symlink to config/ (build_py copies the files it points to, so a built install holds real
    # copies while the sources keep one). See docs/setup.md, "Package data".
    package_data={'eye_orbit_core': ['data/**/*']},
    include_package_data=False,
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        # ROS convention (share/<package>/config for launch files and users); the code reads the
        # package-data copy above, which exists in every install kind, not this one.
        ('share/' + PACKAGE + '/config', rel_glob('config/*.yaml')),
        ('share/' + PACKAGE + '/launch', rel_glob('launch/*.py')),
        # robot descriptions for robot_state_publisher / RViz (the launch files load them from here)
        ('share/' + PACKAGE + '/urdf', rel_glob('urdf/*.urdf')),
    ],
    install_requires=[],
    zip_safe=False,
    entry_points={
        'console_scripts': [
            'eye-orbit = eye_orbit_core.cli:main',
            'eye_dynamics = eye_orbit_ros.eye_dynamics:main',
            'saccade_generator = eye_orbit_ros.saccade_generator:main',
            'activation_player = eye_orbit_ros.activation_player:main',
        ],
    },
)
