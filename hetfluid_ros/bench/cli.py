"""hetfluid-bench: validation cases and throughput benchmarks.

  hetfluid-bench validate [--case NAME] [--device D] [--quick] [--set NAME=VALUE] [--json F]
  hetfluid-bench perf [--particles N] [--frames F] [--device D] [--compare-example] [--json F]
  hetfluid-bench stress [--case NAME] [--quick] [--device D] [--json F] [--markdown F] [--list]
  hetfluid-bench pareto [--case NAME] [--quick | --size S] [--device D] [--json F] [--out DIR] [--max-wall S]
  hetfluid-bench pareto --from-json CPU.json [--from-json GPU.json] [--out DIR]
  hetfluid-bench throughput [--particles N1,N2,...] [--device D] [--min-wall S] [--json F]
  hetfluid-bench paper [--device D] [--frames F] [--reps R] [--config CF,RB] [--quick] [--out DIR]
  hetfluid-bench many_bodies [--bodies N] [--device D] [--frames F] [--reps R] [--json F] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..sim.device import resolve_device
from .report import write_result


def _cases() -> dict:
    from . import validate

    cases = dict(validate.CASES)
    try:  # rigid-body cases live beside the fluid ones
        from . import validate_rigid

        cases.update(getattr(validate_rigid, "CASES", {}))
    except ImportError:
        pass
    return cases


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hetfluid-bench", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="suite", required=True)
    v = sub.add_parser("validate", help="run validation cases")
    v.add_argument("--case", action="append", help="case name (repeatable; default: all)")
    v.add_argument("--device", default="auto")
    v.add_argument("--quick", action="store_true", help="coarse resolution meant for CI")
    v.add_argument("--json", help="write the results to this file")
    v.add_argument("--plot", metavar="DIR", help="write PNG figures (front vs experiment, pressure profile) here")
    v.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="solver parameter for every case, e.g. pressure_solver=dfsph (repeatable; the value is "
                        "read as YAML); without --case, only the cases that take parameters run")
    f = sub.add_parser("perf", help="fluid-only particle-steps per second")
    f.add_argument("--particles", type=int, default=1_000_000)
    f.add_argument("--frames", type=int, default=20)
    f.add_argument("--device", default="auto")
    f.add_argument("--compare-example", action="store_true", help="also run Warp's example_sph")
    f.add_argument("--json")
    s = sub.add_parser("stress", help="stress cases, each held to a physics bound (docs/stress.md)")
    s.add_argument("--case", action="append", help="case name (repeatable; default: all; see --list)")
    s.add_argument("--quick", action="store_true", help="coarse and short, as the test suite runs it")
    s.add_argument("--device", default="auto")
    s.add_argument("--json", help="write the results to this file")
    s.add_argument("--markdown", help="write the table to this Markdown file")
    s.add_argument("--list", action="store_true", help="list the cases with their bounds and exit")
    r = sub.add_parser("pareto", help="run time against error: resolution ladder and one-factor sweeps per case")
    r.add_argument("--case", action="append", help="dam_break, hydrostatic, impact_pressure, floating_box, "
                                                   "restitution (repeatable; default: all)")
    r.add_argument("--quick", action="store_true", help="two resolutions and one factor, short runs (the test suite)")
    r.add_argument("--size", default="default", choices=("quick", "default", "fine"),
                   help="ladder size: default fits the 2-core CPU, fine is meant for a GPU")
    r.add_argument("--device", default="auto")
    r.add_argument("--json", help="write the results here (default: DIR/pareto_cpu|gpu.json with --out)")
    r.add_argument("--out", metavar="DIR", help="write one PNG per case here (error against cost, log-log)")
    r.add_argument("--max-wall", type=float, metavar="S", help="start no run after S seconds (the rest is listed)")
    r.add_argument("--update", action="store_true", help="rerun only the named cases in an existing --json "
                   "file (same size and device), keeping the others")
    r.add_argument("--from-json", action="append", metavar="F", help="no runs: draw saved results (--out DIR) and "
                   "print the error-budget table (a CPU and a GPU file: both costs)")
    from . import many_bodies_bench, paper, throughput

    throughput.add_arguments(sub.add_parser("throughput", help="fluid-only particle-steps/s over N, beside "
                                            "example_sph", description=throughput.__doc__,
                                            formatter_class=argparse.RawDescriptionHelpFormatter))
    paper.build_parser(sub.add_parser("paper", help="the paper's Tables 1-3 (teapot_rain, cpu / gpu_all / "
                                      "heterogeneous)", description=paper.__doc__,
                                      formatter_class=argparse.RawDescriptionHelpFormatter))
    many_bodies_bench.build_parser(sub.add_parser("many_bodies", help="heterogeneous against gpu_all on the "
                                                  "many_bodies scene (10,000 bodies, most flying free or asleep)",
                                                  description=many_bodies_bench.__doc__,
                                                  formatter_class=argparse.RawDescriptionHelpFormatter))
    return p


def _stress(args, device: str) -> int:
    from . import stress

    if args.list:
        for case in stress.CASES.values():
            print(f"{case.name:28s} {case.description}\n{'':28s} bound: {case.bound.describe()}")
        return 0
    names = args.case or list(stress.CASES)
    unknown = [n for n in names if n not in stress.CASES]
    if unknown:
        print(f"hetfluid-bench: error: unknown case {unknown[0]!r} (see --list)", file=sys.stderr)
        return 2
    print(f"stress on {stress.describe_device(device)}, {'quick' if args.quick else 'default'} resolution")

    def write(result: dict) -> None:  # after every case, so a long run keeps what it measured
        write_result(result, args.json, echo=False)
        if args.markdown:
            Path(args.markdown).parent.mkdir(parents=True, exist_ok=True)
            Path(args.markdown).write_text(stress.markdown(result))

    result = stress.run(names, device, args.quick, after_case=write)
    summary = result["summary"]
    print(f"{summary['passed']}/{summary['cases']} cases within their bounds"
          + (f"; failed: {', '.join(summary['failed'])}" if summary["failed"] else ""))
    return 0


def _parse_set(items: list[str]) -> dict:
    """``NAME=VALUE`` pairs (VALUE read as YAML) checked against the solver parameter table."""
    import yaml

    from ..sim.config import SolverConfig

    out = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name:
            raise ValueError(f"--set {item!r}: expected NAME=VALUE")
        value = yaml.safe_load(text)
        SolverConfig().set(name.strip(), value, "--set")  # ConfigError (a ValueError) names the field
        out[name.strip()] = value
    return out


def _takes_overrides(case) -> bool:
    import inspect

    return "overrides" in inspect.signature(case).parameters


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        device = resolve_device(args.device)
    except ValueError as exc:
        print(f"hetfluid-bench: error: {exc}", file=sys.stderr)
        return 2
    if args.suite == "stress":
        return _stress(args, device)
    if args.suite == "pareto":
        from . import pareto

        return pareto.main_args(args, device)
    if args.suite == "paper":
        from . import paper

        return paper.main_args(args)
    if args.suite == "many_bodies":
        from . import many_bodies_bench

        return many_bodies_bench.main_args(args)
    if args.suite == "throughput":
        from . import throughput

        return throughput.main_args(args)
    if args.suite == "validate":
        cases = _cases()
        try:
            overrides = _parse_set(args.set)
        except ValueError as exc:
            print(f"hetfluid-bench: error: {exc}", file=sys.stderr)
            return 2
        names = args.case or [n for n in cases if not overrides or _takes_overrides(cases[n])]
        unknown = [n for n in names if n not in cases]
        if unknown:
            print(f"hetfluid-bench: error: unknown case {unknown[0]!r} (known: {', '.join(cases)})", file=sys.stderr)
            return 2
        fixed = [n for n in names if overrides and not _takes_overrides(cases[n])]
        if fixed:
            print(f"hetfluid-bench: error: case {fixed[0]!r} takes no --set parameters", file=sys.stderr)
            return 2
        result = {"suite": "validate", "device": device, "quick": bool(args.quick), "cases": {}}
        if overrides:
            result["parameters"] = overrides
        for name in names:
            kwargs = {"overrides": overrides} if overrides else {}
            result["cases"][name] = cases[name](device=device, quick=args.quick, **kwargs)
            figures = {k: v for k, v in result["cases"][name].items() if not isinstance(v, list)}
            print(f"{name}: {json.dumps(figures)}")
        if args.plot:
            from .stress import describe_device
            from .validation_figures import plot_cases

            for path in plot_cases(result["cases"], args.plot, describe_device(device)):
                print(f"figure: {path}")
    else:
        from . import perf

        result = perf.run(args.particles, device, args.frames, args.compare_example)
    write_result(result, args.json, echo=args.suite == "perf")
    return 0


if __name__ == "__main__":
    sys.exit(main())
