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


def _pixels(path):
    import numpy as np
    from PIL import Image
    with Image.open(path) as im:
        return np.asarray(im)


def test_figures_drawn_beside_the_runs_are_the_figures_the_report_draws_after_them(tmp_path):
    """run_all draws a figure on its workers once that figure's runs are done: the same pixels as drawing it after
    the runs, with a pool and without."""
    import numpy as np
    from blfanbg_ros.paper.report import FigurePlan, paper_figures, run_all
    chosen = tuple(f for f in paper_figures() if f.stem in ("fig4_switching_step", "fig9_network"))
    specs = [s for s in all_specs() if any(s.key in f.keys for f in chosen)]
    assert len(chosen) == 2 and len(specs) == 5
    for jobs in (2, 1):
        beside = tmp_path / f"beside{jobs}"
        _, metrics, series, walls = run_all(0.05, jobs, False, specs=specs,
                                            figures=FigurePlan(str(beside), figures=chosen))
        assert sorted(p.name for p in beside.iterdir()) == ["fig4_switching_step.png", "fig9_network.png"]
        after = tmp_path / f"after{jobs}"
        from blfanbg_ros.paper.report import _draw
        for f in chosen:
            _draw(FigurePlan(str(after), figures=chosen).drawing(f, series))
        for f in chosen:
            assert np.array_equal(_pixels(beside / f"{f.stem}.png"), _pixels(after / f"{f.stem}.png")), f.stem
    # the report's order (report.md's Figures section follows it)
    assert [f.stem for f in paper_figures()] == [
        "fig4_switching_step", "fig5_step_backstepping", "fig6_periodic_backstepping", "fig7_step_smc_pd",
        "fig8_periodic_smc_pd", "fig10_step_table5", "fig11_periodic_table5", "fig9_network", "conditions_step"]


def test_a_figure_whose_runs_are_not_run_is_refused_before_any_run(tmp_path):
    import pytest
    from blfanbg_ros.paper.report import FigurePlan, paper_figures, run_all
    fig4 = next(f for f in paper_figures() if f.stem == "fig4_switching_step")
    specs = [s for s in all_specs() if s.key in fig4.keys][:2]
    with pytest.raises(ValueError, match=r"^figures: fig4_switching_step shows step/blf_rate_gain, rule: every run "
                                         r"a figure shows must be run$"):
        run_all(0.05, 2, False, specs=specs, figures=FigurePlan(str(tmp_path), figures=(fig4,)))
    assert not any(tmp_path.iterdir())


def test_a_time_that_never_came_compares_as_slower_than_any_that_did():
    """report.never: a rise or settling time of None (the run never got there) is +inf in the verdicts'
    comparisons, and a real 0.0 stays 0.0 (the 'or math.inf' it replaced made 0.0 infinite)."""
    from blfanbg_ros.paper.report import BAND_RESOLUTION, RISE_RESOLUTION, compare, never
    assert never(None) == math.inf and never(0.0) == 0.0 and never(0.25) == 0.25
    assert compare(never(None), 0.4, RISE_RESOLUTION) == 1       # never settled: slower than 0.4 s
    assert compare(never(0.3), never(None), RISE_RESOLUTION) == -1
    assert compare(never(None), never(None), BAND_RESOLUTION) == 0  # neither: indistinguishable
    assert compare(never(0.0), 0.5, RISE_RESOLUTION) == -1       # at once beats 0.5 s
