"""Load a serial revolute chain from a URDF into a :class:`rigid_body.SerialChain`.

Standard library + numpy only (no ROS, no Pinocchio imports).

Sources accepted by :func:`load_chain`:

* a path to a ``.urdf`` file;
* a ``package://pkg/rel/path`` URI: ``pkg`` is looked up as ``<prefix>/share/<pkg>``
  for each prefix in ``AMENT_PREFIX_PATH``, then in example-robot-data's share
  directory (``pkg == "example-robot-data"``, or ``pkg`` one of its
  ``robots/<pkg>`` description packages);
* URDF XML text (a string starting with ``<``);
* a short name from :data:`EXAMPLE_ROBOTS` (URDFs shipped by the
  example-robot-data package, found on disk, never imported).

Chain rules
-----------
* The arm's joints are the revolute and continuous joints on the path from
  ``base_link`` to ``tip_link``.  Fixed joints on the path are folded into the
  joint origins.  A prismatic / floating / planar (or unknown) joint on the
  path, or a ``mimic`` joint on the path, is refused.
* Default ``base_link``: the URDF root link (the unique link that is no joint's
  child).
* Default ``tip_link``: walk down from the base.  At each link look at the
  child joints whose subtree contains a revolute/continuous joint without
  ``mimic`` ("arm branches").  One arm branch: follow it.  Several: refuse
  (ambiguous, pass ``tip_link``).  None (past the last arm joint): keep
  following while the link has exactly one child joint and it is fixed; stop
  at the first link with zero or several children.  Examples: ur5 ->
  ``wrist_3_link`` (it carries both ``ee_link`` and ``tool0``), panda ->
  ``panda_hand`` (tcp + fingers), xarm7 -> ``link_eef``.
* Body i = the child link of chain joint i plus every link attached to it by
  fixed joints (mass, COM, inertia combined with the parallel-axis theorem).
  Links rigidly attached to the base do not move and are ignored.
* Everything below ``tip_link``, and any branch hanging off the last body
  (downstream of the last chain joint, e.g. panda's fingers when
  ``tip_link="panda_hand_tcp"``), is folded into the last body with its joints
  locked at q = 0 (mimic tags there are ignored) -- so a gripper's mass counts.
* A movable (non-fixed) joint branching off the path upstream of the last
  chain joint (including off the base) makes a tree: refused.
* Gravity is ``[0, 0, -gravity]`` in the base_link frame.

All errors are one-line ValueErrors.
"""

import os
import sys
import xml.etree.ElementTree as ET
from typing import List, NamedTuple, Optional, Tuple

import numpy as np

from blfanbg_ros.core import rigid_body as _rb

__all__ = ["EXAMPLE_ROBOTS", "load_chain", "example_robot_data_dir", "resolve_source", "rpy_to_matrix",
           "FrameTree", "frame_tree", "robot_description", "resolve_package_uri"]

# short name -> (path under example-robot-data/robots, default tip_link or None for the rule above)
EXAMPLE_ROBOTS = {
    "ur3": ("ur_description/urdf/ur3_robot.urdf", None),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", None),
    "ur10": ("ur_description/urdf/ur10_robot.urdf", None),
    "ur3_limited": ("ur_description/urdf/ur3_joint_limited_robot.urdf", None),
    "ur5_limited": ("ur_description/urdf/ur5_joint_limited_robot.urdf", None),
    "ur10_limited": ("ur_description/urdf/ur10_joint_limited_robot.urdf", None),
    "panda": ("panda_description/urdf/panda.urdf", None),
    "kinova": ("kinova_description/robots/kinova.urdf", None),
    "xarm7": ("xarm_description/urdf/xarm7.urdf", None),
    # z1 / so-arm: stop before the gripper jaw joint (it is locked and folded in)
    "z1": ("z1_description/urdf/z1.urdf", "gripperStator"),
    "so100": ("so_arm_description/urdf/so100.urdf", "gripper"),
    "so101": ("so_arm_description/urdf/so101.urdf", "gripper_frame_link"),
    "talos_left_arm": ("talos_data/robots/talos_left_arm.urdf", "gripper_left_base_link"),
    "double_pendulum": ("double_pendulum_description/urdf/double_pendulum.urdf", None),
    "double_pendulum_continuous": ("double_pendulum_description/urdf/double_pendulum_continuous.urdf", None),
    "double_pendulum_simple": ("double_pendulum_description/urdf/double_pendulum_simple.urdf", None),
    "asr_twodof": ("asr_twodof_description/urdf/TwoDofs.urdf", None),
    "finger_edu": ("finger_edu_description/robots/finger_edu.urdf", None),
}

_ARM_TYPES = ("revolute", "continuous")
_KNOWN_TYPES = ("revolute", "continuous", "fixed", "prismatic", "floating", "planar")

_ACCEPTED = ("a URDF file path, a package://pkg/path URI, URDF XML text, or an example-robot-data name ("
             + ", ".join(sorted(EXAMPLE_ROBOTS)) + ")")


class UrdfError(ValueError):
    """A URDF, or a choice of its links, that the loader refuses; the message starts with the parameter to change
    (``field``: ``arm.urdf`` unless it is ``arm.base_link``, ``arm.tip_link`` or ``arm.gravity``)."""

    def __init__(self, message: str, field: str = "arm.urdf") -> None:
        super().__init__(f"{field}: {message}")
        self.field = field


def _one_line(s):
    return " ".join(str(s).split())


def example_robot_data_dir():
    """``.../share/example-robot-data`` found on disk, or None."""
    cands = []
    for pre in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if pre:
            cands.append(os.path.join(pre, "share", "example-robot-data"))
    for p in sys.path:
        if p:
            cands.append(os.path.join(p, "cmeel.prefix", "share", "example-robot-data"))
    for pre in (sys.prefix, sys.base_prefix, "/opt/openrobots"):
        cands.append(os.path.join(pre, "share", "example-robot-data"))
    for c in cands:
        if os.path.isdir(os.path.join(c, "robots")):
            return c
    return None


def _resolve_package(pkg):
    for pre in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if pre:
            d = os.path.join(pre, "share", pkg)
            if os.path.isdir(d):
                return d
    erd = example_robot_data_dir()
    if erd is not None:
        if pkg == "example-robot-data":
            return erd
        d = os.path.join(erd, "robots", pkg)
        if os.path.isdir(d):
            return d
    return None


def resolve_source(source):
    """Return (kind, value, default_tip): kind 'xml' (value = text) or 'file' (value = path)."""
    if isinstance(source, os.PathLike):
        source = os.fspath(source)
    if not isinstance(source, str):
        raise UrdfError(f"{source!r} is not a URDF source, rule: {_ACCEPTED}")
    s = source.strip()
    if s.startswith("<"):
        return "xml", s, None
    if s.startswith("package://"):
        rest = s[len("package://"):]
        pkg, _, rel = rest.partition("/")
        if not pkg or not rel:
            raise UrdfError(f"bad package URI {source!r}: expected package://pkg/rel/path")
        d = _resolve_package(pkg)
        if d is None:
            raise UrdfError(f"cannot resolve package {pkg!r} of {source!r}: not in AMENT_PREFIX_PATH "
                            f"(<prefix>/share/{pkg}) nor in example-robot-data")
        path = os.path.join(d, rel)
        if not os.path.isfile(path):
            raise UrdfError(f"URDF {source!r} resolved to {path!r}, which is not a file")
        return "file", path, None
    if os.path.isfile(s):
        return "file", s, None
    if os.sep in s or s.lower().endswith((".urdf", ".xml", ".xacro")):  # meant as a file
        raise UrdfError(f"{source!r}: no such file (a relative path is taken from the current directory, "
                        f"{os.getcwd()}), rule: {_ACCEPTED}")
    if s in EXAMPLE_ROBOTS:
        erd = example_robot_data_dir()
        if erd is None:
            raise UrdfError(f"robot {s!r} needs the example-robot-data package, which was not found "
                            "(AMENT_PREFIX_PATH, site-packages/cmeel.prefix, sys.prefix, /opt/openrobots)")
        rel, tip = EXAMPLE_ROBOTS[s]
        path = os.path.join(erd, "robots", rel)
        if not os.path.isfile(path):
            raise UrdfError(f"robot {s!r}: {path!r} is missing from example-robot-data")
        return "file", path, tip
    raise UrdfError(f"{source!r} is not a URDF source, rule: {_ACCEPTED}")


# ---------------------------------------------------------------------------
# small geometry helpers


def rpy_to_matrix(rpy):
    """URDF fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr = np.cos(r), np.sin(r)
    cp, sp = np.cos(p), np.sin(p)
    cy, sy = np.cos(y), np.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def _floats(text, n, what):
    try:
        vals = [float(x) for x in text.split()]
    except ValueError:
        vals = []
    if len(vals) != n or not all(np.isfinite(vals)):
        raise UrdfError(f"{what}: expected {n} finite numbers, got {text!r}")
    return np.array(vals)


def _origin(elem, what):
    """(R, p) of an <origin> child of elem (identity if absent)."""
    o = elem.find("origin") if elem is not None else None
    if o is None:
        return np.eye(3), np.zeros(3)
    p = _floats(o.get("xyz", "0 0 0"), 3, f"{what} origin xyz")
    rpy = _floats(o.get("rpy", "0 0 0"), 3, f"{what} origin rpy")
    return rpy_to_matrix(rpy), p


def _compose(A, B):
    return A[0] @ B[0], A[0] @ B[1] + A[1]


class _Link:
    __slots__ = ("name", "mass", "com", "inertia")

    def __init__(self, el):
        self.name = el.get("name")
        self.mass = 0.0
        self.com = np.zeros(3)
        self.inertia = np.zeros((3, 3))
        inr = el.find("inertial")
        if inr is not None:
            what = f"link {self.name!r} inertial"
            R, p = _origin(inr, what)
            m = inr.find("mass")
            if m is not None:
                try:
                    self.mass = float(m.get("value", "0"))
                except ValueError:
                    raise UrdfError(f"{what}: bad mass {m.get('value')!r}") from None
                if not (np.isfinite(self.mass) and self.mass >= 0.0):
                    raise UrdfError(f"{what}: mass must be finite and >= 0, got {self.mass!r}")
            I = np.zeros((3, 3))
            ie = inr.find("inertia")
            if ie is not None:
                vals = {}
                for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
                    try:
                        vals[k] = float(ie.get(k, "0"))
                    except ValueError:
                        raise UrdfError(f"{what}: bad {k} {ie.get(k)!r}") from None
                I = np.array([[vals["ixx"], vals["ixy"], vals["ixz"]],
                              [vals["ixy"], vals["iyy"], vals["iyz"]],
                              [vals["ixz"], vals["iyz"], vals["izz"]]])
                if not np.all(np.isfinite(I)):
                    raise UrdfError(f"{what}: non-finite inertia")
            self.com = p
            self.inertia = R @ I @ R.T


class _Joint:
    __slots__ = ("name", "type", "parent", "child", "R", "p", "axis", "mimic")

    def __init__(self, el):
        self.name = el.get("name")
        self.type = el.get("type")
        what = f"joint {self.name!r}"
        if self.name is None:
            raise UrdfError("URDF has a <joint> without a name")
        if self.type not in _KNOWN_TYPES:
            raise UrdfError(f"{what} has unknown type {self.type!r}")
        par, chi = el.find("parent"), el.find("child")
        if par is None or chi is None or par.get("link") is None or chi.get("link") is None:
            raise UrdfError(f"{what} lacks <parent link=...> or <child link=...>")
        self.parent = par.get("link")
        self.child = chi.get("link")
        self.R, self.p = _origin(el, what)
        a = el.find("axis")
        axis = np.array([1.0, 0.0, 0.0]) if a is None else _floats(a.get("xyz", "1 0 0"), 3, f"{what} axis")
        self.axis = axis
        self.mimic = el.find("mimic") is not None


def _parse(kind, value, label):
    try:
        root = ET.fromstring(value) if kind == "xml" else ET.parse(value).getroot()
    except ET.ParseError as e:
        raise UrdfError(_one_line(f"cannot parse URDF {label}: {e}")) from None
    except OSError as e:
        raise UrdfError(_one_line(f"cannot read URDF {label}: {e}")) from None
    if root.tag != "robot":
        raise UrdfError(f"URDF {label}: root element is <{root.tag}>, expected <robot>")
    links = {}
    for el in root.findall("link"):
        name = el.get("name")
        if name is None:
            raise UrdfError(f"URDF {label}: a <link> has no name")
        if name in links:
            raise UrdfError(f"URDF {label}: duplicate link {name!r}")
        links[name] = _Link(el)
    joints = {}
    parent_joint = {}
    children = {name: [] for name in links}
    for el in root.findall("joint"):
        j = _Joint(el)
        if j.name in joints:
            raise UrdfError(f"URDF {label}: duplicate joint {j.name!r}")
        for ln in (j.parent, j.child):
            if ln not in links:
                raise UrdfError(f"joint {j.name!r} refers to unknown link {ln!r}")
        if j.child in parent_joint:
            raise UrdfError(f"link {j.child!r} is the child of two joints "
                            f"({parent_joint[j.child].name!r}, {j.name!r})")
        joints[j.name] = j
        parent_joint[j.child] = j
        children[j.parent].append(j)
    if not links:
        raise UrdfError(f"URDF {label} has no links")
    roots = [n for n in links if n not in parent_joint]
    if len(roots) != 1:
        raise UrdfError(f"URDF {label} must have exactly one root link, found {roots!r}")
    return links, joints, parent_joint, children, roots[0]


def _default_tip(base, children):
    # does the subtree under joint j contain an (unmimicked) arm joint?
    memo = {}

    def has_arm(j):
        if j.name in memo:
            return memo[j.name]
        stack, found = [j], False
        while stack and not found:
            k = stack.pop()
            if k.type in _ARM_TYPES and not k.mimic:
                found = True
            stack.extend(children[k.child])
        memo[j.name] = found
        return found

    link = base
    while True:
        kids = children[link]
        arm = [j for j in kids if has_arm(j)]
        if len(arm) > 1:
            raise UrdfError(f"cannot choose a default tip link: link {link!r} has several branches with "
                            f"revolute joints ({', '.join(repr(j.name) for j in arm)}), rule: name the arm's last "
                            "link", "arm.tip_link")
        if len(arm) == 1:
            link = arm[0].child
        elif len(kids) == 1 and kids[0].type == "fixed":
            link = kids[0].child
        else:
            return link


class _Body:
    """Accumulates point-free rigid pieces (m, c, Ic) in one frame."""

    def __init__(self):
        self.parts = []

    def add(self, link, T):
        if link.mass > 0.0 or np.any(link.inertia):
            R, p = T
            self.parts.append((link.mass, R @ link.com + p, R @ link.inertia @ R.T))

    def total(self):
        m = sum(pt[0] for pt in self.parts)
        if m > 0.0:
            c = sum(pt[0] * pt[1] for pt in self.parts) / m
        else:
            c = np.zeros(3)
        I = np.zeros((3, 3))
        for mk, ck, Ik in self.parts:
            d = ck - c
            I += Ik + mk * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
        return m, c, 0.5 * (I + I.T)


def load_chain(source, base_link=None, tip_link=None, gravity=9.81):
    """Load a serial revolute chain.  Returns ``(SerialChain, joint_names)``.

    See the module docstring for accepted sources and the chain rules.
    """
    kind, value, robot_tip = resolve_source(source)
    label = repr(value) if kind == "file" else "from XML text"
    links, joints, parent_joint, children, root = _parse(kind, value, label)
    try:
        g = float(gravity)
    except (TypeError, ValueError):
        raise UrdfError(f"{gravity!r}, rule: a number (m/s², along -z of the base)", "arm.gravity") from None

    base = root if base_link is None else base_link
    if base not in links:
        raise UrdfError(f"{base!r} is not a link of URDF {label}, rule: a link of the URDF (empty: its root)",
                        "arm.base_link")
    if tip_link is None:
        tip_link = robot_tip
    tip = _default_tip(base, children) if tip_link is None else tip_link
    if tip not in links:
        raise UrdfError(f"{tip!r} is not a link of URDF {label}, rule: a link of the URDF below arm.base_link",
                        "arm.tip_link")

    # path base -> tip (list of joints)
    path = []
    link = tip
    while link != base:
        j = parent_joint.get(link)
        if j is None:
            raise UrdfError(f"{tip!r} is not below arm.base_link {base!r}, rule: a link below arm.base_link",
                            "arm.tip_link")
        path.append(j)
        link = j.parent
    path.reverse()

    for j in path:
        if j.type in _ARM_TYPES:
            if j.mimic:
                raise UrdfError(f"joint {j.name!r} on the chain {base!r} -> {tip!r} has a mimic tag; "
                                "mimic joints are only allowed beyond the tip")
        elif j.type != "fixed":
            raise UrdfError(f"joint {j.name!r} on the chain {base!r} -> {tip!r} is {j.type}, rule: only revolute, "
                            "continuous and fixed joints on the chain (an arm.tip_link above it leaves it out)")
    chain = [j for j in path if j.type in _ARM_TYPES]
    n = len(chain)
    if n == 0:
        raise UrdfError(f"no revolute or continuous joint on the chain {base!r} -> {tip!r}")
    last_chain = chain[-1].name
    for j in chain:
        nrm = float(np.linalg.norm(j.axis))
        if not nrm > 1e-12:
            raise UrdfError(f"joint {j.name!r} has a zero axis")

    path_joint_names = {j.name for j in path}
    bodies = [_Body() for _ in range(n)]

    def fold(start_joint, T_parent, body, locked_ok, at_link):
        """Fold the subtree under start_joint (attached to a link at pose T_parent in the body frame)."""
        stack = [(start_joint, T_parent)]
        while stack:
            j, Tp = stack.pop()
            if j.type != "fixed" and not locked_ok:
                where = "the base" if body < 0 else f"body {body} (joint {chain[body].name!r})"
                raise UrdfError(f"joint {j.name!r} ({j.type}) branches off the chain at link {at_link!r} on "
                                f"{where}, upstream of the last chain joint {last_chain!r}: trees are not "
                                "supported (only fixed joints may branch off there)")
            T = _compose(Tp, (j.R, j.p))  # locked at q = 0: joint transform = origin
            if body >= 0:
                bodies[body].add(links[j.child], T)
            for k in children[j.child]:
                stack.append((k, T))

    origin_R = np.zeros((n, 3, 3))
    origin_p = np.zeros((n, 3))
    axis = np.zeros((n, 3))
    body = -1
    T = (np.eye(3), np.zeros(3))  # current link's pose in the current body frame
    link = base
    k_path = 0
    while True:
        if body >= 0:
            bodies[body].add(links[link], T)
        locked_ok = body == n - 1
        for j in children[link]:
            if j.name not in path_joint_names:
                fold(j, T, body, locked_ok, link)
        if link == tip:
            break
        j = path[k_path]
        k_path += 1
        if j.type == "fixed":
            T = _compose(T, (j.R, j.p))
        else:
            body += 1
            Tj = _compose(T, (j.R, j.p))
            origin_R[body], origin_p[body] = Tj
            axis[body] = j.axis / np.linalg.norm(j.axis)
            T = (np.eye(3), np.zeros(3))
        link = j.child

    mass = np.zeros(n)
    com = np.zeros((n, 3))
    inertia = np.zeros((n, 3, 3))
    for i, b in enumerate(bodies):
        mass[i], com[i], inertia[i] = b.total()
    model = _rb.serial_chain(origin_R, origin_p, axis, mass, com, inertia,
                             gravity=(0.0, 0.0, -g), tip_R=T[0], tip_p=T[1])
    return model, [j.name for j in chain]


# ---------------------------------------------------------------------------
# the arm as a viewer draws it: robot_description and the frame tree


class FrameTree(NamedTuple):
    """The URDF's link frames as a tree a viewer can pose (see :func:`frame_tree`)."""

    base: str                  # the chain's base link: the frame link_poses are expressed in
    chain: object              # rigid_body.SerialChain of the revolute chain base -> tip (load_chain)
    joints: List[str]          # the chain's joint names, in chain order
    moving: List[str]          # child link of each chain joint: its frame in base is link_poses(chain, q)[i]
    parents: List[str]         # parent link of each chain joint (its URDF parent)
    leads: List[np.ndarray]    # (4, 4) pose of parents[i] in the frame of chain joint i-1's child (base for i = 0)
    fixed: List[Tuple[str, str, np.ndarray, np.ndarray]]  # (parent, child, R, p) of every other joint, at q = 0


def _homogeneous(R, p):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def frame_tree(source, base_link=None, tip_link=None) -> FrameTree:
    """Every link frame of a URDF, for drawing it, each in its URDF parent link (as robot_state_publisher has it).

    The chain's child links move: their poses in ``base`` are ``rigid_body.link_poses(chain, q)[i]``
    (the sim's own kinematics, no second FK here); ``leads`` place each chain joint's parent link on the
    previous moving frame (the fixed joints between them).  Every other joint of the URDF (fixed joints,
    joints above ``base``, and movable joints off the chain, which the plant locks at q = 0) is its origin
    alone.  Each link has one parent joint, so no frame gets two parents.
    """
    chain, names = load_chain(source, base_link, tip_link)
    kind, value, _ = resolve_source(source)
    links, joints, parent_joint, children, root = _parse(kind, value, "from XML text" if kind == "xml" else repr(value))
    base = root if base_link is None else base_link
    path, link = [], joints[names[-1]].child
    while link != base:
        path.append(parent_joint[link])
        link = parent_joint[link].parent
    on_chain = set(names)
    parents, leads, T = [], [], np.eye(4)  # T: the current link in the last moving frame
    for j in reversed(path):
        if j.name in on_chain:
            parents.append(j.parent)
            leads.append(T)
            T = np.eye(4)
        else:
            T = T @ _homogeneous(j.R, j.p)
    moving = [joints[n].child for n in names]
    fixed = [(j.parent, j.child, j.R, j.p) for j in joints.values() if j.name not in on_chain]
    return FrameTree(base, chain, list(names), moving, parents, leads, fixed)


def robot_description(p) -> Optional[str]:
    """The URDF text of a validated parameter block's arm (what the sim publishes on robot_description).

    ``two_link``: the paper arm as ``rigid_body.two_link_urdf`` writes it from ``arm.link_masses`` and
    ``arm.link_lengths`` (with Table 1's values, byte for byte the shipped ``urdf/paper_2dof.urdf``);
    ``urdf``: the text of ``arm.urdf`` as resolved (file, package:// URI, example-robot-data name, or XML);
    ``planar_chain``: None (it has no URDF).
    """
    model = p["arm.model"]
    if model == "two_link":
        return _rb.two_link_urdf(p["arm.link_masses"], p["arm.link_lengths"])
    if model == "urdf":
        kind, value, _ = resolve_source(p["arm.urdf"])
        if kind == "xml":
            return value
        with open(value, "r", encoding="utf-8") as stream:
            return stream.read()
    return None


def resolve_package_uri(uri: str) -> Optional[str]:
    """The file a ``package://pkg/rel/path`` URI names (AMENT_PREFIX_PATH, then example-robot-data), or None:
    a URDF's meshes, for a viewer that asks for them."""
    if not uri.startswith("package://"):
        return None
    pkg, _, rel = uri[len("package://"):].partition("/")
    d = _resolve_package(pkg) if pkg and rel else None
    path = os.path.join(d, rel) if d is not None else None
    return path if path is not None and os.path.isfile(path) else None
