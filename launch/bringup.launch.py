"""Simulator and controller as two processes, one params file: the ``ros2 launch`` twin of ``blfanbg bringup``.

    ros2 launch blfanbg_ros bringup.launch.py
    ros2 launch blfanbg_ros bringup.launch.py params_file:=/path/to/my.yaml mode:=realtime duration:=5.0
    ros2 launch blfanbg_ros bringup.launch.py duration:=2.0 record:=/tmp/run1   # also a rosbag2 (MCAP) bag
    ros2 launch blfanbg_ros bringup.launch.py namespace:=/arm1    # topics under /arm1 (a second arm beside it)
    ros2 launch blfanbg_ros bringup.launch.py mode:=realtime foxglove_port:=8765   # + live Foxglove view

The launch ends when the simulator exits (``duration`` > 0), as ``blfanbg bringup`` does; it does not
print the metrics table: run ``blfanbg report DIR`` on a recorded bag for that.  ``duration`` is handed to
the simulator as a double whatever its spelling (``duration:=2`` and ``duration:=2.0`` both work).

Needs ``launch`` and ``launch_ros`` (a full Jazzy install); ``blfanbg bringup`` does the same without them.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, Shutdown
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    params_file = LaunchConfiguration('params_file')
    mode = LaunchConfiguration('mode')
    duration = LaunchConfiguration('duration')
    record = LaunchConfiguration('record')
    # launch_ros reads a substituted value as YAML, so duration:=2 would arrive as the integer 2, which the
    # double parameter timing.duration refuses; float() makes it a double whatever the user typed
    duration_s = PythonExpression(['float(', duration, ')'])
    namespace = LaunchConfiguration('namespace')
    recording = PythonExpression(["'", record, "' != ''"])
    foxglove_port = LaunchConfiguration('foxglove_port')
    viewing = PythonExpression(["'", foxglove_port, "' != ''"])
    # with a recorder, every recorded topic must be matched before the first message (as bringup --record)
    listeners = PythonExpression(["1 if '", record, "' else 0"])
    return LaunchDescription([
        DeclareLaunchArgument(
            'params_file',
            default_value=PathJoinSubstitution([FindPackageShare('blfanbg_ros'), 'config', 'step.yaml']),
            description='ROS 2 params file with blfanbg_sim and blfanbg_controller blocks (docs/parameters.md)'),
        DeclareLaunchArgument('mode', default_value='lockstep', choices=['lockstep', 'realtime'],
                              description='timing.mode of the simulator'),
        DeclareLaunchArgument('duration', default_value='0.0',
                              description='timing.duration of the simulator in s (0.0 runs until stopped)'),
        DeclareLaunchArgument('record', default_value='',
                              description='if set, a bag directory the recorder writes (rosbag2 layout, MCAP)'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of every node, e.g. /arm1: topics under it (/clock and '
                                          '/diagnostics stay global); empty = the root'),
        DeclareLaunchArgument('foxglove_port', default_value='',
                              description='if set, also serve the live Foxglove view on this port '
                                          '(foxglove_bridge_node; needs foxglove-sdk; README: Live view)'),
        Node(
            package='blfanbg_ros', executable='foxglove_bridge_node', name='blfanbg_foxglove', output='screen',
            namespace=namespace,
            parameters=[{'port': PythonExpression(['int(', foxglove_port, ')'])}],
            condition=IfCondition(viewing)),
        Node(
            package='blfanbg_ros', executable='recorder_node', name='blfanbg_recorder', output='screen',
            namespace=namespace,
            parameters=[{'output': record, 'params_file': params_file}],
            condition=IfCondition(recording)),
        Node(
            package='blfanbg_ros', executable='controller_node', name='blfanbg_controller', output='screen',
            namespace=namespace,
            # our simulator publishes /clock; use_sim_time is false unless set (the ROS convention)
            parameters=[params_file, {'timing.listeners': listeners, 'use_sim_time': True, 'timing.mode': mode}]),
        Node(
            package='blfanbg_ros', executable='sim_node', name='blfanbg_sim', output='screen',
            namespace=namespace,
            parameters=[params_file, {'timing.mode': mode, 'timing.duration': duration_s,
                                      'timing.listeners': listeners}],
            on_exit=Shutdown(reason='the simulator finished')),
    ])
