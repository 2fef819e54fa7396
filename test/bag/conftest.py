"""Fixtures of the bag tests: one simulated run and its offline bag, shared by every module here."""

from __future__ import annotations

import os

import pytest

from blfanbg_ros import bag as B
from blfanbg_ros.core.simulation import load_scenario, simulate

from conftest import config


DURATION = 0.3  # s: 3000 steps at dt = 1e-4, 33000 messages


@pytest.fixture(scope="package")
def run():
    sc = load_scenario(config("step.yaml"))
    return sc, simulate(sc, duration=DURATION)


@pytest.fixture(scope="package")
def offline(run, tmp_path_factory):
    sc, result = run
    d = str(tmp_path_factory.mktemp("bags") / "step")
    meta = B.write_result_bag(result, sc, d)
    return d, meta


def mcap_path(d):
    return os.path.join(d, os.path.basename(d) + "_0.mcap")
