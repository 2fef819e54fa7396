# blfanbg sweep config/sweeps/montecarlo_table5.yaml --out sweep_out/montecarlo_table5
# blfanbg sweep summary sweep_out/montecarlo_table5 --out docs/montecarlo.png
# Monte Carlo robustness (issue 11 item 4, docs/montecarlo.md): does the network help on average?  Section 5.3's
# unit step with Table 5's modelling errors and load (config/step_table5.yaml), each error scale and the load
# amplitude drawn at random, for BLF-ANBG and the paper's three Table 6 baselines.
#
# Draw ranges, from Table 5: every quantity uniform on [0, 2x] the paper's value, so the paper's point is the
# mean of each draw and a draw can be anything from no error to twice the paper's; the errors keep the paper's
# sign (Table 5 gives each as a positive fraction of the nominal term).
#   Delta_M = 0.15 M  -> errors.inertia_scale        U(0, 0.30)
#   Delta_C = 0.25 C  -> errors.coriolis_scale       U(0, 0.50)
#   Delta_G = 0.2 (G) -> errors.gravity_scale        U(0, 0.40)   (ΔG on G(q): README paper note 3)
#   Delta_J = 0.1 J_m -> errors.rotor_inertia_scale  U(0, 0.20)
#   tau_L = 10 sin(0.5 t + pi/2) N*m -> load.amplitude U(0, 20) per joint (one draw per joint; frequency and
#   phase stay Table 5's).  Delta_E (0.1 cos 0.5 t) stays Table 5's.
# The same draws are used for every controller (controllers outermost), so the comparison is paired.
#
# drive.reading is pinned to rm_joint_side (C_bar = mu C + R_m, 6 N*m*s/rad): under joint_side_damping
# (0.06 N*m*s/rad) BLF-ANBG saturates and overshoots through the bound on every step with or without the errors
# (docs/sensitivity.md), so the barrier-margin distribution would measure that failure, not the robustness to
# Table 5's errors this study asks about.  Pinned here so the verdict never follows the package default.
base: ../step_table5.yaml
controllers: [blf_anbg, blf_gss, smc, pd_gravity]
duration: 4.0                       # s: the steady window is t >= 2 s (metrics.steady_start), so 2 s of it
metrics: [rise_time_s, overshoot_rad, error_band_rad, min_margin_rad, saturated_fraction, peak_torque_nm]
axes:
  - param: drive.reading
    values: [rm_joint_side]
random:
  draws: 1000
  seed: 20221127
  axes:
    - param: errors.inertia_scale
      uniform: [0.0, 0.30]
    - param: errors.coriolis_scale
      uniform: [0.0, 0.50]
    - param: errors.gravity_scale
      uniform: [0.0, 0.40]
    - param: errors.rotor_inertia_scale
      uniform: [0.0, 0.20]
    - param: load.amplitude
      per_joint: true
      uniform: [0.0, 20.0]
