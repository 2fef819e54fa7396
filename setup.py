from glob import glob

from setuptools import find_packages, setup

package_name = 'blfanbg_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(include=[package_name, package_name + '.*']),
    package_data={package_name + '.core': ['params_schema.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', sorted(glob('config/*.yaml'))),
        ('share/' + package_name + '/config/sweeps', sorted(glob('config/sweeps/*.yaml'))),
        ('share/' + package_name + '/config/ros2_control', sorted(glob('config/ros2_control/*'))),
        ('share/' + package_name + '/config/foxglove', sorted(glob('config/foxglove/*.json'))),
        ('share/' + package_name + '/launch', sorted(glob('launch/*.launch.py'))),
        ('share/' + package_name + '/urdf', sorted(glob('urdf/*.urdf'))),
    ],
    # The PyPI runtime dependencies of requirements.txt, by name: make .venv pins them there (and every
    # transitive package in constraints.txt); a colcon install takes rosdep's (package.xml).  Left out: the
    # ros-jazzy-* wheels and example-robot-data, which a full Jazzy install has as ROS packages from apt,
    # and llvmlite, which numba brings.
    install_requires=['setuptools', 'numpy', 'PyYAML', 'matplotlib', 'mcap', 'zstandard', 'lz4', 'numba',
                      'pyarrow', 'tqdm', 'dask', 'distributed'],
    # plant.backend: mujoco (blfanbg_ros/plants/mujoco_plant.py) is optional: pip install blfanbg_ros[mujoco]
    extras_require={'mujoco': ['mujoco==4.1.0'], 'foxglove': ['foxglove-sdk==0.30.3']},
    python_requires='>=3.11, <3.14',  # the pinned numpy 2.4, matplotlib 3.11 and hypothesis (Makefile)
    zip_safe=True,
    maintainer='blfanbg_ros maintainers',
    maintainer_email='maintainers@blfanbg-ros.invalid',
    description='BLF-ANBG manipulator control for ROS 2 Jazzy',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'blfanbg = blfanbg_ros.cli.main:main',
            'sim_node = blfanbg_ros.ros.sim_node:main',
            'controller_node = blfanbg_ros.ros.controller_node:main',
            'recorder_node = blfanbg_ros.ros.recorder_node:main',
            'replay_node = blfanbg_ros.ros.replay_node:main',
            'foxglove_bridge_node = blfanbg_ros.ros.foxglove_bridge_node:main',
        ],
    },
)
