"""MuJoCo as an independent plant: the same arm compiled from its URDF and integrated by MuJoCo.

The rigid-body dynamics (M, C dq, G) come from MuJoCo's own URDF compiler and
its CRB / RNE algorithms, not from :mod:`blfanbg_ros.core.rigid_body` or eq. 51,
so a closed loop against this plant checks the controller on dynamics that
share no code with the builtin plant.  Our drive (eq. 8), friction (eq. 2) and
saturation (eq. 9) are applied as joint torques, as derived below.

Eq. 8 mapped onto MuJoCo
------------------------
MuJoCo integrates, in joint coordinates (N*m, rad),

    (M(q) + diag(armature)) ddq + c(q, dq) = qfrc_applied + qfrc_passive,

with ``c = C(q, dq) dq + G(q)`` (``qfrc_bias``, RNE with gravity) and
``qfrc_passive = -damping * dq`` plus whatever the ``mjcb_passive`` callback
adds.  Our plant (:mod:`blfanbg_ros.core.plant`, Table 5 off) is eq. 8 in motor
units: row i, with mu_i the gear ratio (q = mu theta), g_i the damping gain
(mu_i for ``joint_side_damping``, 1/mu_i for ``literal``) and tau_s the
saturated motor torque (N*m at the motor shaft),

    mu_i (M ddq)_i + (J_m,i / mu_i) ddq_i + mu_i (C dq)_i + g_i R_m,i dq_i + mu_i G_i
        = tau_s,i - mu_i tau_f,i,       tau_f,i = R_f,i dq_i + F_c,i sgn_vs(dq_i).

Dividing row i by mu_i > 0 (a row scaling: the solution ddq is unchanged) gives

    (M ddq)_i + (J_m,i / mu_i^2) ddq_i + (C dq)_i + G_i
        = tau_s,i / mu_i - (R_f,i + g_i R_m,i / mu_i) dq_i - F_c,i sgn_vs(dq_i),

which is MuJoCo's equation term for term with

* ``dof_armature_i = J_m,i / mu_i^2`` (kg*m^2): MuJoCo adds armature to the
  diagonal of M exactly, which is what J_m/mu does to M_bar after the scaling;
* ``dof_damping_i = R_f,i + g_i R_m,i / mu_i`` (N*m*s/rad): joint friction's
  viscous part plus the motor damping (R_m for joint_side_damping, R_m/mu^2 for
  literal), both linear in dq, which MuJoCo's damper applies as -b dq;
* ``qfrc_passive -= F_c sgn_vs(dq)`` in an ``mjcb_passive`` callback: the
  tanh-smoothed Coulomb term (sign exactly with ``sign_smoothing`` 0);
  MuJoCo's ``frictionloss`` is a constraint with its own regularisation, not
  this term, so it is not used;
* ``qfrc_applied = tau_s / mu`` (N*m, the joint-side torque of the motor
  through the gearbox), tau_s = sat(tau_cmd) of eq. 9 (the core's saturation),
  held over the period as the builtin plant holds it (zero-order hold);
* gravity ``opt.gravity`` = [0, 0, -arm.gravity] in the chain's base frame.

Nothing else of MuJoCo's acts: no contacts or other constraints
(``mjDSBL_CONSTRAINT``; no geoms are compiled), joint limits removed (the
chain's joints become ``continuous``), URDF ``<dynamics>`` damping/friction
dropped (the test checks that ``dof_damping``, ``dof_armature``,
``dof_frictionloss`` and stiffness are only what is set here), no actuators,
and no auto-reset on a diverging state (``mjDSBL_AUTORESET``).

Integration: ``mjINT_RK4`` at timestep dt / ``plant.mujoco_substeps``.  MuJoCo
calls the passive callback and recomputes M, c at every RK4 stage, so with one
substep this is the builtin plant's scheme (classical RK4, ZOH torque) on an
independently computed right-hand side: the two differ by rounding, not by
truncation error.  More substeps make MuJoCo's truncation error smaller by
substeps^4 than ours.  Implicit integrators are not used: they treat damping
implicitly, a different scheme.

What MuJoCo needs that the URDF may not have
--------------------------------------------
* MuJoCo refuses a moving body whose rotational inertia is below mjMINVAL
  (1e-15); the paper arm's links are point masses (zero inertia).  A link with
  mass whose smallest principal moment is below ``INERTIA_FLOOR`` (1e-14
  kg*m^2) gets that much more on each diagonal entry, a change of M of at most
  n * 1e-14 kg*m^2 (relative < 1e-13 on the paper arm, whose smallest M entry
  is 0.5 kg*m^2); ``MujocoArm.floored`` names them (none on UR5 or Panda).
* Movable joints that are not in ``joints`` (Panda's fingers, anything below
  ``arm.tip_link`` or above ``arm.base_link``) become fixed, which is how the
  core loader folds them (locked at q = 0).  Visuals, collisions, transmissions
  and mimic tags are dropped (no mesh is read).

Table 5 effects (modelling errors, load, measurement disturbance) are not
modelled by this backend and are refused in one line; f_ext is then 0.

The compiled :class:`MujocoArm` (MjModel plus index maps) is built once and
not written to after; :class:`MujocoPlantRunner` owns the scratch MjData.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from typing import Dict, List, NamedTuple, Optional, Sequence, Tuple

import numpy as np

from blfanbg_ros.core import plant as P
from blfanbg_ros.core import rigid_body as rb
from blfanbg_ros.core.plant import PlantModel, plant_from_params
from blfanbg_ros.core.schema import ParameterError

INERTIA_FLOOR = 1e-14  # kg*m^2 (10 mjMINVAL), added to a link's inertia whose smallest principal moment is below it
DROPPED_ELEMENTS = ("transmission", "gazebo", "ros2_control", "mujoco")
DROPPED_LINK_CHILDREN = ("visual", "collision")
DROPPED_JOINT_CHILDREN = ("mimic", "dynamics", "limit", "safety_controller", "calibration")
ARM_JOINT_TYPES = ("revolute", "continuous")


def import_mujoco():
    """The mujoco module, or a one-line ParameterError naming plant.backend."""
    try:
        import mujoco
    except ImportError as exc:
        raise ParameterError(f"plant.backend: mujoco, rule: needs the optional mujoco package (pip install "
                             f"blfanbg_ros[mujoco], or mujoco from requirements-dev.txt), which cannot be "
                             f"imported here ({' '.join(str(exc).split())})") from None
    return mujoco


# ---------------------------------------------------------------- the arm as URDF text

def planar_chain_urdf(masses: Sequence[float], lengths: Sequence[float]) -> str:
    """URDF of the n-link planar point-mass arm (``arm.model`` planar_chain).

    The paper arm's convention (:func:`rigid_body.two_link_urdf`): joints about
    +x, links along +y, point mass m_k at the far end of link k; with gravity
    -z the angles are from the horizontal, positive up, as eq. 51 and
    :func:`arm.planar_chain` (which uses -y / +x, the same arm turned).
    """
    if len(masses) != len(lengths) or not masses:
        raise ValueError("arm.link_lengths: one length per link mass, rule: size_of arm.link_masses")
    parts = ['<robot name="planar_chain">', '<link name="base_link"/>']
    parent, offset = "base_link", 0.0
    for k, (m, l) in enumerate(zip(masses, lengths)):
        parts.append(f'<link name="link{k + 1}"><inertial><origin xyz="0 {float(l)!r} 0"/>'
                     f'<mass value="{float(m)!r}"/>'
                     '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>')
        parts.append(f'<joint name="joint{k + 1}" type="continuous"><parent link="{parent}"/>'
                     f'<child link="link{k + 1}"/><origin xyz="0 {offset!r} 0"/><axis xyz="1 0 0"/></joint>')
        parent, offset = f"link{k + 1}", float(l)
    parts.append("</robot>")
    return "\n".join(parts)


def arm_urdf_text(p: Dict) -> Tuple[str, str]:
    """(URDF text, label) of the arm a validated sim block describes."""
    model = p["arm.model"]
    if model == "two_link":
        return rb.two_link_urdf(p["arm.link_masses"], p["arm.link_lengths"]), "two_link (eq. 51, Table 1)"
    if model == "planar_chain":
        return planar_chain_urdf(p["arm.link_masses"], p["arm.link_lengths"]), "planar_chain"
    from blfanbg_ros.core.urdf import resolve_source
    kind, value, _ = resolve_source(p["arm.urdf"])
    if kind == "xml":
        return value, "arm.urdf (XML text)"
    with open(value, encoding="utf-8") as stream:
        return stream.read(), os.path.basename(value)


def _principal_min(inertia: ET.Element) -> float:
    v = {k: float(inertia.get(k, "0")) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    tensor = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]],
                       [v["ixz"], v["iyz"], v["izz"]]])
    return float(np.linalg.eigvalsh(tensor)[0])


def mujoco_urdf(text: str, joints: Sequence[str], label: str = "URDF") -> Tuple[str, List[str]]:
    """The URDF as MuJoCo should see it (see the module docstring), and the links given INERTIA_FLOOR."""
    root = ET.fromstring(text)
    for el in [e for e in root if e.tag in DROPPED_ELEMENTS]:
        root.remove(el)
    floored = []
    for link in root.findall("link"):
        for el in [e for e in link if e.tag in DROPPED_LINK_CHILDREN]:
            link.remove(el)
        inr = link.find("inertial")
        ie = inr.find("inertia") if inr is not None else None
        mass = inr.find("mass") if inr is not None else None
        if ie is not None and mass is not None and float(mass.get("value", "0")) > 0.0 \
                and _principal_min(ie) < INERTIA_FLOOR:
            for k in ("ixx", "iyy", "izz"):
                ie.set(k, repr(float(ie.get(k, "0")) + INERTIA_FLOOR))
            floored.append(link.get("name"))
    wanted, found = set(joints), set()
    for j in root.findall("joint"):
        for el in [e for e in j if e.tag in DROPPED_JOINT_CHILDREN]:
            j.remove(el)
        if j.get("name") in wanted:
            if j.get("type") not in ARM_JOINT_TYPES:
                raise ValueError(f"joints: {j.get('name')!r} is a {j.get('type')} joint in {label}, rule: the "
                                 "chain's joints are revolute or continuous")
            j.set("type", "continuous")  # no limits: the builtin plant has none
            found.add(j.get("name"))
        elif j.get("type") != "fixed":
            j.set("type", "fixed")  # locked at q = 0, as the core loader folds it
    if found != wanted:
        raise ValueError(f"joints: {sorted(wanted - found)} not in {label}, rule: must be joints of arm.urdf")
    ET.SubElement(ET.SubElement(root, "mujoco"), "compiler", discardvisual="true", fusestatic="false",
                  strippath="false", balanceinertia="false", inertiafromgeom="false")
    return ET.tostring(root, encoding="unicode"), floored


# ---------------------------------------------------------------- the compiled model

class MujocoArm(NamedTuple):
    """The compiled MuJoCo model of one arm and drive, not written to after :func:`build_arm`."""
    model: object            # mujoco.MjModel
    qpos: np.ndarray         # (n,) int: qpos address of our joint i
    dof: np.ndarray          # (n,) int: dof (qvel) address of our joint i
    drive: P.Drive           # ours: eq. 9 limits, mu, friction (the Coulomb term of the callback)
    floored: Tuple[str, ...]  # links given INERTIA_FLOOR
    substeps: int


def _base_rotation(mujoco, model, base_link: str) -> np.ndarray:
    """World-from-base rotation at the home pose (the chain's gravity is in the base frame)."""
    if not base_link:
        return np.eye(3)
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, base_link)
    if bid < 0:
        raise ValueError(f"arm.base_link: {base_link!r} is not a body of the MuJoCo model")
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    return data.xmat[bid].reshape(3, 3).copy()


def build_arm(p: Dict, drive: P.Drive, substeps: Optional[int] = None) -> MujocoArm:
    """Compile the arm of sim block p with drive's terms (module docstring); one-line errors name the field."""
    mujoco = import_mujoco()
    substeps = int(p.get("plant.mujoco_substeps", 1) if substeps is None else substeps)
    if substeps < 1:
        raise ParameterError(f"plant.mujoco_substeps: {substeps}, rule: must be >= 1")
    joints = list(p["joints"])
    text, label = arm_urdf_text(p)
    xml, floored = mujoco_urdf(text, joints, label)
    try:
        model = mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        raise ValueError(f"arm.urdf: MuJoCo cannot compile {label}: {' '.join(str(exc).split())}") from None
    if model.nv != len(joints):
        raise ValueError(f"joints: MuJoCo compiled {model.nv} degrees of freedom from {label}, rule: one per joint")
    jid = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name) for name in joints]
    qpos = np.array([model.jnt_qposadr[j] for j in jid], dtype=np.int64)
    dof = np.array([model.jnt_dofadr[j] for j in jid], dtype=np.int64)
    mu = np.asarray(drive.gear_ratio)
    model.dof_armature[:] = 0.0
    model.dof_damping[:] = 0.0
    model.dof_frictionloss[:] = 0.0
    model.jnt_stiffness[:] = 0.0
    model.dof_armature[dof] = np.asarray(drive.rotor_inertia) / mu ** 2                       # kg*m^2
    model.dof_damping[dof] = (np.asarray(drive.viscous)
                              + np.asarray(drive.damping_gain) * np.asarray(drive.motor_damping) / mu)  # N*m*s/rad
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    model.opt.timestep = float(p["dt"]) / substeps                                             # s
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT) | int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
    g_base = np.array([0.0, 0.0, -float(p["arm.gravity"])])                                    # m/s^2
    base = p.get("arm.base_link", "") if p["arm.model"] == "urdf" else ""
    model.opt.gravity[:] = _base_rotation(mujoco, model, base) @ g_base
    return MujocoArm(model, qpos, dof, drive, tuple(floored), substeps)


def coulomb_callback(arm: MujocoArm):
    """mjcb_passive adding -F_c sgn_vs(dq) (eq. 2's Coulomb part, tanh-smoothed) at every RK4 stage."""
    dof, fc, vs = arm.dof, np.asarray(arm.drive.coulomb), float(arm.drive.sign_smoothing)

    def passive(model, data) -> None:
        v = data.qvel[dof]
        data.qfrc_passive[dof] -= fc * (np.tanh(v / vs) if vs > 0.0 else np.sign(v))
    return passive


class _Passive:
    """Install a passive callback for the duration of a with block (MuJoCo's callbacks are global)."""

    def __init__(self, mujoco, callback) -> None:
        self.mujoco, self.callback, self.saved = mujoco, callback, None

    def __enter__(self):
        self.saved = self.mujoco.get_mjcb_passive()
        self.mujoco.set_mjcb_passive(self.callback)
        return self

    def __exit__(self, *exc) -> None:
        self.mujoco.set_mjcb_passive(self.saved)


def forward_acceleration(arm: MujocoArm, data, q, dq, tau_s) -> np.ndarray:
    """MuJoCo's ddq (mj_forward's qacc, rad/s^2) at (q, dq) under the applied motor torque tau_s."""
    mujoco = import_mujoco()
    data.qpos[arm.qpos] = q
    data.qvel[arm.dof] = dq
    data.qfrc_applied[:] = 0.0
    data.qfrc_applied[arm.dof] = np.asarray(tau_s, dtype=np.float64) / np.asarray(arm.drive.gear_ratio)
    with _Passive(mujoco, coulomb_callback(arm)):
        mujoco.mj_forward(arm.model, data)
    return data.qacc[arm.dof].copy()


# ---------------------------------------------------------------- the runner

def refuse_table5(plant: PlantModel) -> None:
    if plant.errors.active:
        raise ParameterError("plant.backend: mujoco does not model Table 5 effects, rule: errors.*_scale, "
                             "load.amplitude and measurement.amplitude must be 0 with plant.backend mujoco")


class MujocoPlantRunner:
    """A drop-in for core.simulation.PlantRunner whose arm MuJoCo integrates.

    ``advance(tau_cmd) -> (tau_s, f_ext)``, ``state`` / ``x`` = [q; dq], ``t = k dt``, ``q``, ``dq``,
    ``k``, ``n``, ``dt``, and ``plant`` (assigning a new PlantModel recompiles, keeping the state).
    """

    def __init__(self, sim_params: Dict, plant: Optional[PlantModel] = None,
                 substeps: Optional[int] = None) -> None:
        self.mujoco = import_mujoco()
        self.params = dict(sim_params)
        self.substeps = substeps
        self.dt = sim_params["dt"]  # s
        self.k = 0
        self.data = None
        plant = plant if plant is not None else plant_from_params(sim_params)
        self.n = int(plant.drive.gear_ratio.shape[0])
        self.plant = plant
        self.state = np.array(list(sim_params["initial.position"]) + list(sim_params["initial.velocity"]),
                              dtype=np.float64)

    @property
    def plant(self) -> PlantModel:
        return self._plant

    @plant.setter
    def plant(self, plant: PlantModel) -> None:
        refuse_table5(plant)
        kept = None if self.data is None else self.state
        self.arm = build_arm(self.params, plant.drive, self.substeps)
        self.data = self.mujoco.MjData(self.arm.model)
        self._passive = _Passive(self.mujoco, coulomb_callback(self.arm))
        self._plant = plant
        if kept is not None:
            self.state = kept

    @property
    def state(self) -> np.ndarray:
        return np.concatenate((self.data.qpos[self.arm.qpos], self.data.qvel[self.arm.dof]))

    @state.setter
    def state(self, value) -> None:
        x = np.asarray(value, dtype=np.float64)
        self.data.qpos[self.arm.qpos] = x[:self.n]
        self.data.qvel[self.arm.dof] = x[self.n:]

    @property
    def x(self) -> List[float]:
        return self.state.tolist()

    @x.setter
    def x(self, value: Sequence[float]) -> None:
        self.state = value

    @property
    def t(self) -> float:
        return self.k * self.dt  # s

    @property
    def q(self) -> List[float]:
        return self.data.qpos[self.arm.qpos].tolist()

    @property
    def dq(self) -> List[float]:
        return self.data.qvel[self.arm.dof].tolist()

    def advance(self, tau_cmd: Sequence[float]):
        """Apply sat(tau_cmd) (eq. 9) over [t, t + dt] with MuJoCo's RK4; return (tau_s, f_ext = 0) as lists."""
        tau_s = P.saturate(self._plant.drive, np.asarray(tau_cmd, dtype=np.float64))  # N*m, motor side
        arm, data, mujoco = self.arm, self.data, self.mujoco
        data.qfrc_applied[arm.dof] = tau_s / np.asarray(arm.drive.gear_ratio)          # N*m, joint side
        with self._passive:
            for _ in range(arm.substeps):
                mujoco.mj_step(arm.model, data)
        self.k += 1
        return tau_s.tolist(), [0.0] * self.n
