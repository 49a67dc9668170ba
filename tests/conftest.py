"""Fixtures shared by the whole suite.

The test session runs on its own ROS domain (allocated with a lock file so concurrent sessions
never share one) with discovery on localhost: every child process a test starts gets
``ros_env`` as its environment.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from delta_bringup_scripts.ros_env import allocate_domain_id, ros_environment
from delta_description import PACKAGED_ROBOTS, Robot, load_robot


def pytest_configure(config: pytest.Config) -> None:
    """Children start with SIGINT at its default, as from a terminal, even when the suite itself
    was started with SIGINT ignored (a background job of a non-interactive shell, e.g. ``make test
    &`` in a script): the tests send SIGINT to the processes they start and check that it ends them
    cleanly, while a program given SIGINT ignored keeps it ignored (the Unix convention
    ``DeferredSignals.install`` follows). A handled signal is reset to its default on exec."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="session", autouse=True)
def ros_env() -> Iterator[dict[str, str]]:
    """The environment for this session's ROS processes (own ROS_DOMAIN_ID, localhost DDS)."""
    with allocate_domain_id() as lease:
        env = ros_environment(domain_id=lease.domain_id)
        saved = dict(os.environ)
        os.environ.update(env)
        try:
            yield env
        finally:
            os.environ.clear()
            os.environ.update(saved)


@pytest.fixture(params=PACKAGED_ROBOTS)
def robot(request: pytest.FixtureRequest) -> Robot:
    """Each shipped robot in turn."""
    return load_robot(request.param)


@pytest.fixture
def thesis_robot() -> Robot:
    return load_robot("thesis_delta")


@pytest.fixture
def rng() -> np.random.Generator:
    """Seeded randomness: every test that samples gets the same numbers every run."""
    return np.random.default_rng(20261212)


# ----- wall-clock tracking bounds of the system tests ---------------------------------------------
# The thesis circle (``delta circle``): 100 mm diameter at 0.5 Hz, so the tool moves at
# v = pi * 0.1 m * 0.5 Hz = 0.157 m/s. Over a wall-clock loop the error has two parts:
# * the loop's own tracking (median), measured below per path;
# * VM stalls: this VM stalls whole processes for ~100 ms routinely (../shared/notes/platform.md)
#   and up to 350 ms was seen (the drivers' watchdog tripped; session 2's notes). During a stall
#   of T the reference moves on and the joints hold: the error grows to at most v T = 55 mm, and
#   one such stall in the 6 s circle adds at most sqrt((v T)^2 / 3 * T / 6 s) = 7.7 mm to the RMS.
# The bounds allow one 350 ms stall on top of the worst measured tracking; longer stalls fail the
# test (a machine problem the test should show, not hide).
CIRCLE_SPEED_M_S = 3.141592653589793 * 0.1 * 0.5
STALL_BUDGET_S = 0.35
CIRCLE_DURATION_S = 6.0
STALL_MAX_MM = CIRCLE_SPEED_M_S * STALL_BUDGET_S * 1e3
STALL_RMS_MM = (STALL_MAX_MM**2 / 3.0 * STALL_BUDGET_S / CIRCLE_DURATION_S) ** 0.5


def _circle_bounds(measured_median_mm: float, measured_rms_mm: float, measured_max_mm: float
                   ) -> tuple[float, float, float]:
    """(median, RMS, max) bounds, mm: twice the worst measured median (the precision claim), and
    the worst measured RMS / max plus one stall's worth (see above)."""
    return (2.0 * measured_median_mm, measured_rms_mm + STALL_RMS_MM,
            max(measured_max_mm, STALL_MAX_MM) + 1.0)


@pytest.fixture
def circle_bounds() -> Callable[[float, float, float], tuple[float, float, float]]:
    """``circle_bounds(worst median, worst RMS, worst max measured) -> (median, RMS, max)`` bounds, mm."""
    return _circle_bounds
