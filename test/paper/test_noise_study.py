"""The noise study's verdict rule and its runs' parameters (paper/noise_study.py), on hand-made metrics."""

from blfanbg_ros.paper import noise_study as N


def study(jitters):
    """A NoiseStudy whose every run has jitter jitters[(reading, encoder counts, label)] on both joints (default 0)."""
    metrics = {r.key: {"joints": [{"jitter_rad": jitters.get((r.reading, r.encoder.counts, r.label), 0.0)}] * 2}
               for r in N.noise_runs()}
    return N.NoiseStudy(1.0, N.noise_runs(), metrics, 0.0)


def test_the_claim_appears_only_when_big_gain_jitters_more_than_the_papers_precision_above_blf_anbg():
    enc = N.ENCODERS[1]
    big = ("rm_joint_side", enc.counts, "backstepping_big")
    ours = ("rm_joint_side", enc.counts, "blf_anbg")
    assert N.claim_appears(study({big: 3e-4, ours: 1e-4}), "rm_joint_side", enc)[0]       # 2e-4 > 1e-4
    assert not N.claim_appears(study({big: 1.5e-4, ours: 1e-4}), "rm_joint_side", enc)[0]  # 5e-5: within it
    assert not N.claim_appears(study({big: 3e-4, ours: 1e-4}), "joint_side_damping", enc)[0]
    lines = N.summary(study({big: 3e-4}))
    assert lines[1].startswith("**rm_joint_side**: the encoder makes it appear (" + enc.name)
    assert "neither" in lines[0]


def test_every_run_pins_the_drive_reading_in_both_nodes():
    runs = N.noise_runs()
    assert len(runs) == len(N.READINGS) * len(N.ENCODERS) * len(N.CONTROLLERS) == len({r.key for r in runs})
    for r in runs:
        o = r.overrides()
        assert o["sim"]["drive.reading"] == o["controller"]["drive.reading"] == r.reading
        assert o["sim"]["sensor.encoder_counts"] == [r.encoder.counts]
