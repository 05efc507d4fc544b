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


def _scripts() -> list[str]:
    """The script names: one wrapper per script in ros2_run/ (nodes and tools, see
    puma_force_ros/cli.py, which test/test_install.py checks against)."""
    return sorted(os.listdir(os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                          'ros2_run')))


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    # the message definitions the package ships (tf2_msgs has no wheel), and the plant's C
    # kernel, compiled from source on first use (pure Python without a compiler)
    package_data={package_name: ['io/interfaces/*/msg/*', 'core/plant_kernel.c']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # `ros2 run puma_force_ros <name>` (plant, controller, bringup ...): wrappers in
        # lib/<package>, where ros2 run looks, under every install kind (pip or colcon).
        ('lib/' + package_name, [f'ros2_run/{name}' for name in _scripts()]),
        *_config_data_files(),
    ],
    python_requires='>=3.10',
    # What the package imports at run time (test/test_packaging.py checks both directions).
    install_requires=[
        'numpy',
        'pyyaml',
        'mcap',
        # Decodes logs from their message definitions, so report needs no rclpy.
        'mcap-ros2-support',
        'tqdm',
        'matplotlib',
    ],
    extras_require={
        # scipy and rosbags are imported by the tests (an independent integrator and an
        # independent MCAP reader); rosbags is also the 'rosbag2' extra.
        'test': ['pytest', 'pytest-timeout', 'pytest-rerunfailures', 'hypothesis', 'scipy',
                 'rosbags', 'pymcap-cli',
                 'ruff', 'mypy',
                 'urdf-parser-py', 'dask', 'distributed', 'pillow'],
        # Reading rosbag2 directories (report, replay), needed for non-MCAP storage (sqlite3).
        'rosbag2': ['rosbags'],
        # python -m puma_force_ros.sweep --scheduler ADDRESS (a Dask cluster)
        'sweep': ['dask', 'distributed'],
        # Optional: coloured node prefixes in the launcher's output (plain text without it).
        'colour': ['rich'],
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
            'ros-visualization-msgs',
        ],
    },
    zip_safe=True,
    maintainer='puma_force_ros maintainers',
    maintainer_email='maintainers@puma-force-ros.invalid',
    description='Simulated PUMA 560 force control with a neural compensator on ROS 2.',
    license='Apache-2.0',
    entry_points={
        # On PATH: puma-<name> (puma-simulate, puma-plant ...), never a generic name.
        'console_scripts': [
            f"puma-{name.replace('_', '-')} = puma_force_ros.cli:{name}" for name in _scripts()
        ],
    },
)
