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
        ('share/' + package_name + '/launch', sorted(glob('launch/*.launch.py'))),
        ('share/' + package_name + '/urdf', sorted(glob('urdf/*.urdf'))),
    ],
    install_requires=['setuptools'],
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
        ],
    },
)
