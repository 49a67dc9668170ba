"""delta sweep / delta tune on real Dask clusters (LocalCluster worker processes on 127.0.0.1).

The sweep is 3 x 2 points of the short thesis-step10 with the thesis PID: kp in {10, 20, 30}
and an unmodelled payload of 0 or 30 kg. 30 kg is far beyond what 5 N m can hold at the 20 deg
pose, so those three runs end saturated: they are the failing points (``diverged``, with the
reason), and the other three must finish regardless. Tables are compared byte for byte: every
run is deterministic and the table holds nothing measured on the wall clock.
"""

from __future__ import annotations

import json
import os
import signal
import socket
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from delta_control.sweep.engine import ClusterConfig, ClusterError, Engine
from delta_control.sweep.point import run_point
from delta_control.sweep.run import Progress, run_sweep
from delta_control.sweep.table import CSV_FILE, JOURNAL_FILE, JSON_FILE
from delta_control.sweep.tune import TuneSpec, tune
from delta_control.sweep.variables import SweepPoint, build_spec, make_points
from delta_description import load_robot
from delta_description.errors import ParameterError

VARY = ["kp=10:30:3", "payload_kg=0,30"]


def _spec() -> Any:
    return build_spec("thesis-step10", "pid", VARY, short=True)


def _tables(d: Path) -> tuple[bytes, bytes]:
    return (d / CSV_FILE).read_bytes(), (d / JSON_FILE).read_bytes()


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The sweep on a LocalCluster of one worker."""
    out = tmp_path_factory.mktemp("sweep_1_worker")
    res = run_sweep(_spec(), out, ClusterConfig(workers=1), plots=False)
    assert res.workers == 1 and res.done == 6
    return out


@pytest.fixture(scope="module")
def two_workers() -> Iterator[ClusterConfig]:
    """A LocalCluster of two worker processes, reached by its address (the --cluster path)."""
    with Engine(ClusterConfig(workers=2)) as engine:
        yield ClusterConfig(address=engine.client.scheduler.address)


def test_two_workers_give_the_one_worker_table(reference: Path, two_workers: ClusterConfig, tmp_path: Path) -> None:
    res = run_sweep(_spec(), tmp_path, two_workers, plots=True)
    assert res.workers == 2
    assert _tables(tmp_path) == _tables(reference)
    workers = {line.split(",")[1] for line in (tmp_path / "timing.csv").read_text().splitlines()[1:]}
    assert len(workers) == 2  # both workers ran points
    assert {p.name for p in res.plots} == {"sweep_rms_error_m_vs_kp.png", "sweep_rms_error_m_kp_payload_kg.png"}


def test_failing_points_are_reported_and_the_rest_finish(reference: Path) -> None:
    doc = json.loads((reference / JSON_FILE).read_text())
    assert doc["complete"] and doc["points_done"] == 6
    by_payload = {(p["values"]["kp"], p["values"]["payload_kg"]): p for p in doc["points"]}
    for kp in (10.0, 20.0, 30.0):
        ok, heavy = by_payload[(kp, 0.0)], by_payload[(kp, 30.0)]
        assert ok["status"] == "ok" and ok["reason"] == ""
        assert ok["metrics"]["rms_error_m"] > 0
        assert heavy["status"] == "diverged"
        assert "torque limit" in heavy["reason"]
    # An exception inside a run is a row too (n = 0 is refused by the PID's gain check).
    out = run_point(SweepPoint(0, "thesis-step10", "pid", True, {}, load_robot(), {}, {"n": 0.0}))
    assert out["status"] == "failed" and "gains.n" in out["reason"]


def test_killed_worker_loses_no_point(reference: Path, two_workers: ClusterConfig, tmp_path: Path) -> None:
    engines: list[Engine] = []
    killed: list[tuple[str, int, int]] = []

    def kill_one_busy_worker(p: Progress) -> None:
        if killed:
            return
        client = engines[0].client
        busy = {w: keys for w, keys in client.processing().items() if keys}
        pids = engines[0].worker_pids()
        worker = sorted(busy)[0]
        killed.append((worker, pids[worker], len(busy[worker])))
        os.kill(pids[worker], signal.SIGKILL)

    res = run_sweep(_spec(), tmp_path, two_workers, progress=kill_one_busy_worker, plots=False,
                    on_engine=engines.append)
    assert killed and killed[0][2] >= 1  # the killed worker had a point in flight
    assert res.done == 6
    assert _tables(tmp_path) == _tables(reference)


def test_interrupted_sweep_keeps_its_points_and_resume_completes_it(reference: Path, two_workers: ClusterConfig,
                                                                      tmp_path: Path) -> None:
    def ctrl_c_after_two(p: Progress) -> None:
        if p.done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(_spec(), tmp_path, two_workers, progress=ctrl_c_after_two, plots=False)
    doc = json.loads((tmp_path / JSON_FILE).read_text())
    assert doc["complete"] is False and doc["points_done"] == 2
    assert len((tmp_path / JOURNAL_FILE).read_text().splitlines()) == 2
    with pytest.raises(ParameterError, match="already holds a sweep"):
        run_sweep(_spec(), tmp_path, two_workers, plots=False)
    with pytest.raises(ParameterError, match="differs"):
        run_sweep(build_spec("thesis-step10", "pid", ["kp=10:30:4", "payload_kg=0,30"], short=True), tmp_path,
                  two_workers, resume=True, plots=False)
    res = run_sweep(None, tmp_path, two_workers, resume=True, plots=False)
    assert res.done == 6
    assert _tables(tmp_path) == _tables(reference)


def test_tune_lowers_the_cost_below_the_thesis_gains(two_workers: ClusterConfig) -> None:
    spec = TuneSpec("thesis-step10", "pid", "itae", budget=12, short=True)  # 6 x 2 generations
    with Engine(two_workers) as engine:
        res = tune(spec, load_robot(), engine)
    assert res.start.gains == {"kp": 15.0, "ki": 90.0, "kd": 0.5, "n": 2000.0}  # table 5.6 is evaluation 0
    assert len(res.history) == 12 and (res.population, res.generations) == (6, 2)
    assert res.best.cost < res.start.cost
    gf = res.gain_file()
    assert gf.controller == "pid" and set(gf.gains) == {"kp", "ki", "kd", "n"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
    return port


@pytest.mark.parametrize(("vary", "match"), [
    (["kq=1:2:3"], "unknown variable 'kq'"),
    (["kp=3:1:3"], "reversed range"),
    (["kp=1:3:0"], "empty range"),
    (["kp=2:2:3"], "empty range"),
    (["kp=nan:3:3"], "not finite"),
    (["kp=1:inf:3"], "not finite"),
    (["payload_kg=-1:1:3"], "payload_kg: value -1.0 is out of range"),
    (["encoder_counts=1:2:5"], "repeated values"),
    (["kp=1:3:3", "kp=4:5:2"], "more than once"),
])
def test_bad_sweeps_are_refused_naming_the_value(vary: list[str], match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        build_spec("thesis-step10", "pid", vary)


def test_bad_tune_and_cluster_input_is_refused(tmp_path: Path) -> None:
    for budget in (0, -3):
        with pytest.raises(ParameterError, match=f"--budget must be an integer >= 1.*got {budget}"):
            TuneSpec("thesis-step10", "pid", "rms", budget)
    with pytest.raises(ParameterError, match="cost settling needs a set-point scenario"):
        TuneSpec("thesis-circle", "pid", "settling", 5)
    with pytest.raises(ParameterError, match="must be tcp://HOST:PORT"):
        ClusterConfig(address="localhost:8786")
    address = f"tcp://127.0.0.1:{_free_port()}"
    with pytest.raises(ClusterError, match=f"cannot reach the Dask scheduler at {address}"):
        run_sweep(_spec(), tmp_path / "never", ClusterConfig(address=address, connect_timeout_s=1.0))
    assert not (tmp_path / "never").exists()  # refused before anything was set up


def test_seeded_samples_are_reproducible_and_in_range() -> None:
    vary = ["kp=5:50:log", "ki=0:100", "robot=thesis_delta,compact_delta"]
    five = build_spec("thesis-step10", "pid", vary, samples=5, seed=7).point_values()
    three = build_spec("thesis-step10", "pid", vary, samples=3, seed=7).point_values()
    assert five[:3] == three  # sample i depends on (seed, i) only
    assert five != build_spec("thesis-step10", "pid", vary, samples=5, seed=8).point_values()
    for v in five:
        assert 5.0 <= v["kp"] <= 50.0 and 0.0 <= v["ki"] <= 100.0
        assert v["robot"] in ("thesis_delta", "compact_delta")
    with pytest.raises(ParameterError, match=r"START:STOP\[:log\] \(with --seeds"):
        build_spec("thesis-step10", "pid", ["kp=5:50:4"], samples=5)
    with pytest.raises(ParameterError, match="--seeds must be >= 1"):
        build_spec("thesis-step10", "pid", ["kp=5:50"], samples=0)


def test_robot_axis_loads_every_robot_in_the_client() -> None:
    from delta_control.sweep.run import load_robots

    spec = build_spec("thesis-step10", "pid", ["robot=thesis_delta,compact_delta", "kp=10,20"])
    robots = load_robots(spec)
    points = make_points(spec, robots)
    assert [(p.values["robot"], p.robot.name, p.gains["kp"]) for p in points] == [
        ("thesis_delta", "thesis_delta", 10.0), ("thesis_delta", "thesis_delta", 20.0),
        ("compact_delta", "compact_delta", 10.0), ("compact_delta", "compact_delta", 20.0)]
    with pytest.raises(ParameterError):
        load_robots(build_spec("thesis-step10", "pid", ["robot=no_such_robot.yaml"]))
