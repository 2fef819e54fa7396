"""The package's topic contract (no ROS imports): names, types and field use.

Every per-joint signal travels as a stamped ``sensor_msgs/msg/JointState``
whose ``name`` holds the joint names, so recordings index by name and open in
Foxglove's plot panel.  ``FIELDS`` says which JointState array carries what.
Relative names are resolved under the publishing node (``~/`` in rclpy).
"""

from __future__ import annotations

JOINT_STATES = "/joint_states"                      # sensor_msgs/msg/JointState, from blfanbg_sim
CLOCK = "/clock"                                    # rosgraph_msgs/msg/Clock, from blfanbg_sim
COMMANDS = "/effort_controller/commands"            # std_msgs/msg/Float64MultiArray, from blfanbg_controller
DISTURBANCE = "/blfanbg_sim/disturbance"            # JointState, effort = f_ext (eq. 11's f less -tau_n)
REFERENCE = "/blfanbg_controller/reference"         # JointState
BOUNDS_LOWER = "/blfanbg_controller/bounds/lower"   # JointState
BOUNDS_UPPER = "/blfanbg_controller/bounds/upper"   # JointState
ERROR = "/blfanbg_controller/error"                 # JointState
GAINS = "/blfanbg_controller/gains"                 # JointState
NETWORK = "/blfanbg_controller/network_estimate"    # JointState
TORQUE = "/blfanbg_controller/torque"               # JointState
DIAGNOSTICS = "/diagnostics"                        # diagnostic_msgs/msg/DiagnosticArray

TYPES = {
    JOINT_STATES: "sensor_msgs/msg/JointState",
    CLOCK: "rosgraph_msgs/msg/Clock",
    COMMANDS: "std_msgs/msg/Float64MultiArray",
    DISTURBANCE: "sensor_msgs/msg/JointState",
    REFERENCE: "sensor_msgs/msg/JointState",
    BOUNDS_LOWER: "sensor_msgs/msg/JointState",
    BOUNDS_UPPER: "sensor_msgs/msg/JointState",
    ERROR: "sensor_msgs/msg/JointState",
    GAINS: "sensor_msgs/msg/JointState",
    NETWORK: "sensor_msgs/msg/JointState",
    TORQUE: "sensor_msgs/msg/JointState",
    DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
}

# topic -> {JointState field: meaning}; unlisted fields are empty arrays.
FIELDS = {
    JOINT_STATES: {"position": "q (rad)", "velocity": "dq (rad/s)", "effort": "tau_s applied after saturation (N*m)"},
    DISTURBANCE: {"effort": "f_ext: eq. 11's true f without the -tau_n term (N*m)"},
    REFERENCE: {"position": "q_d (rad)", "velocity": "dq_d (rad/s)", "effort": "ddq_d (rad/s^2)"},
    BOUNDS_LOWER: {"position": "y_min (rad)", "velocity": "dy_min (rad/s)"},
    BOUNDS_UPPER: {"position": "y_max (rad)", "velocity": "dy_max (rad/s)"},
    ERROR: {"position": "e1 = q - q_d (rad)", "velocity": "de1 (rad/s)", "effort": "e2 = dq - x2d (rad/s)"},
    GAINS: {"position": "dk1, surface-1 gain (1/s)", "velocity": "dk2, surface-2 gain (1/s)",
            "effort": "zeta, barrier transform of eq. 27 (1)"},
    NETWORK: {"effort": "f_hat, RBF network estimate of f (N*m)"},
    TORQUE: {"position": "tau, unsaturated command (N*m)", "effort": "tau_s, saturated command sent (N*m)"},
}

# What a run records (blfanbg bringup --record, blfanbg simulate --bag).
RECORDED = (JOINT_STATES, CLOCK, COMMANDS, DISTURBANCE, REFERENCE, BOUNDS_LOWER, BOUNDS_UPPER, ERROR, GAINS,
            NETWORK, TORQUE)
