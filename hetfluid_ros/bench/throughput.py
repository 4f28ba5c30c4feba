"""Fluid-only throughput over particle counts, beside Warp's example_sph at equal N, one process.

``hetfluid-bench throughput [--particles 1e4,3e4,...] [--device auto] [--min-wall 0.5] [--json F]``

Per N: our solver on a collapsing block in a tank (``perf.build_block``: dx 1 cm, boundary
samples included in the work but not in N) and example_sph rescaled to the same N, each after a
compiling warm-up frame, timed over whole frames until ``min_wall`` seconds have passed;
particle-steps/s, steps/s and the per-step latency (wall / steps: launch-bound at small N).
Our steps run as replays of a captured graph (``graph_capture``, sim/step_graph.py); up to
``DIRECT_MAX`` particles the same run with every kernel launched from Python is timed beside it.
"""

from __future__ import annotations

import argparse
import sys

import warp as wp

from ..sim.device import resolve_device
from .perf import measure_ours, measure_warp_example
from .report import write_result

DEFAULT_COUNTS = (10_000, 30_000, 100_000, 300_000, 1_000_000, 2_000_000, 4_000_000)
DIRECT_MAX = 100_000  # above this the launches are hidden behind the kernels: graphs change little


def run(device: str, counts=DEFAULT_COUNTS, min_wall: float = 0.5, example: bool = True, progress=print) -> dict:
    rows = []
    for n in counts:
        row = {"requested_particles": int(n), "ours": measure_ours(int(n), device, None, min_wall)}
        if n <= DIRECT_MAX:
            row["ours_direct"] = measure_ours(int(n), device, None, min_wall, graph_capture="off")
        if example:
            row["warp_example_sph"] = measure_warp_example(int(n), device, None, min_wall)
            ours, theirs = row["ours"], row["warp_example_sph"]
            row["ratio_vs_example"] = ours["particle_steps_per_s"] / theirs["particle_steps_per_s"]
            row["ratio_vs_example_cpu_s"] = ours["particle_steps_per_cpu_s"] / theirs["particle_steps_per_cpu_s"]
        rows.append(row)
        ours = row["ours"]
        progress(f"N={ours['fluid_particles']:>9,d}: {ours['particle_steps_per_s']:.3g} particle-steps/s "
                 f"({ours['particle_steps_per_cpu_s']:.3g} per process CPU s), {ours['step_latency_ms']:.3f} ms/step"
                 + (f" ({row['ours_direct']['step_latency_ms']:.3f} direct)" if "ours_direct" in row else "")
                 + (f", {row['ratio_vs_example']:.2f}x example_sph ({row['ratio_vs_example_cpu_s']:.2f}x per CPU s)"
                    if example else ""))
    return {"suite": "throughput", "device": str(wp.get_device(device)), "device_name": wp.get_device(device).name,
            "min_wall_s": min_wall, "rows": rows}


def markdown(result: dict) -> str:
    # on the CPU device the process CPU time is the idle machine's wall time: the figure to compare there
    cpu = result["device"] == "cpu"
    lines = [f"Fluid-only throughput on {result['device_name']}", "",
             "| N (ours) | particle-steps/s | ms/step | ms/step, no graph | N (example_sph) | particle-steps/s | "
             "ms/step | ratio |" + (" ours, per CPU s | example_sph, per CPU s | ratio (CPU s) |" if cpu else ""),
             "|---|---|---|---|---|---|---|---|" + ("---|---|---|" if cpu else "")]
    for r in result["rows"]:
        o, e, d = r["ours"], r.get("warp_example_sph"), r.get("ours_direct")
        direct = f"{d['step_latency_ms']:.3f}" if d else "-"
        line = (f"| {o['fluid_particles']:,} | {o['particle_steps_per_s']:.3g} | {o['step_latency_ms']:.3f} | "
                f"{direct} | " + (f"{e['fluid_particles']:,} | {e['particle_steps_per_s']:.3g} | "
                                  f"{e['step_latency_ms']:.3f} | {r['ratio_vs_example']:.2f} |" if e else "- | - | - | - |"))
        if cpu:
            theirs = f"{e['particle_steps_per_cpu_s']:.3g} | {r['ratio_vs_example_cpu_s']:.2f} |" if e else "- | - |"
            line += f" {o['particle_steps_per_cpu_s']:.3g} | {theirs}"
        lines.append(line)
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="hetfluid-bench throughput", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    return main_args(p.parse_args(argv))


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("--particles", default=",".join(str(n) for n in DEFAULT_COUNTS),
                   help="comma-separated particle counts (1e4 notation allowed)")
    p.add_argument("--device", default="auto")
    p.add_argument("--min-wall", type=float, default=0.5, help="timed seconds per measurement (whole frames)")
    p.add_argument("--no-example", action="store_true", help="ours only")
    p.add_argument("--json")
    return p


def main_args(args) -> int:
    device = resolve_device(args.device)
    counts = [int(float(v)) for v in args.particles.split(",") if v.strip()]
    result = run(device, counts, args.min_wall, not args.no_example, progress=lambda s: print(s, file=sys.stderr))
    print(markdown(result))
    write_result(result, args.json, echo=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
