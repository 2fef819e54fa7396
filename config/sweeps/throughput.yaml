# blfanbg sweep config/sweeps/throughput.yaml --out /tmp/throughput            # local pool, every core
# The throughput target of issue 11 (docs/performance.md, "Sweep throughput"): 10,000 runs of 2 s at
# dt = 1e-4 s, 2-DOF, BLF-ANBG.  The points differ only by a drawn Table 5-style load amplitude, so every one
# is a distinct run of the same cost; the figures are the sweep's own summary line (points/s, run time,
# overhead per point).  Nothing here is a paper result.  drive.reading is pinned (rm_joint_side) so the cost
# does not follow the package default (the saturating reading runs the same steps; pinned all the same).
base: ../step.yaml
controllers: [blf_anbg]
duration: 2.0
metrics: [rise_time_s, overshoot_rad, min_margin_rad]
axes:
  - param: drive.reading
    values: [rm_joint_side]
random:
  draws: 10000
  seed: 1
  axes:
    - param: load.amplitude
      per_joint: true
      uniform: [0.0, 20.0]
