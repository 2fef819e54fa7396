# blfanbg sweep config/sweeps/damping_torque.yaml --out sweep_out/damping_torque
# Where the constraints hold: joint-side damping (R_m with drive.reading rm_joint_side) x torque limit,
# for BLF-ANBG and big-gain backstepping, on the unit step of config/step.yaml.  docs/sweep.md.
base: ../step.yaml
controllers: [blf_anbg, backstepping]
duration: 2.0                       # s, each run
metrics: [rise_time_s, overshoot_rad, min_margin_rad, saturated_fraction, peak_torque_nm]
axes:
  - param: drive.reading            # a string parameter: a list of values
    values: [rm_joint_side]
  - param: drive.motor_damping      # N*m*s/rad, joint side under rm_joint_side; both blocks (plant and model)
    grid: {start: 0.05, stop: 6.0, num: 8, scale: log}
  - name: torque_scale              # x the base file's +-20 N*m
    param: [torque.min, torque.max]
    mode: scale
    grid: {start: 0.5, stop: 4.0, num: 4, scale: log}
