"""The package's topic contract (no ROS imports): names, types and field use.

Every per-joint signal travels as a stamped ``sensor_msgs/msg/JointState``
whose ``name`` holds the joint names, so recordings index by name and open in
Foxglove's plot panel.  ``FIELDS`` says which JointState array carries what.

Namespaces: the constants below are the names in the root namespace, the
names a bag stores.  The nodes use them *relative* (:func:`relative`:
``joint_states``, ``blfanbg_sim/disturbance``), so ``-r __ns:=/arm`` moves a
node's topics to ``/arm/joint_states`` and so on, and two arms can share one
ROS domain.  ``GLOBAL`` topics stay absolute, as ROS has them: ``/clock``
(rclpy's time source subscribes ``/clock`` whatever the namespace) and
``/diagnostics`` (the diagnostic_aggregator convention; a status names its
node, namespace included).  The node-private topics are written with the
node's name (``blfanbg_sim/disturbance``, not ``~/disturbance``), so a
recorder in the same namespace can name them without knowing how the node
was renamed.
"""

from __future__ import annotations

import re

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
ROBOT_DESCRIPTION = "/robot_description"            # std_msgs/msg/String, from blfanbg_sim: the arm's URDF, latched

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
    ROBOT_DESCRIPTION: "std_msgs/msg/String",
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

# header.frame_id of the simulator's final /joint_states of a run (timing.duration): the run ends here, so
# the controller's state watchdog goes idle at once (the graph shows a peer leave only ~1 s later).
END_OF_RUN = "blfanbg_sim/end_of_run"

# Topics that keep their absolute name in any namespace (ROS conventions, see above).
GLOBAL = (CLOCK, DIAGNOSTICS)

_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def relative(name: str) -> str:
    """The name a node creates its endpoint with: relative (remappable, namespaced) unless ``GLOBAL``."""
    return name if name in GLOBAL else name.lstrip("/")


def check_namespace(namespace: str, field: str = "namespace") -> str:
    """``namespace`` as ROS writes it: ``/`` for the root, else ``/a/b`` (a leading ``/`` is added);
    a ValueError names the field and the rule otherwise."""
    ns = (namespace or "").strip()
    if ns in ("", "/"):
        return "/"
    tokens = (ns[1:] if ns.startswith("/") else ns).split("/")
    if not all(_TOKEN.match(t) for t in tokens):
        raise ValueError(f"{field}: {namespace!r}, rule: /name[/name...], each name letters, digits and _, not "
                         "starting with a digit, no trailing /")
    return "/" + "/".join(tokens)


def resolve(name: str, namespace: str = "/") -> str:
    """The full name of contract topic ``name`` (a constant above) for nodes in ``namespace``."""
    if name in GLOBAL:
        return name
    ns = check_namespace(namespace)
    return (ns.rstrip("/") + "/" + relative(name)) if ns != "/" else "/" + relative(name)


def unresolve(full_name: str, namespace: str = "/") -> str:
    """The contract name (root namespace) of a full topic name seen in ``namespace``: ``resolve``'s inverse."""
    if full_name in GLOBAL:
        return full_name
    ns = check_namespace(namespace)
    prefix = "" if ns == "/" else ns
    if not full_name.startswith(prefix + "/"):
        raise ValueError(f"topic: {full_name!r} is not in namespace {ns!r}")
    return full_name[len(prefix):]
