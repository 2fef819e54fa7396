# The one parameter schema of blfanbg_ros.
#
# Layout follows generate_parameter_library (ros2_controllers): each entry has a
# type, a default_value, a description and validation rules.  Two extra keys:
#   nodes:     which node blocks of a params file carry it (sim, controller)
#   unit:      SI unit, shown in the docs and descriptors
#   read_only: may not change after start-up (ParameterDescriptor.read_only)
#
# Per-joint arrays must have one element per entry of `joints`
# (`size_of_joints<>`).  Cross-field rules (delta > xi, torque.min < torque.max,
# y_min < y_max for all t, ...) live in schema.py, CROSS_RULES, and are listed in
# the generated docs too.  docs/parameters.md is generated from this file
# (`blfanbg docs`); a test checks that it is current.
#
# Paper defaults: Table 1 (plant), Table 2 (controller), Section 5 (bounds and
# references).  Values the paper does not give are marked "(ours)".

joints:
  type: string_array
  default_value: ["joint1", "joint2"]
  description: "Joint names. Order of every per-joint array and of /effort_controller/commands."
  nodes: [sim, controller]
  read_only: true
  validation:
    not_empty<>: []
    unique<>: []

dt:
  type: double
  default_value: 0.0001
  unit: s
  description: "Control and integration period (paper: sampling period 1e-4 s). The plant uses RK4 with zero-order-hold torque over one period."
  nodes: [sim, controller]
  read_only: true
  validation:
    gt<>: [0.0]
    lt_eq<>: [0.1]

arm.model:
  type: string
  default_value: "two_link"
  description: "Serial chain: two_link is the paper's eq. 51 closed form; planar_chain is an n-link planar arm with point masses at the link tips (equal to two_link for n = 2); urdf is the revolute chain of arm.urdf from arm.base_link to arm.tip_link (M by CRBA, C dq + G by RNEA)."
  nodes: [sim, controller]
  read_only: true
  validation:
    one_of<>: [["two_link", "planar_chain", "urdf"]]

arm.urdf:
  type: string
  default_value: ""
  description: "With arm.model urdf: a URDF file path (a relative one is taken from the current directory of the node or command, not from the params file's), a package://pkg/path URI (resolved through AMENT_PREFIX_PATH, then example-robot-data), URDF XML text, or the name of an example-robot-data robot (the list below the tables). Its revolute chain's joint names must equal joints."
  nodes: [sim, controller]
  read_only: true

arm.base_link:
  type: string
  default_value: ""
  description: "With arm.model urdf: the chain's first link (empty: the URDF's root link)."
  nodes: [sim, controller]
  read_only: true

arm.tip_link:
  type: string
  default_value: ""
  description: "With arm.model urdf: the chain's last link (empty: the end of the unique chain of movable joints). Everything below it is folded into the last body with its joints at 0."
  nodes: [sim, controller]
  read_only: true

arm.link_masses:
  type: double_array
  default_value: [0.5, 0.5]
  unit: kg
  description: "Point mass at the tip of each link (Table 1: m1, m2); one per joint, unused with arm.model urdf."
  nodes: [sim, controller]
  read_only: true
  validation:
    element_gt<>: [0.0]

arm.link_lengths:
  type: double_array
  default_value: [1.0, 1.0]
  unit: m
  description: "Length of each link (Table 1: l1, l2); one per joint, unused with arm.model urdf."
  nodes: [sim, controller]
  read_only: true
  validation:
    element_gt<>: [0.0]

arm.gravity:
  type: double
  default_value: 9.81
  unit: m/s^2
  description: "Gravitational acceleration, acting in the arm's plane (ours: the paper does not give g)."
  nodes: [sim, controller]
  read_only: true
  validation:
    gt_eq<>: [0.0]

drive.gear_ratio:
  type: double_array
  default_value: [0.01, 0.01]
  unit: "1"
  description: "Reduction ratio mu of Property 1, q = mu * theta (Table 1 prints it as eta = diag{0.01, 0.01})."
  nodes: [sim, controller]
  read_only: true
  validation:
    size_of_joints<>: []
    element_gt<>: [0.0]

drive.rotor_inertia:
  type: double_array
  default_value: [0.0025, 0.0025]
  unit: kg*m^2
  description: "PMSM rotor inertia J_m (Table 1). Enters M_bar = mu*M + J_m/mu (eq. 8)."
  nodes: [sim, controller]
  read_only: true
  validation:
    size_of_joints<>: []
    element_gt_eq<>: [0.0]

drive.motor_damping:
  type: double_array
  default_value: [6.0, 6.0]
  unit: N*m*s/rad
  description: "PMSM viscous friction R_m (Table 1). How it enters C_bar depends on drive.reading."
  nodes: [sim, controller]
  read_only: true
  validation:
    size_of_joints<>: []
    element_gt_eq<>: [0.0]

drive.reading:
  type: string
  default_value: "rm_joint_side"
  description: "How Table 1's R_m enters C_bar of eq. 8 (README, Paper notes 2). rm_joint_side (default): R_m is the joint-side damping itself, C_bar = mu*C + R_m (6 N*m*s/rad); chosen as the feasible reading closest to the paper's own simulation (blfanbg paper, Sensitivity). joint_side_damping: R_m is the motor damping reflected to the joint, C_bar = mu*C + mu*R_m (0.06 N*m*s/rad). literal: C_bar = mu*C + R_m/mu as printed in eq. 8 (600 N*m*s/rad; the arm cannot move under +-20 N*m)."
  nodes: [sim, controller]
  read_only: true
  validation:
    one_of<>: [["rm_joint_side", "joint_side_damping", "literal"]]

friction.viscous:
  type: double_array
  default_value: [5.0, 5.0]
  unit: N*m*s/rad
  description: "Joint viscous friction R_f of eq. 2 (Table 1)."
  nodes: [sim, controller]
  read_only: true
  validation:
    size_of_joints<>: []
    element_gt_eq<>: [0.0]

friction.coulomb:
  type: double_array
  default_value: [3.0, 3.0]
  unit: N*m
  description: "Joint Coulomb friction F_c of eq. 2 (Table 1)."
  nodes: [sim, controller]
  read_only: true
  validation:
    size_of_joints<>: []
    element_gt_eq<>: [0.0]

friction.sign_smoothing:
  type: double
  default_value: 0.001
  unit: rad/s
  description: "sgn(dq) of eq. 2 is replaced by tanh(dq / v_s) with this v_s (ours); 0 gives the exact sign."
  nodes: [sim, controller]
  read_only: true
  validation:
    gt_eq<>: [0.0]

torque.min:
  type: double_array
  default_value: [-20.0, -20.0]
  unit: N*m
  description: "Lower electromagnetic torque limit tau_min of eq. 9 (Section 5: -20 N*m), at the motor: the joint gets about tau / drive.gear_ratio."
  nodes: [sim, controller]
  validation:
    size_of_joints<>: []

torque.max:
  type: double_array
  default_value: [20.0, 20.0]
  unit: N*m
  description: "Upper electromagnetic torque limit tau_max of eq. 9 (Section 5: +20 N*m), at the motor: the joint gets about tau / drive.gear_ratio."
  nodes: [sim, controller]
  validation:
    size_of_joints<>: []

plant.backend:
  type: string
  default_value: "builtin"
  description: "Who integrates the arm. builtin: this package's eq. 8 with RK4 (blfanbg_ros/core/plant.py). mujoco: the same arm's URDF compiled and integrated by MuJoCo (RK4), with the drive (J_m/mu^2 as dof_armature, damping), eq. 2 friction and the eq. 9 saturated torque applied as joint torques; an independent check of our dynamics. Needs the optional mujoco package (the blfanbg_ros[mujoco] extra); without it this value is refused. Table 5 effects are refused with mujoco (blfanbg_ros/plants/mujoco_plant.py)."
  nodes: [sim]
  read_only: true
  validation:
    one_of<>: [["builtin", "mujoco"]]

plant.substeps:
  type: integer
  default_value: 1
  description: "With plant.backend builtin: RK4 steps per period, each of dt / substeps, the torque held over the whole period (zero-order hold). 1 (default) is one RK4 step of dt. A URDF arm's smoothed Coulomb friction is a stiff mode (friction.coulomb / friction.sign_smoothing over the inertia, ~2.7e4 1/s): RK4 needs h * lambda < 2.785, so at dt = 1e-3 s it needs substeps; core/plant.py substeps_for gives the rule's count (docs/rate_study.md)."
  nodes: [sim]
  read_only: true
  validation:
    gt_eq<>: [1]

plant.mujoco_substeps:
  type: integer
  default_value: 1
  description: "With plant.backend mujoco: MuJoCo steps per period, timestep = dt / substeps, RK4 each, the torque held over the period. 1 (default) is the builtin plant's own scheme, so the two agree to rounding; more substeps cut MuJoCo's truncation error by substeps^4."
  nodes: [sim]
  read_only: true
  validation:
    gt_eq<>: [1]

initial.position:
  type: double_array
  default_value: [0.0, 0.0]
  unit: rad
  description: "q(0) (Section 5: 0)."
  nodes: [sim]
  read_only: true
  validation:
    size_of_joints<>: []

initial.velocity:
  type: double_array
  default_value: [0.0, 0.0]
  unit: rad/s
  description: "dq(0)."
  nodes: [sim]
  read_only: true
  validation:
    size_of_joints<>: []

errors.inertia_scale:
  type: double
  default_value: 0.0
  unit: "1"
  description: "Delta_M = s * M(q) (Table 5: 0.15)."
  nodes: [sim]
  validation:
    gt<>: [-1.0]

errors.coriolis_scale:
  type: double
  default_value: 0.0
  unit: "1"
  description: "Delta_C = s * C(q, dq) (Table 5: 0.25)."
  nodes: [sim]
  validation:
    bounds<>: [-10.0, 10.0]

errors.gravity_scale:
  type: double
  default_value: 0.0
  unit: "1"
  description: "Delta_G = s * G(q) (Table 5 prints 0.2 M(q); see errors.gravity_reading)."
  nodes: [sim]
  validation:
    bounds<>: [-10.0, 10.0]

errors.gravity_reading:
  type: string
  default_value: "gravity"
  description: "gravity (default): Delta_G = s * G(q). literal_inertia: Table 5's printed s * M(q), read as the vector s * M(q) * [1..1] (a matrix cannot be a gravity vector)."
  nodes: [sim]
  validation:
    one_of<>: [["gravity", "literal_inertia"]]

errors.rotor_inertia_scale:
  type: double
  default_value: 0.0
  unit: "1"
  description: "Delta_J_m = s * J_m (Table 5: 0.1)."
  nodes: [sim]
  validation:
    gt<>: [-1.0]

load.amplitude:
  type: double_array
  default_value: [0.0, 0.0]
  unit: N*m
  description: "Unknown load tau_L = A sin(w t + phi) at the joint (Table 5: 10 sin(0.5 t + pi/2)). Enters eq. 8 as mu * tau_L."
  nodes: [sim]
  validation:
    size_of_joints<>: []

load.frequency:
  type: double_array
  default_value: [0.5, 0.5]
  unit: rad/s
  description: "w of the load torque."
  nodes: [sim]
  validation:
    size_of_joints<>: []

load.phase:
  type: double_array
  default_value: [1.5707963267948966, 1.5707963267948966]
  unit: rad
  description: "phi of the load torque."
  nodes: [sim]
  validation:
    size_of_joints<>: []

measurement.amplitude:
  type: double_array
  default_value: [0.0, 0.0]
  unit: N*m
  description: "Measurement disturbance Delta_E = A cos(w t + phi) (Table 5: 0.1 cos 0.5t). Enters eq. 8 as the torque mu * Delta_E, as the paper writes it."
  nodes: [sim]
  validation:
    size_of_joints<>: []

measurement.frequency:
  type: double_array
  default_value: [0.5, 0.5]
  unit: rad/s
  description: "w of Delta_E."
  nodes: [sim]
  validation:
    size_of_joints<>: []

measurement.phase:
  type: double_array
  default_value: [0.0, 0.0]
  unit: rad
  description: "phi of Delta_E."
  nodes: [sim]
  validation:
    size_of_joints<>: []

sensor.position_noise:
  type: double_array
  default_value: [0.0]
  unit: rad
  description: "Standard deviation of Gaussian noise added to each measured joint angle, after the encoder quantisation (blfanbg_ros/core/sensor.py). 0 (default): none. One value per joint, or one for every joint. Unlike Table 5's Delta_E, which enters eq. 8 as a torque, this only changes what the controller sees (and what /joint_states carries); the arm's true state is what the series record."
  nodes: [sim]
  read_only: true
  validation:
    size_of_joints_or_one<>: []
    element_gt_eq<>: [0.0]

sensor.velocity_noise:
  type: double_array
  default_value: [0.0]
  unit: rad/s
  description: "Standard deviation of Gaussian noise added to each measured joint velocity (the true one, or the differenced estimate with sensor.velocity differenced). 0 (default): none. One value per joint, or one for every joint."
  nodes: [sim]
  read_only: true
  validation:
    size_of_joints_or_one<>: []
    element_gt_eq<>: [0.0]

sensor.encoder_counts:
  type: double_array
  default_value: [0.0]
  unit: "1"
  description: "Encoder counts per revolution of the MOTOR shaft (e.g. 131072 for a 2^17-count absolute encoder); 0 (default): the exact angle. One value per joint, or one for every joint. The motor turns theta = q / mu (drive.gear_ratio, q = mu * theta), so the joint angle is measured in steps of 2*pi*mu/counts rad (4.79e-7 rad for 2^17 counts and mu = 0.01), as floor(q / step) * step."
  nodes: [sim]
  read_only: true
  validation:
    size_of_joints_or_one<>: []
    element_gt_eq<>: [0.0]

sensor.velocity:
  type: string
  default_value: "exact"
  description: "exact (default): the controller sees the true joint velocity (plus sensor.velocity_noise). differenced: it sees the backward difference of the measured (quantised, noisy) angles, (q_m[k] - q_m[k-1]) / dt, as a drive without a velocity sensor estimates it; 0 at the first step, which has no earlier sample."
  nodes: [sim]
  read_only: true
  validation:
    one_of<>: [["exact", "differenced"]]

sensor.seed:
  type: integer
  default_value: 0
  description: "Seed of the sensor noise. The draws of step k come from numpy's PCG64 seeded by SeedSequence(seed, spawn_key=(k // 4096,)), so a run, the offline loop and the sim node see the same noise for the same seed."
  nodes: [sim]
  read_only: true
  validation:
    gt_eq<>: [0]

controller.type:
  type: string
  default_value: "blf_anbg"
  description: "blf_anbg (paper), blf_gss (no network), blf_error_gain (eq. 18 only), blf_rate_gain (eq. 19 only), backstepping, smc, pd_gravity."
  nodes: [controller]
  read_only: true
  validation:
    one_of<>: [["blf_anbg", "blf_gss", "blf_error_gain", "blf_rate_gain", "backstepping", "smc", "pd_gravity"]]

controller.e2_rate:
  type: string
  default_value: "backward_difference"
  description: "How de2/dt for the surface-2 rate gain (eq. 19) is obtained: backward_difference of e2 over one period (ours), or model, which predicts dx2 from the nominal model and the last saturated torque."
  nodes: [controller]
  validation:
    one_of<>: [["backward_difference", "model"]]

controller.x2d_rate:
  type: string
  default_value: "frozen_gain"
  description: "How dx2d/dt in eq. 34 is obtained: frozen_gain uses eq. 35 (ddx_d - (dk1 + k_bar1) de1, gains held constant over the period); backward_difference differentiates x2d numerically."
  nodes: [controller]
  validation:
    one_of<>: [["frozen_gain", "backward_difference"]]

reference.offset:
  type: double_array
  default_value: [1.0, 1.0]
  unit: rad
  description: "x_d(t) = offset + sum_k A_k sin(w_k t + phi_k). A unit step is offset 1 with no sinusoid (amplitude 0)."
  nodes: [controller]
  validation:
    size_of_joints<>: []

reference.amplitude:
  type: double_array
  default_value: [0.0, 0.0]
  unit: rad
  description: "Sinusoid amplitudes A_k, joint-major: K components per joint, K = len / n (Section 5.2 periodic: 0.8 and 0.9)."
  nodes: [controller]
  validation:
    size_multiple_of_joints<>: []

reference.frequency:
  type: double_array
  default_value: [0.0, 0.0]
  unit: rad/s
  description: "Sinusoid frequencies w_k, laid out like reference.amplitude."
  nodes: [controller]
  validation:
    size_multiple_of_joints<>: []

reference.phase:
  type: double_array
  default_value: [0.0, 0.0]
  unit: rad
  description: "Sinusoid phases phi_k, laid out like reference.amplitude."
  nodes: [controller]
  validation:
    size_multiple_of_joints<>: []

bounds.lower.offset:
  type: double_array
  default_value: [-0.3, -0.3]
  unit: rad
  description: "y_min(t) = offset + A sin(w t + phi) (Section 5.1 step: -0.3 + 0.1 sin(0.8 t + pi/3))."
  nodes: [controller]
  validation:
    size_of_joints<>: []

bounds.lower.amplitude:
  type: double_array
  default_value: [0.1, 0.1]
  unit: rad
  description: "A of y_min(t)."
  nodes: [controller]
  validation:
    size_of_joints<>: []

bounds.lower.frequency:
  type: double_array
  default_value: [0.8, 0.8]
  unit: rad/s
  description: "w of y_min(t)."
  nodes: [controller]
  validation:
    size_of_joints<>: []

bounds.lower.phase:
  type: double_array
  default_value: [1.0471975511965976, 1.0471975511965976]
  unit: rad
  description: "phi of y_min(t)."
  nodes: [controller]
  validation:
    size_of_joints<>: []

bounds.upper.offset:
  type: double_array
  default_value: [1.3, 1.3]
  unit: rad
  description: "y_max(t) = offset + A sin(w t + phi) (Section 5.1 step: 1.3 + 0.2 sin(0.5 t + pi/2))."
  nodes: [controller]
  validation:
    size_of_joints<>: []

bounds.upper.amplitude:
  type: double_array
  default_value: [0.2, 0.2]
  unit: rad
  description: "A of y_max(t)."
  nodes: [controller]
  validation:
    size_of_joints<>: []

bounds.upper.frequency:
  type: double_array
  default_value: [0.5, 0.5]
  unit: rad/s
  description: "w of y_max(t)."
  nodes: [controller]
  validation:
    size_of_joints<>: []

bounds.upper.phase:
  type: double_array
  default_value: [1.5707963267948966, 1.5707963267948966]
  unit: rad
  description: "phi of y_max(t)."
  nodes: [controller]
  validation:
    size_of_joints<>: []

gains.surface1.alpha:
  type: double_array
  default_value: [1000.0, 1000.0]
  unit: 1/s
  description: "alpha_1j of eq. 18: magnification of the error gain (Table 2: alpha_11, alpha_12)."
  nodes: [controller]
  validation:
    size_of_joints<>: []
    element_gt<>: [0.0]

gains.surface1.beta:
  type: double_array
  default_value: [0.5, 0.5]
  unit: rad
  description: "beta_1j of eq. 18: scale of the error gain, in (0, 1) (Table 2)."
  nodes: [controller]
  validation:
    size_of_joints<>: []
    element_open_bounds<>: [0.0, 1.0]

gains.surface1.delta:
  type: double_array
  default_value: [2000.0, 2000.0]
  unit: 1/s
  description: "delta_1j of eqs 18-19: base gain (Table 2)."
  nodes: [controller]
  validation:
    size_of_joints<>: []
    element_gt<>: [0.0]

gains.surface1.xi:
  type: double_array
  default_value: [1800.0, 1800.0]
  unit: 1/s
  description: "xi_1j of eq. 19: magnification of the rate gain; delta > xi (Table 2)."
  nodes: [controller]
  validation:
    size_of_joints<>: []
    element_gt<>: [0.0]

gains.surface1.zeta:
  type: double_array
  default_value: [0.5, 0.5]
  unit: rad/s
  description: "zeta_1j of eq. 19: scale of the rate gain, in (0, 1) (Table 2)."
  nodes: [controller]
  validation:
    size_of_joints<>: []
    element_open_bounds<>: [0.0, 1.0]

gains.surface1.sigma:
  type: double_array
  default_value: [0.5, 0.5]
  unit: rad
  description: "sigma_1j of eq. 20: width of the smooth-switching function (Table 2)."
  nodes: [controller]
  validation:
    size_of_joints<>: []
    element_gt<>: [0.0]

gains.surface2.alpha:
  type: double_array
  default_value: [5.0, 5.0]
  unit: 1/s
  description: "alpha_2j of eq. 18 (Table 2)."
  nodes: [controller]
  validation:
    size_of_joints<>: []
    element_gt<>: [0.0]

gains.surface2.beta:
  type: double_array
  default_value: [0.05, 0.05]
  unit: rad/s
  description: "beta_2j of eq. 18, in (0, 1) (Table 2)."
  nodes: [controller]
  validation:
    size_of_joints<>: []
    element_open_bounds<>: [0.0, 1.0]

gains.surface2.delta:
  type: double_array
  default_value: [270.0, 270.0]
  unit: 1/s
  description: "delta_2j of eqs 18-19 (Table 2)."
  nodes: [controller]
  validation:
    size_of_joints<>: []
    element_gt<>: [0.0]

gains.surface2.xi:
  type: double_array
  default_value: [250.0, 250.0]
  unit: 1/s
  description: "xi_2j of eq. 19; delta > xi (Table 2)."
  nodes: [controller]
  validation:
    size_of_joints<>: []
    element_gt<>: [0.0]

gains.surface2.zeta:
  type: double_array
  default_value: [0.05, 0.05]
  unit: rad/s^2
  description: "zeta_2j of eq. 19, in (0, 1) (Table 2)."
  nodes: [controller]
  validation:
    size_of_joints<>: []
    element_open_bounds<>: [0.0, 1.0]

gains.surface2.sigma:
  type: double_array
  default_value: [10.0, 10.0]
  unit: rad/s
  description: "sigma_2j of eq. 20 (Table 2)."
  nodes: [controller]
  validation:
    size_of_joints<>: []
    element_gt<>: [0.0]

blf.a:
  type: double
  default_value: 1.0
  unit: 1/s
  description: "Constant a > 0 of k_bar_1(t) in eq. 32 (ours: the paper gives no value)."
  nodes: [controller]
  validation:
    gt<>: [0.0]

blf.barrier_floor:
  type: double
  default_value: 0.000001
  unit: "1"
  description: "Guard (ours): where |zeta| -> 1 or the output leaves the constraints, y^2 - e1^2 in eq. 33/34 is floored at this fraction of y^2, so eta stays finite (<= 1/(floor y^2)); the breach is reported."
  nodes: [controller]
  validation:
    gt<>: [0.0]
    lt<>: [1.0]

network.psi:
  type: double
  default_value: 10.0
  unit: "1"
  description: "Adaptation gain psi of eq. 17 (Table 2)."
  nodes: [controller]
  validation:
    gt<>: [0.0]

network.q_diag:
  type: double_array
  default_value: [60.0, 60.0, 60.0, 60.0]
  unit: "1"
  description: "Diagonal of Q in PA + A^T P = -Q (eq. 17, Table 2: diag{60,60,60,60}); first n entries weight e1, last n weight de1. Positive, so Q is positive definite."
  nodes: [controller]
  validation:
    size_of_twice_joints<>: []
    element_gt<>: [0.0]

network.centers:
  type: double_array
  default_value: [-1.0, -0.5, 0.0, 0.5, 1.0]
  unit: "rad, rad/s"
  description: "One entry per hidden neuron (paper: 5): neuron k's centre c_k of eq. 15 is this value in every component of z = [e1; de1] (ours)."
  nodes: [controller]
  read_only: true
  validation:
    not_empty<>: []

network.widths:
  type: double_array
  default_value: [2.0, 2.0, 2.0, 2.0, 2.0]
  unit: "rad, rad/s"
  description: "Width b_k of each neuron in eq. 15, one per entry of network.centers (ours)."
  nodes: [controller]
  read_only: true
  validation:
    element_gt<>: [0.0]

network.initial_weight:
  type: double
  default_value: 0.0
  unit: N*m
  description: "Every entry of the initial weight matrix w_hat(0) of eq. 16 (ours)."
  nodes: [controller]
  read_only: true
  validation: {}

network.weight_limit:
  type: double
  default_value: 100.0
  unit: N*m
  description: "Guard (ours): after each update every weight is projected onto [-limit, limit]; 0 disables it. The paper's runs stay far inside it."
  nodes: [controller]
  validation:
    gt_eq<>: [0.0]

network.leakage:
  type: double
  default_value: 0.0
  unit: 1/s
  description: "Guard (ours): sigma-modification, w_hat' = psi (h z^T P B - leakage w_hat); 0 is the paper's eq. 17."
  nodes: [controller]
  validation:
    gt_eq<>: [0.0]

backstepping.preset:
  type: string
  default_value: "big"
  description: "Fixed gains of the backstepping baseline: big uses the top of the BLF-ANBG gain range (k_i = delta_i + alpha_i), small its bottom (k_i = delta_i - xi_i), custom uses backstepping.k1 and backstepping.k2 (ours: the paper does not give them)."
  nodes: [controller]
  validation:
    one_of<>: [["big", "small", "custom"]]

backstepping.k1:
  type: double_array
  default_value: [3000.0, 3000.0]
  unit: 1/s
  description: "Surface-1 gain when backstepping.preset is custom."
  nodes: [controller]
  validation:
    size_of_joints<>: []
    element_gt<>: [0.0]

backstepping.k2:
  type: double_array
  default_value: [275.0, 275.0]
  unit: 1/s
  description: "Surface-2 gain when backstepping.preset is custom."
  nodes: [controller]
  validation:
    size_of_joints<>: []
    element_gt<>: [0.0]

smc.lambda:
  type: double_array
  default_value: [20.0, 20.0]
  unit: 1/s
  description: "Sliding surface s = de1 + lambda e1 (ours)."
  nodes: [controller]
  validation:
    size_of_joints<>: []
    element_gt<>: [0.0]

smc.k:
  type: double_array
  default_value: [20.0, 20.0]
  unit: 1/s
  description: "Linear reaching gain on s (ours)."
  nodes: [controller]
  validation:
    size_of_joints<>: []
    element_gt_eq<>: [0.0]

smc.rho:
  type: double_array
  default_value: [5.0, 5.0]
  unit: rad/s^2
  description: "Switching gain on sgn(s) (ours)."
  nodes: [controller]
  validation:
    size_of_joints<>: []
    element_gt_eq<>: [0.0]

smc.boundary_layer:
  type: double
  default_value: 0.0
  unit: rad/s
  description: "sgn(s) is replaced by sat(s / phi) for phi > 0; 0 keeps the discontinuous sign, and its chattering (ours)."
  nodes: [controller]
  validation:
    gt_eq<>: [0.0]

pd.kp:
  type: double_array
  default_value: [20.0, 20.0]
  unit: N*m/rad
  description: "Proportional gain of PD with gravity compensation (ours)."
  nodes: [controller]
  validation:
    size_of_joints<>: []
    element_gt<>: [0.0]

pd.kd:
  type: double_array
  default_value: [2.0, 2.0]
  unit: N*m*s/rad
  description: "Derivative gain of PD with gravity compensation (ours)."
  nodes: [controller]
  validation:
    size_of_joints<>: []
    element_gt_eq<>: [0.0]

metrics.steady_start:
  type: double
  default_value: 2.0
  unit: s
  description: "Start of the steady window used by the error band, jitter and network metrics (ours; the paper's Fig. 9 says the network settles within 2 s)."
  nodes: [controller]
  validation:
    gt_eq<>: [0.0]

metrics.jitter_window:
  type: double
  default_value: 0.05
  unit: s
  description: "Length of the centred moving average removed from e before the jitter range is taken (ours)."
  nodes: [controller]
  validation:
    gt<>: [0.0]

# ---------------------------------------------------------------------------
# Node scope: how a ROS node runs (timing, outputs, watchdogs), not what it
# simulates.  A params file may carry them in either block; `blfanbg simulate`
# and the other offline tools validate them and ignore them, and the params
# hash of a run (its manifest) does not cover them.

timing.mode:
  type: string
  default_value: "lockstep"
  description: "lockstep: integrate one period only after the command for the latest state arrived (deterministic, equals blfanbg simulate); realtime: step on a wall timer, hold the last torque between commands. The controller reads it for its command topic's history: deep (every command reaches a recorder that falls behind) in lockstep with timing.time_source steps, shallow (a slow reader skips to the newest command) otherwise; blfanbg bringup and the launch file set it in both nodes."
  nodes: [sim, controller]
  scope: node
  read_only: true
  validation:
    one_of<>: [["lockstep", "realtime"]]

timing.stamps:
  type: string
  default_value: "sim"
  description: "Stamps of /joint_states and /blfanbg_sim/disturbance: sim, t_k = k * dt (what lockstep and time_source steps need); wall (realtime only), the wall-clock time at which step k is due, the run's start on the wall clock (rounded to a whole period) + k * dt, as a robot driver stamps its states (~1.8e9 s; run the controller with timing.time_source stamps). /clock stays sim time."
  nodes: [sim]
  scope: node
  read_only: true
  validation:
    one_of<>: [["sim", "wall"]]

timing.duration:
  type: double
  default_value: 0.0
  unit: s
  description: "Simulated time after which the simulator stops stepping, publishes the final state and exits; 0 runs until shut down."
  nodes: [sim]
  scope: node
  read_only: true
  validation:
    gt_eq<>: [0.0]

timing.command_timeout:
  type: double
  default_value: 2.0
  unit: s
  description: "Command watchdog: wall time without a command after which a warning is logged (repeated at this period); realtime then applies zero torque (clipped into [torque.min, torque.max]) until a command arrives, lockstep keeps waiting for the command of the pending state (nothing is integrated); 0 disables the watchdog (realtime holds the last torque)."
  nodes: [sim]
  scope: node
  validation:
    gt_eq<>: [0.0]

timing.max_lag:
  type: double
  default_value: 1.0
  unit: s
  description: "realtime: largest age (sim time) of the torque the plant applies, i.e. the sim time since the state the last accepted command answers; beyond it the simulator applies the safe action: the step runs on zero torque (clipped into [torque.min, torque.max]), the run stops, and the node exits with status 1 (so blfanbg bringup fails); 0 disables. Lockstep never ages a torque."
  nodes: [sim]
  scope: node
  validation:
    gt_eq<>: [0.0]

timing.resend_period:
  type: double
  default_value: 0.25
  unit: s
  description: "lockstep: wall time after which a state whose answer has not arrived is published again (the controller answers a repeated state with its earlier command, so the run stays deterministic); state 0 always, later states only once the controller's commands carry their step label (step:<k>); 0 never re-sends, and a lost state or command then stalls the run."
  nodes: [sim]
  scope: node
  read_only: true
  validation:
    gt_eq<>: [0.0]

timing.realtime_period:
  type: double
  default_value: 0.001
  unit: s
  description: "realtime: wall period of the stepping timer; each tick runs the steps that bring sim time up to wall time (batches of realtime_period * real_time_factor / dt steps)."
  nodes: [sim]
  scope: node
  read_only: true
  validation:
    gt<>: [0.0]

timing.real_time_factor:
  type: double
  default_value: 1.0
  unit: "1"
  description: "realtime: sim seconds per wall second."
  nodes: [sim]
  scope: node
  read_only: true
  validation:
    gt<>: [0.0]

timing.max_batch:
  type: integer
  default_value: 1000
  description: "realtime: most steps one timer tick may run, so commands are still read when the plant cannot keep up (sim time then falls behind wall time, which the summary reports)."
  nodes: [sim]
  scope: node
  read_only: true
  validation:
    gt_eq<>: [1]

timing.listeners:
  type: integer
  default_value: 0
  description: "Subscribers besides the other node (a recorder) that must be matched before the run starts: on /joint_states, /blfanbg_sim/disturbance and /clock before the simulator publishes state 0, on the command and every diagnostic topic before the controller sends its first command (blfanbg bringup --record: 1)."
  nodes: [sim, controller]
  scope: node
  read_only: true
  validation:
    gt_eq<>: [0]

timing.clock_period:
  type: double
  default_value: 0.001
  unit: s
  description: "Sim-time period of /clock messages; 0 publishes every step."
  nodes: [sim]
  scope: node
  read_only: true
  validation:
    gt_eq<>: [0.0]

timing.progress_period:
  type: double
  default_value: 1.0
  unit: s
  description: "Sim-time period of the simulator's progress log line; 0 logs none."
  nodes: [sim]
  scope: node
  read_only: true
  validation:
    gt_eq<>: [0.0]

output.series:
  type: string
  default_value: ""
  description: "If set, a .npz file written at exit with every step's values: the simulator's q, dq, tau_s and f_ext, the controller's reference, bounds, torques, gains and network estimate (blfanbg bringup computes its metrics from them)."
  nodes: [sim, controller]
  scope: node
  read_only: true

output.diagnostic_topics:
  type: bool
  default_value: true
  description: "Publish the stamped JointState diagnostics (reference, bounds, error, gains, network estimate, torque) for every state; false publishes only the command."
  nodes: [controller]
  scope: node

executor:
  type: string
  default_value: "events"
  description: "events (rclpy.experimental.EventsExecutor) or single_threaded."
  nodes: [sim, controller]
  scope: node
  read_only: true
  validation:
    one_of<>: [["events", "single_threaded"]]

timing.time_source:
  type: string
  default_value: "steps"
  description: "The controller's time base (core/timeline.py). steps: control time k * dt with k = round(stamp / dt), the lockstep labels of this package's simulator (deterministic, equals blfanbg simulate); stamps: control time = stamp - the first stamp of the run and the period of each step = the measured spacing of the stamps (a ros2_control joint_state_broadcaster, wall-clock stamps); clock: the node clock at arrival (use_sim_time), for publishers whose stamps are unusable. Every rate-dependent quantity (backward differences, the network's Euler update) uses the measured period."
  nodes: [controller]
  scope: node
  read_only: true
  validation:
    one_of<>: [["steps", "stamps", "clock"]]

timing.max_dt:
  type: double
  default_value: 0.0
  unit: s
  description: "Longest spacing of two consecutive control steps (in control time) that is still one period; 0 means 5 * dt. A longer spacing (a gap: dropped states, a paused publisher, a robot that stopped streaming) is counted and reported on /diagnostics (blfanbg_controller: timing), and the step after it restarts the difference quotients and integrates the network over the nominal dt; meanwhile the drive holds the last command (a ros2_control effort controller keeps its last command) until state_timeout, where the state watchdog acts."
  nodes: [controller]
  scope: node
  read_only: true
  validation:
    gt_eq<>: [0.0]

timing.max_state_age:
  type: double
  default_value: 0.0
  unit: s
  description: "With timing.time_source stamps: the largest difference, either way, between the node clock and the stamp of a /joint_states message when it arrives (the node clock: the wall clock, or /clock with use_sim_time). A state outside is dropped (old_stamp, on /diagnostics blfanbg_controller: input) and never answered, so a backlog delivered late or a stalled driver's old states are not controlled as current; once a state has passed, the state watchdog acts if none passes for state_timeout. The age is taken when the callback runs (the controller's own queue counts). The publisher's clock and this node's must agree (one machine, or PTP/chrony). The largest age seen is on /diagnostics (blfanbg_controller: timing). 0 = off; only with time_source stamps (steps are sim time, clock does not read stamps)."
  nodes: [controller]
  scope: node
  read_only: true
  validation:
    gt_eq<>: [0.0]

joint_states.reliability:
  type: string
  default_value: "reliable"
  description: "QoS reliability of the controller's /joint_states subscription: reliable (this package's simulator; lockstep needs it) or best_effort (matches both reliable and best-effort publishers, e.g. drivers using the sensor-data QoS)."
  nodes: [controller]
  scope: node
  read_only: true
  validation:
    one_of<>: [["reliable", "best_effort"]]

state_timeout:
  type: double
  default_value: 0.5
  unit: s
  description: "Wall time without a valid /joint_states (after the first one) after which the state watchdog publishes the fallback torque of state_timeout_action on /effort_controller/commands, repeated every state_timeout / 2, until a valid state arrives or nothing but the timing.listeners subscribes the commands any more (a simulator that exited; a robot whose state publisher died while its effort controller stays still gets the fallback); 0 disables the watchdog."
  nodes: [controller]
  scope: node
  validation:
    gt_eq<>: [0.0]

stamp_rebase_timeout:
  type: double
  default_value: 1.0
  unit: s
  description: "Wall time of an unbroken stream of /joint_states older than the last accepted one (no gap over half this time; a stray future stamp, or a simulator restart the controller did not see) after which the controller follows the states' time line: a stream that began at step 0 as a new run (its state reset), otherwise keeping its state. A single old stamp is only dropped (stale_stamp); 0 never re-bases."
  nodes: [controller]
  scope: node
  validation:
    gt_eq<>: [0.0]

joint_mismatch_timeout:
  type: double
  default_value: 10.0
  unit: s
  description: "Wall time during which every /joint_states names other joints than the controller's (none of a state valid; typically a simulator started with other joints) after which the controller exits with status 1 and a one-line error; until then it logs that error every second. Any valid state ends the count. 0 keeps waiting (and logging) for ever."
  nodes: [controller]
  scope: node
  validation:
    gt_eq<>: [0.0]

state_timeout_action:
  type: string
  default_value: "zero"
  description: "What the state watchdog publishes: zero (0 N*m, clipped into [torque.min, torque.max]) or hold (the last torque sent). A controller stopped in the middle of a run (SIGINT, SIGTERM, a fatal error) publishes it once at exit."
  nodes: [controller]
  scope: node
  validation:
    one_of<>: [["zero", "hold"]]
