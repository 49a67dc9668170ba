"""The fastest pick-and-place cycle in closed loop (short version: one there-and-back cycle).

Targets of issue 13, on the Pinocchio plant with encoder quantization at 1 kHz: tracking RMS
<= 0.1 mm over the motion, <= 0.02 mm at the place and pick points when each dwell starts (one
encoder count is ~0.03 mm at the tool, so this asks for the loop to be on the count), the
torque never clipped at the limit (the plan leaves 15 % of it), and the tool at the end point
within 1.05 x the TOPP-RA cycle time (the 10 ms smoothing of each leg costs ~1.6 % of it).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from delta_control.cycle import fastest_controller_options
from delta_control.scenarios import run_scenario
from delta_description.errors import ParameterError


def _check_targets(metrics: dict, torque_limit_nm: float) -> None:
    cycle = metrics["cycle"]
    assert metrics["rms_error_m"] <= 0.1e-3
    assert cycle["max_dwell_start_error_m"] <= 0.02e-3
    assert len(cycle["dwell_start_error_m"]) == 2  # the place point's dwell, the final arrival
    assert metrics["peak_torque_nm"] < torque_limit_nm and metrics["saturated_fraction"] == 0.0
    assert metrics["torque_limit_violation_nm"] == 0.0
    assert cycle["cycle_time_ratio"] <= 1.05
    # and it is the fast cycle: the fixed timing takes 1.9 s for the same path and dwell
    assert cycle["topp_cycle_s"] < 1.3


def test_delta_run_pick_place_fastest_ctc_meets_the_targets(tmp_path: Path) -> None:
    from delta_bringup_scripts.cli import main

    out = tmp_path / "m.json"
    assert main(["run", "pick-place", "--fastest", "--controller", "ctc", "--short", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["config"]["fastest"] is True and data["config"]["torque_margin"] == 0.85
    _check_targets(data["metrics"], 5.0)


def test_fastest_pick_place_mpc_meets_the_targets() -> None:
    res = run_scenario("pick-place", "mpc", short=True, fastest=True)
    assert res.metrics["fallback_steps"] == 0
    _check_targets(res.metrics, 5.0)


def test_fastest_refusals() -> None:
    from delta_bringup_scripts.cli import main

    with pytest.raises(ParameterError, match="set-point"):
        run_scenario("thesis-step10", "ctc", short=True, fastest=True)
    with pytest.raises(ParameterError, match="torque_margin"):
        run_scenario("pick-place", "ctc", short=True, fastest=True, torque_margin=1.2)
    assert main(["run", "pick-place", "--torque-margin", "0.8", "--short"]) == 2  # only with --fastest
    assert fastest_controller_options("mpc", {"horizon": 30}) == {"horizon": 30, "stride": 1}
    assert fastest_controller_options("mpc", {"stride": 3}) == {"stride": 3}
    assert fastest_controller_options("ctc", None) == {}


def test_report_section_is_inserted_then_swapped_in_place() -> None:
    from delta_control.cycle_report import BEGIN, END, replace_section

    doc = "# report\n\n## 5. Pick-and-place\n\n| table |\n\n## 6. Targets\n\nmore\n"
    first = replace_section(doc, f"{BEGIN}\nold numbers\n{END}\n")
    assert first.index("| table |") < first.index("old numbers") < first.index("## 6. Targets")
    second = replace_section(first, f"{BEGIN}\nnew numbers\n{END}\n")
    assert second == first.replace("old numbers", "new numbers")
