"""Fixtures of the integration tests: real node processes, one ROS domain per test.

The helpers (scenario builder, ``evshield run`` wrapper, bag reader) are in
:mod:`itest_support`.  Every test gets its own ``ROS_DOMAIN_ID`` (``domain_id``,
from ``EVSHIELD_TEST_DOMAIN_BASE``, default 64, upwards) with localhost-only
discovery.  Tests that judge mitigation numbers or need a working defender use
the committed gain file and linear model (``real_gains``) and are skipped,
saying so, while those are missing.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from itest_support import (DOMAINS, GAIN_FILE, LINEAR_MODEL, REPO,  # noqa: E402
                           gain_file_present, run_evshield, scenario)


@pytest.fixture
def domain_id() -> int:
    """A ROS domain of this test alone."""
    return next(DOMAINS)


@pytest.fixture(scope="session")
def real_gains() -> Path:
    """The committed robust mixed H2/Hinf gain file (skip while it does not exist)."""
    if not gain_file_present():
        pytest.skip(f"waits for the committed gain file {GAIN_FILE}")
    if not LINEAR_MODEL.exists():
        pytest.skip(f"waits for the committed linear model {LINEAR_MODEL.relative_to(REPO)}")
    return GAIN_FILE


@pytest.fixture(scope="session")
def linear_model() -> Path:
    if not LINEAR_MODEL.exists():
        pytest.skip(f"waits for the committed linear model {LINEAR_MODEL.relative_to(REPO)}")
    return LINEAR_MODEL


@pytest.fixture(scope="session")
def static_run(tmp_path_factory, real_gains):
    """One full run of the static attack (0 ms delay), shared by several tests."""
    tmp = tmp_path_factory.mktemp("static_run")
    d = next(DOMAINS)
    proc, run_dir = run_evshield(scenario(d, real_gains), tmp, "--quiet")
    return proc, run_dir

