"""Setup script for the puma_force_ros ament_python package."""

from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'puma_force_ros'


def _config_data_files() -> list[tuple[str, list[str]]]:
    """Map every file under config/ (recursively) to share/<package>/config/..."""
    grouped: dict[str, list[str]] = {}
    for path in sorted(glob('config/**/*', recursive=True)):
        if os.path.isfile(path):
            target = os.path.join('share', package_name, os.path.dirname(path))
            grouped.setdefault(target, []).append(path)
    return sorted(grouped.items())


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    # the plant's C kernel is compiled from source on first use (pure Python without it)
    package_data={'puma_force_ros.core': ['plant_kernel.c']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        *_config_data_files(),
    ],
    python_requires='>=3.10',
    install_requires=[
        'setuptools',
        'numpy',
        'scipy',
        'pyyaml',
        'mcap',
        'mcap-ros2-support',
        'tqdm',
        'matplotlib',
    ],
    extras_require={
        'test': ['pytest', 'pytest-timeout', 'hypothesis', 'rosbags', 'pymcap-cli', 'ruff'],
        # On a full ROS 2 install these come from the distribution; from PyPI they are the
        # Kilted wheels.
        'ros': [
            'ros-rclpy',
            'ros-rmw-fastrtps-cpp',
            'ros-sensor-msgs',
            'ros-geometry-msgs',
            'ros-std-msgs',
            'ros-rosgraph-msgs',
            'ros-trajectory-msgs',
            'ros-diagnostic-msgs',
        ],
    },
    zip_safe=True,
    maintainer='puma_force_ros maintainers',
    maintainer_email='maintainers@puma-force-ros.invalid',
    description='Simulated PUMA 560 force control with a neural compensator on ROS 2.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant = puma_force_ros.nodes.plant_node:main',
            'ft_sensor = puma_force_ros.nodes.ft_sensor_node:main',
            'trajectory = puma_force_ros.nodes.trajectory_node:main',
            'controller = puma_force_ros.nodes.controller_node:main',
            'recorder = puma_force_ros.nodes.recorder_node:main',
            'bringup = puma_force_ros.bringup:main',
            'simulate = puma_force_ros.simulate:main',
            'replay = puma_force_ros.replay:main',
            'report = puma_force_ros.report:main',
        ],
    },
)
