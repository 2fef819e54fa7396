# Not in the paper: a 3-link planar chain (point masses) tracking a step, to show nothing is 2-joint only.
# ROS 2 params file: ros2 run blfanbg_ros sim_node --ros-args --params-file config/planar3_step.yaml
# Offline: blfanbg simulate config/planar3_step.yaml.  Every parameter is documented in docs/parameters.md.
# Both nodes read the /** block (what they share: joints, dt, and the arm, drive, friction and torque
# models); rcl applies the blocks in file order, so a node's own block below overrides /** (put a
# deliberate model mismatch, e.g. the controller's nominal model, there).
/**:
  ros__parameters:
    joints: [joint1, joint2, joint3]
    dt: 0.0001
    arm:
      model: planar_chain
      urdf: ""
      base_link: ""
      tip_link: ""
      link_masses: [0.5, 0.5, 0.3]
      link_lengths: [1.0, 0.8, 0.5]
      gravity: 9.81
    drive:
      gear_ratio: [0.01, 0.01, 0.01]
      rotor_inertia: [0.0025, 0.0025, 0.0025]
      motor_damping: [6.0, 6.0, 6.0]
      reading: rm_joint_side
    friction:
      viscous: [5.0, 5.0, 5.0]
      coulomb: [3.0, 3.0, 3.0]
      sign_smoothing: 0.001
    torque:
      min: [-20.0, -20.0, -20.0]
      max: [20.0, 20.0, 20.0]
blfanbg_sim:
  ros__parameters:
    plant: {backend: builtin, mujoco_substeps: 1, substeps: 1}
    initial:
      position: [0.0, 0.0, 0.0]
      velocity: [0.0, 0.0, 0.0]
    errors: {inertia_scale: 0.0, coriolis_scale: 0.0, gravity_scale: 0.0, gravity_reading: gravity, rotor_inertia_scale: 0.0}
    load:
      amplitude: [0.0, 0.0, 0.0]
      frequency: [0.5, 0.5, 0.5]
      phase: [1.5707963267948966, 1.5707963267948966, 1.5707963267948966]
    measurement:
      amplitude: [0.0, 0.0, 0.0]
      frequency: [0.5, 0.5, 0.5]
      phase: [0.0, 0.0, 0.0]
    sensor: {position_noise: [0.0], velocity_noise: [0.0], encoder_counts: [0.0], velocity: exact, seed: 0}
blfanbg_controller:
  ros__parameters:
    controller: {type: blf_anbg, e2_rate: backward_difference, x2d_rate: frozen_gain}
    reference:
      offset: [1.0, 0.5, 0.3]
      amplitude: [0.0, 0.0, 0.0]
      frequency: [0.0, 0.0, 0.0]
      phase: [0.0, 0.0, 0.0]
    bounds:
      lower:
        offset: [-0.3, -0.3, -0.3]
        amplitude: [0.1, 0.1, 0.1]
        frequency: [0.8, 0.8, 0.8]
        phase: [1.0471975511965976, 1.0471975511965976, 1.0471975511965976]
      upper:
        offset: [1.3, 1.3, 1.3]
        amplitude: [0.2, 0.2, 0.2]
        frequency: [0.5, 0.5, 0.5]
        phase: [1.5707963267948966, 1.5707963267948966, 1.5707963267948966]
    gains:
      surface1:
        alpha: [1000.0, 1000.0, 1000.0]
        beta: [0.5, 0.5, 0.5]
        delta: [2000.0, 2000.0, 2000.0]
        xi: [1800.0, 1800.0, 1800.0]
        zeta: [0.5, 0.5, 0.5]
        sigma: [0.5, 0.5, 0.5]
      surface2:
        alpha: [5.0, 5.0, 5.0]
        beta: [0.05, 0.05, 0.05]
        delta: [270.0, 270.0, 270.0]
        xi: [250.0, 250.0, 250.0]
        zeta: [0.05, 0.05, 0.05]
        sigma: [10.0, 10.0, 10.0]
    blf: {a: 1.0, barrier_floor: 0.000001}
    network:
      psi: 10.0
      q_diag: [60.0, 60.0, 60.0, 60.0, 60.0, 60.0]
      centers: [-1.0, -0.5, 0.0, 0.5, 1.0]
      widths: [2.0, 2.0, 2.0, 2.0, 2.0]
      initial_weight: 0.0
      weight_limit: 100.0
      leakage: 0.0
    backstepping:
      preset: big
      k1: [3000.0, 3000.0, 3000.0]
      k2: [275.0, 275.0, 275.0]
    smc:
      lambda: [20.0, 20.0, 20.0]
      k: [20.0, 20.0, 20.0]
      rho: [5.0, 5.0, 5.0]
      boundary_layer: 0.0
    pd:
      kp: [20.0, 20.0, 20.0]
      kd: [2.0, 2.0, 2.0]
    metrics: {steady_start: 2.0, jitter_window: 0.05}
