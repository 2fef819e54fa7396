"""The paper rerun on runs shorter than the steady window: no NaN, no numpy RuntimeWarning."""

import math
import warnings

from blfanbg_ros.paper.report import all_specs, run_spec


def test_a_run_shorter_than_steady_start_gives_finite_figures():
    spec = all_specs()[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # "Mean of empty slice" was a RuntimeWarning and a NaN
        _, m, _, _ = run_spec(spec, duration=0.05)
    assert all(math.isfinite(v) for v in m["network_f_rms_nm"]), m["network_f_rms_nm"]
    for j in m["joints"]:
        assert all(math.isfinite(v) for v in j.values() if isinstance(v, float)), j
