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


def test_the_report_has_words_for_every_drive_reading_and_no_other():
    """READING_TEXT is what the report prints for drive.reading: a reading added to core.plant.READINGS must
    get its sentence (else the report raises KeyError once a config uses it), and a removed one must go."""
    from blfanbg_ros.core.plant import READINGS
    from blfanbg_ros.paper.report import READING_TEXT
    assert set(READING_TEXT) == set(READINGS)
    assert all("C_bar = mu C + " in text for text in READING_TEXT.values())
