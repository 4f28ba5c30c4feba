"""hetfluid-bench pareto at --quick size, the Pareto front rule, and both figure backends."""

import json

import numpy as np
import pytest

from hetfluid_ros.bench import figures, pareto
from hetfluid_ros.io.png import read_png, read_png_text


@pytest.fixture(scope="module")
def quick_sweep():
    # dam break at a/9 and a/12 plus cfl 0.8; the ball's bounce at t_c/28 and t_c/112 (about 9 s CPU)
    return pareto.run(["dam_break", "restitution"], "cpu", "quick", echo=lambda _: None, precompile=False)


def test_quick_sweep_shape_and_error_falls_with_resolution(quick_sweep):
    r = json.loads(json.dumps(quick_sweep))  # what --json writes
    assert r["suite"] == "pareto" and r["size"] == "quick" and "not the full product" in r["design"]
    assert r["machine"]["device"] == "cpu" and r["machine"]["host_cores"] >= 1
    for name in ("dam_break", "restitution"):
        runs = r["cases"][name]["runs"]
        ladder = [x for x in runs if x["factor"] == "resolution"]
        assert len(ladder) == 2, name
        for x in runs:
            assert x["sim_s"] > 0 and x["wall_s_per_sim_s"] > 0 and np.isfinite(x["error"])
            assert x["error"] == x["figures"][r["cases"][name]["error_figure"]]
        assert ladder[1]["error"] < ladder[0]["error"], name  # finer is more accurate
        assert ladder[1]["substeps"] > ladder[0]["substeps"], name  # ... and costs more steps
        cost = pareto.cost_key(r["machine"])  # CPU seconds on the CPU device
        front = sorted((x for x in runs if x["pareto"]), key=lambda x: x[cost])
        assert front and all(b["error"] < a["error"] for a, b in zip(front, front[1:]))  # dearer = better
        for x in runs:  # every run off the front is beaten by a cheaper, more accurate one
            assert x["pareto"] or any(f[cost] <= x[cost] and f["error"] <= x["error"] for f in front)
    dam = r["cases"]["dam_break"]["runs"]
    assert dam[1]["particles"] > dam[0]["particles"] and dam[2]["label"] == "cfl=0.8"


def test_a_case_not_yet_written_is_skipped_with_its_reason(monkeypatch):
    monkeypatch.setattr(pareto, "impact_module", lambda: None)
    r = pareto.run(["impact_pressure"], "cpu", "quick", echo=lambda _: None, precompile=False)
    assert "validate_impact" in r["cases"]["impact_pressure"]["skipped"] and "impact_pressure" not in pareto.sweeps()


def test_impact_pressure_sweep_when_the_case_exists():
    sweep = pareto.sweeps().get("impact_pressure")
    if pareto.impact_module() is None:
        pytest.skip("no validate_impact yet")
    assert len(sweep.levels["default"]) >= 4 and sweep.error == "max_peak_error"
    assert any(f == "density_diffusion" for f, _, _ in sweep.factors)  # delta-SPH on, where the solver has it


def test_pareto_front_keeps_only_undominated_points():
    pts = [(1.0, 0.5), (2.0, 0.6), (3.0, 0.2), (0.5, 0.9), (4.0, 0.2), (5.0, float("nan"))]
    assert pareto.pareto_front(pts) == [3, 0, 2]  # (2, 0.6) and (4, 0.2) are beaten by cheaper runs


def _synthetic_case():
    runs = [{"factor": "resolution", "label": f"dx=a/{n}", "level": f"dx=a/{n}", "overrides": {"spacing": 0.146 / n},
             "error": e, "cpu_s_per_sim_s": c, "wall_s_per_sim_s": 3 * c} for n, e, c in ((9, 0.06, 10.0), (12, 0.05, 30.0), (18, 0.033, 90.0))]
    runs.append({"factor": "cfl", "label": "cfl=0.8", "level": "dx=a/12", "overrides": {"cfl": 0.8},
                 "error": 0.055, "cpu_s_per_sim_s": 20.0, "wall_s_per_sim_s": 60.0})
    pareto.mark_front(runs, "cpu_s_per_sim_s")
    return {"error_label": "surge-front RMS error vs Koshizuka & Oka 1996 [-]", "centre": "dx=a/12", "runs": runs}


MACHINE = {"device": "cpu", "device_name": "CPU", "host_cpu": "x86", "host_cores": 2, "kind": "cpu"}


def test_figure_with_matplotlib_names_axes_units_and_every_series():
    plt = pytest.importorskip("matplotlib.pyplot")
    spec = pareto.figure("dam_break", _synthetic_case(), MACHINE, "default")
    fig = figures.draw_matplotlib(spec, figures.pyplot())
    ax = fig.axes[0]
    assert "CPU seconds per simulated second [s/s]" in ax.get_xlabel() and "Koshizuka" in ax.get_ylabel()
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    assert "dam_break" in ax.get_title() and "dx=a/9 .. dx=a/18" in ax.get_title() and "CPU" in ax.get_title()
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("resolution ladder" in t for t in legend) and any("cfl=0.8" in t for t in legend)
    assert any("Pareto front" in t for t in legend)
    plt.close(fig)


def test_figure_without_matplotlib_falls_back_to_the_builtin_plotter(tmp_path, monkeypatch):
    monkeypatch.setenv("HETFLUID_NO_MATPLOTLIB", "1")
    assert figures.pyplot() is None
    path = tmp_path / "f.png"
    assert pareto.figure("dam_break", _synthetic_case(), MACHINE, "default").save(path) == "builtin"
    img = read_png(path)
    assert img.shape == (420, 640, 3) and (img != 255).any(axis=2).mean() > 0.01  # something drawn
    text = read_png_text(path)
    assert "dam_break" in text["Title"] and "Pareto front" in text["Description"] and "[s/s]" in text["Comment"]


def test_budget_table_picks_the_cheapest_run_within_each_budget_and_its_gpu_twin():
    cpu = {"machine": MACHINE, "cases": {"dam_break": _synthetic_case()}}
    gpu_case = _synthetic_case()
    for run in gpu_case["runs"]:
        run["wall_s_per_sim_s"] = run["cpu_s_per_sim_s"] / 10
    gpu = {"machine": {**MACHINE, "kind": "gpu"}, "cases": {"dam_break": gpu_case}}
    rows = pareto.budget_table(cpu, gpu, {"dam_break": (0.056, 0.04, 0.01)}).splitlines()[2:]
    assert "| dx=a/12, cfl=0.8 |" in rows[0] and "| 20 (60) | 2 |" in rows[0]  # cheaper than a/12 at 0.05
    assert "| dx=a/18 |" in rows[1] and "| 90 (270) | 9 |" in rows[1]
    assert "no run within it" in rows[2]
