# controller_manager for the paper arm (config/ros2_control/paper_2dof.ros2_control.urdf), the ros2_control
# side of blfanbg_controller (docs/ros.md, "Against a ros2_control robot"):
#   joint_state_broadcaster  -> /joint_states (sensor_msgs/JointState, joints by name, stamped by the
#                               controller_manager's clock: wall time on a robot, sim time in Gazebo / MuJoCo)
#   effort_controller        <- /effort_controller/commands (std_msgs/Float64MultiArray, one torque per joint,
#                               in the order of `joints` below; it holds the last command until a new one)
# Run blfanbg_controller beside it with timing.time_source:=stamps (and use_sim_time:=true in a sim).
controller_manager:
  ros__parameters:
    update_rate: 1000  # Hz: the rate of /joint_states and of the effort write
    joint_state_broadcaster:
      type: joint_state_broadcaster/JointStateBroadcaster
    effort_controller:
      type: effort_controllers/JointGroupEffortController

effort_controller:
  ros__parameters:
    joints:
      - joint1
      - joint2
