"""The stress suite at --quick size: every case must meet its physics bound (docs/stress.md),
plus the measuring helpers on hand-made inputs."""

import json

import numpy as np
import pytest

from hetfluid_ros.bench import cli, stress
from hetfluid_ros.bench.stress_cases import Settings, count_outside, penetration

QUICK = Settings("cpu", quick=True)


@pytest.mark.parametrize("name", list(stress.CASES))
def test_quick_case_meets_its_bound(name):
    r = stress.run_case(stress.CASES[name], QUICK)
    assert r["pass"], f"{name}: outcome {r['outcome']}: {r['reason']}"


def test_outside_counts_outer_or_inner_faces_and_the_lid():
    tank = {"lo": np.zeros(3), "hi": np.ones(3), "thickness": 0.1, "open_top": True}
    x = np.array([[0.5, 0.5, 0.5], [1.05, 0.5, 0.5], [0.5, 0.5, 5.0], [0.5, 0.5, -0.2], [np.nan, 0.0, 0.0]])
    assert count_outside(x, [tank]) == 2  # below the floor's outer face, and the non-finite one
    assert count_outside(x, [tank], outer=False) == 3  # also the one inside the wall
    assert count_outside(x, [dict(tank, open_top=False)]) == 3  # no lid: the one above is out
    assert count_outside(x, []) is None


def test_penetration_is_overlap_plus_depth_inside():
    floor = (np.array([0.0, 0.0, -0.5]), np.eye(3), np.array([1.0, 1.0, 0.5]))  # solid below z = 0
    centers = np.array([[0.0, 0.0, 0.02], [0.0, 0.0, 0.005], [0.0, 0.0, -0.03]])
    assert penetration(centers[:1], np.array([0.01]), [floor]) == 0.0
    assert penetration(centers[:2], np.full(2, 0.01), [floor]) == pytest.approx(0.005)
    assert penetration(centers, np.full(3, 0.01), [floor]) == pytest.approx(0.04)


def test_bound_grades_outcome_then_limits():
    bound = stress.Bound(("stable", "clear error"), (("escaped", "<=", 0), ("cfl", ">=", 0.4)))
    assert bound.check("stable", {"escaped": 0, "cfl": 0.5})[0]
    ok, why = bound.check("stable", {"escaped": 3, "cfl": 0.5})
    assert not ok and "escaped 3" in why
    assert not bound.check("recovered", {"escaped": 0, "cfl": 0.5})[0]
    assert bound.check("clear error", {"error": "ValueError: too big"})[0]  # a refusal lacks the figures
    assert not bound.check("stable", {"escaped": 0})[0]  # a run must measure them


def test_cli_writes_json_and_markdown(tmp_path, capsys):
    out_json, out_md = tmp_path / "s.json", tmp_path / "s.md"
    assert cli.main(["stress", "--quick", "--device", "cpu", "--case", "rest_tank_mu0.1",
                     "--json", str(out_json), "--markdown", str(out_md)]) == 0
    result = json.loads(out_json.read_text())
    assert result["device"] == "cpu" and "CPU" in result["device_description"]
    case = result["cases"]["rest_tank_mu0.1"]
    assert {"nan_count", "max_speed", "energy_drift_J", "energy_drift_rel", "escaped", "removed",
            "penetration_m", "outcome", "wall_s", "pass", "reason"} <= set(case)
    assert "| rest_tank_mu0.1 |" in out_md.read_text()
    assert cli.main(["stress", "--list"]) == 0
    assert "request_fluid_box_1000m" in capsys.readouterr().out
    assert cli.main(["stress", "--case", "no_such_case"]) == 2
