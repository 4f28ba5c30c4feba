"""WCSPH against DFSPH on the Koshizuka & Oka dam break: run time against front error.

  python -m hetfluid_ros.bench.pressure_solvers [--quick] [--device D] [--json F]

Each row is one solver setting: front RMS error against KO96, substeps, mean dt, Jacobi
iterations per substep (DFSPH), and the process CPU time per simulated second (on the CPU
device Warp runs kernels on the calling thread, so CPU time is the wall time of an idle
machine and is not inflated by other load; on CUDA the wall time is reported as well).
"""

from __future__ import annotations

import argparse
import json
import math
import time

from .report import write_result
from .validate import DAM_A, G, case_dam_break

SETTINGS = {
    "wcsph": {"pressure_solver": "wcsph"},
    "dfsph": {"pressure_solver": "dfsph"},
    "dfsph_max_dt_frame": {"pressure_solver": "dfsph", "max_dt": 0.01},
    "dfsph_div_10pct": {"pressure_solver": "dfsph", "max_dt": 0.01, "dfsph_divergence_tolerance": 10.0},
    # SPlisHSPlasH-like stopping (0.1 % density; its divergence criterion, 0.1 % per substep, is
    # about 30-50 %/s here) and CFL 0.8 of dx
    "dfsph_fast": {"pressure_solver": "dfsph", "max_dt": 0.01, "dfsph_cfl": 0.8, "dfsph_density_tolerance": 0.1,
                   "dfsph_divergence_tolerance": 10.0},
}


def run_setting(overrides: dict, device: str = "cpu", quick: bool = True) -> dict:
    frames = []

    def on_frame(world, stats):
        frames.append((stats.dt, stats.substeps, world.last_frame_info()))

    c0, w0 = time.process_time(), time.perf_counter()
    r = case_dam_break(device, quick=quick, progress=False, overrides=overrides, on_frame=on_frame)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    sim_time = r["front"][-1][0] / math.sqrt(2 * G / DAM_A)
    substeps = sum(n for _, n, _ in frames)
    row = {"parameters": overrides, "particles": r["particles"], "front_rms_error_ko96": r["front_rms_error_ko96"],
           "fluid_escaped": r["fluid_escaped"], "substeps": substeps, "mean_dt": sim_time / substeps,
           "cpu_s_per_sim_s": cpu / sim_time, "wall_s_per_sim_s": wall / sim_time}
    if overrides.get("pressure_solver") == "dfsph":
        mean = lambda key: sum(info[key] * n for _, n, info in frames) / substeps  # noqa: E731
        row.update({"density_iterations": mean("dfsph_density_iterations"),
                    "divergence_iterations": mean("dfsph_divergence_iterations"),
                    "density_iterations_max": max(info["dfsph_density_iterations_max"] for *_, info in frames),
                    "divergence_iterations_max": max(info["dfsph_divergence_iterations_max"] for *_, info in frames),
                    "unconverged_substeps": sum(info["dfsph_density_unconverged"] + info["dfsph_divergence_unconverged"]
                                                for *_, info in frames),
                    "last_density_residual": frames[-1][2]["dfsph_density_residual"],
                    "last_divergence_residual": frames[-1][2]["dfsph_divergence_residual"]})
    return row


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="pressure_solvers", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--device", default="cpu")
    p.add_argument("--setting", action="append", choices=list(SETTINGS), help="default: all")
    p.add_argument("--json")
    args = p.parse_args(argv)
    rows = {}
    for name in args.setting or list(SETTINGS):
        rows[name] = run_setting(SETTINGS[name], args.device, args.quick)
        print(name, json.dumps({k: (round(v, 5) if isinstance(v, float) else v) for k, v in rows[name].items()}),
              flush=True)
    write_result(rows, args.json, echo=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
