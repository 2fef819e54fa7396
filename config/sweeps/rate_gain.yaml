# blfanbg sweep config/sweeps/rate_gain.yaml --out sweep_out/rate_gain
# The discrete-time stability limit (docs/rate_study.md): the control period dt x one factor on every gain of
# Table 2 (alpha, delta, xi of both surfaces; beta, zeta, sigma are scales and stay), on the unit step of
# config/step.yaml.  backstepping (preset big) has fixed gains k1 = delta1 + alpha1, k2 = delta2 + alpha2,
# so it scales with them: the cleanest check of the predicted limit (k1 + k2) dt < 2.
base: ../step.yaml
controllers: [blf_anbg, backstepping]
duration: 3.0                       # s: the steady window is t >= 2 s (metrics.steady_start)
metrics: [rise_time_s, overshoot_rad, error_band_rad, jitter_rad, min_margin_rad, saturated_fraction, peak_torque_nm]
axes:
  - param: dt                       # s, control period = the plant's RK4 step (zero-order hold), both nodes
    grid: {start: 0.000125, stop: 0.002, num: 5, scale: log}
  - name: gain_scale
    param: [gains.surface1.alpha, gains.surface1.delta, gains.surface1.xi,
            gains.surface2.alpha, gains.surface2.delta, gains.surface2.xi]
    mode: scale
    grid: {start: 0.125, stop: 1.0, num: 7, scale: log}
