"""hetfluid-bench paper --quick: the tables' shape, the speed-up columns, and equal trajectories."""

import json

import numpy as np

from hetfluid_ros.bench import paper


def test_quick_paper_tables(tmp_path):
    result = paper.run("cpu", frames=1, reps=1, configs=paper.QUICK_CONFIGS, max_warmup=paper.QUICK_MAX_WARMUP,
                       progress=lambda s: None)
    (row,) = result["configs"]
    assert (row["fluid"], row["bodies"]) == paper.QUICK_CONFIGS[0]
    assert set(row["modes"]) == set(paper.MODES)
    for mode, r in row["modes"].items():
        assert r["fluid_particles"] == 512 and r["steps"] > 0 and r["rigid_particles"] > 8
        assert 0 < r["fps"] < r["ips"]  # FPS adds the frame's output to one iteration
        assert r["output_bytes"] >= 20 * 512
    ips = {m: r["ips"] for m, r in row["modes"].items()}
    assert np.isclose(row["speedup_het_over_gpu"], ips["heterogeneous"] / ips["gpu_all"])
    assert np.isclose(row["speedup_gpu_over_cpu"], ips["gpu_all"] / ips["cpu"])
    assert row["max_pose_difference_m"] == 0.0  # the modes give bit-identical trajectories on the CPU device
    json_path, md_path, png_path = paper.write_outputs(result, tmp_path)
    assert json.loads(json_path.read_text())["configs"][0]["fluid"] == 512
    text = md_path.read_text()
    for title in ("Table 1", "Table 2", "Table 3"):
        assert title in text
    assert "| 512 | 8 |" in text and png_path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_paper_figures_are_the_papers():
    # Table 3's speed-ups are Table 2's IPS over Table 1's GPU IPS (to the paper's rounding)
    for key, speedup in paper.PAPER_TABLE3.items():
        assert abs(paper.PAPER_TABLE2[key][3] / paper.PAPER_TABLE1[key][1] - speedup) < 0.06
    assert paper.teapot_rain(8192, 400).bodies.__len__() == 400


def test_results_split_by_mode_merge_into_one_table():
    def result(modes, diff=None):
        row = {"fluid": 4096, "bodies": 200, "modes": {m: {"ips": ips} for m, ips in modes.items()}}
        if diff is not None:
            row["max_pose_difference_m"] = diff
        return {"device_name": "card", "cpu_name": "cpu", "frames": 2, "cpu_frames": 1, "reps": 3, "cpu_jobs": 12,
                "configs": [row]}

    merged = paper.merge_results([result({"gpu_all": 400.0, "heterogeneous": 1000.0}, 1e-12), result({"cpu": 8.0})])
    (row,) = merged["configs"]
    assert sorted(row["modes"]) == ["cpu", "gpu_all", "heterogeneous"] and row["max_pose_difference_m"] == 1e-12
    assert row["speedup_het_over_gpu"] == 2.5 and row["speedup_gpu_over_cpu"] == 50.0
