"""Run time against error: a resolution ladder and one-factor-at-a-time sweeps per validation case.

``hetfluid-bench pareto`` runs each case (dam_break, hydrostatic, impact_pressure, floating_box,
restitution) through its public validation function with solver overrides, so the cases' own
figures flow in. The design, said in the output: a ladder of at least four resolutions
(two with ``--quick``), and at one rung of it (the centre) every other factor changed alone:
CFL number, EOS (Tait/Müller), integrator, viscosity, pressure solver, coupling (boundary/dem,
where there are bodies) and density diffusion (where the solver has it). The full product is
not run: on the 2-core CPU it would take hours.

Each run records the case's figures, its error figure, the simulated seconds and substeps of every
World it stepped, and wall and process-CPU seconds per simulated second on the device used
(kernels compiled beforehand, not timed). The Pareto front is the set of runs that no cheaper run
beats on error.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
import os
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..sim.world import World
from .report import write_result

G = 9.81
SIZES = ("quick", "default", "fine")


@dataclass
class Sweep:
    """One case's sweep: ladder levels per size (label, overrides), the rung where factors vary,
    and the run function ``run(device, overrides, size) -> figures``."""

    name: str
    run: object
    error: str  # the figure on the y axis
    error_label: str  # its axis title, with the reference it is measured against
    levels: dict  # size -> [(label, overrides)]
    centre: dict  # size -> index of the rung where the factors vary
    factors: list = field(default_factory=list)  # [(factor, label, overrides)]
    quick_factors: int = 1  # --quick keeps only the first n factors (at the coarse rung)
    note: str = ""


# -- the cases, through their public functions ----------------------------------------------------
def case_progress() -> bool:
    """The cases' own frame-by-frame progress line, on a terminal only (a log keeps one line per run)."""
    return sys.stderr.isatty()


def _accepted(func, **kwargs) -> dict:
    params = inspect.signature(func).parameters
    return {k: v for k, v in kwargs.items() if k in params}


def run_dam_break(device: str, overrides: dict, size: str) -> dict:
    from .validate import case_dam_break

    return case_dam_break(device, quick=True, progress=case_progress(), overrides=overrides)


def run_hydrostatic(device: str, overrides: dict, size: str) -> dict:
    """One settled column (the case runs Tait and Müller; here the EOS is a factor): its figures
    against the exact column of its own EOS, so one error figure compares both."""
    from .validate import hydrostatic_figures, run_column

    overrides = dict(overrides)
    eos = overrides.pop("eos", "tait")  # run_column picks the Müller stiffness for the column
    world, tank = run_column(device, True, eos, progress=case_progress(), overrides=overrides)
    return hydrostatic_figures(world, tank)


def run_floating_box(device: str, overrides: dict, size: str) -> dict:
    from .validate_rigid import floating_draft

    overrides = dict(overrides)
    coupling = overrides.pop("coupling", "boundary")
    duration = 1.0 if size == "quick" else 2.0
    return floating_draft(device, True, coupling, duration=duration, overrides=overrides)


def run_restitution(device: str, overrides: dict, size: str) -> dict:
    from .validate_rigid import bounce_once

    r = bounce_once(device, overrides.get("impact_speed", 1.0), overrides["steps_per_contact"])
    r["restitution_error"] = abs(r["e"] - r["e_target"]) / r["e_target"]
    r["contact_time_error"] = abs(r["t_c"] - r["t_c_target"]) / r["t_c_target"]
    return r


def impact_module():
    """bench/validate_impact.py (the Lobovsky 2014 tank, issue 8), or None before it exists."""
    try:
        from . import validate_impact
    except ImportError:
        return None
    return validate_impact


def run_impact_pressure(device: str, overrides: dict, size: str) -> dict:
    case = impact_module().case_impact_pressure
    r = case(**_accepted(case, device=device, quick=True, progress=case_progress(), overrides=overrides))
    figures = {k: v for k, v in r.items() if not isinstance(v, (dict, list))}
    for sensor, values in sorted(r.get("sensors", {}).items()):  # P1_peak_error, ...
        figures.update({f"{sensor}_{k}": v for k, v in values.items() if isinstance(v, (int, float))})
    return figures


# -- factors ----------------------------------------------------------------------------------------
def density_diffusion_factors() -> list:
    """Density diffusion on/off, if the solver has it (a field named density_diffusion*)."""
    from ..sim.config import SolverConfig

    out = []
    for f in dataclasses.fields(SolverConfig):
        if not f.name.startswith("density_diffusion"):
            continue
        default, choices = f.default, f.metadata.get("choices")
        if choices:
            out += [(f.name, f"{f.name}={c}", {f.name: c}) for c in choices if c != default]
        elif isinstance(default, bool):
            out.append((f.name, f"{f.name}={not default}", {f.name: not default}))
        elif isinstance(default, (int, float)):
            value = 0.1 if default == 0 else 0.0  # delta-SPH's usual 0.1, or off
            out.append((f.name, f"{f.name}={value:g}", {f.name: value}))
        break  # one switch: the first field (its companions, e.g. a coefficient, keep their defaults)
    return out


def fluid_factors(viscosity: float, fluid_height: float | None) -> list:
    """CFL, EOS, integrator, viscosity, pressure solver and density diffusion, each changed alone.
    The Müller stiffness gives the sound speed of the Tait rule, k = (10 sqrt(g H))^2."""
    mueller = {"eos": "mueller"}
    if fluid_height is not None:
        mueller["mueller_stiffness"] = round(100.0 * G * fluid_height, 1)
    return ([("cfl", "cfl=0.8", {"cfl": 0.8}), ("cfl", "cfl=0.2", {"cfl": 0.2}), ("cfl", "cfl=0.6", {"cfl": 0.6}),
             ("eos", "eos=mueller", mueller),
             ("integrator", "integrator=explicit_euler", {"integrator": "explicit_euler"}),
             ("viscosity", f"viscosity={0.2 * viscosity:g}", {"viscosity": round(0.2 * viscosity, 6)}),
             ("viscosity", f"viscosity={2 * viscosity:g}", {"viscosity": 2 * viscosity}),
             ("pressure_solver", "pressure_solver=dfsph", {"pressure_solver": "dfsph"})]
            + density_diffusion_factors())


def sweeps() -> dict:
    a = 0.146  # Koshizuka & Oka column width: spacings a/n with n a multiple of 3 fill the slab exactly
    dam = {"quick": [9, 12], "default": [9, 12, 15, 18], "fine": [12, 18, 24, 36]}  # exact a/n: a rounded spacing can lose a lattice column
    hyd = {"quick": [5, 6], "default": [5, 6, 8, 10], "fine": [6, 10, 15, 20]}  # 0.1 m column: dx = 0.1/n
    flo = {"quick": [0.04, 0.03], "default": [0.04, 0.03, 0.024, 0.02], "fine": [0.03, 0.02, 0.015, 0.01]}
    rst = {"quick": [28, 112], "default": [28, 56, 112, 224], "fine": [28, 56, 112, 224]}
    out = {
        "dam_break": Sweep(
            "dam_break", run_dam_break, "front_rms_error_ko96", "front RMS error vs Koshizuka & Oka 1996 [-]",
            {s: [(f"dx=a/{n}", {"spacing": a / n}) for n in v] for s, v in dam.items()},
            {"quick": 0, "default": 1, "fine": 1}, fluid_factors(0.5, 2 * a)),
        "hydrostatic": Sweep(
            "hydrostatic", run_hydrostatic, "pressure_error_mean",
            "mean layer pressure error vs exact column [-]",
            {s: [(f"dx={0.1 / n:.4g} m", {"spacing": 0.1 / n}) for n in v] for s, v in hyd.items()},
            {"quick": 0, "default": 1, "fine": 1}, fluid_factors(1.0, None),
            note="eos=mueller takes the Müller stiffness of validate.run_column"),
        "floating_box": Sweep(
            "floating_box", run_floating_box, "draft_error", "draft error vs Archimedes s*H [-]",
            {s: [(f"dx={d:g} m", {"spacing": d}) for d in v] for s, v in flo.items()},
            {"quick": 0, "default": 1, "fine": 1},
            [("coupling", "coupling=dem", {"coupling": "dem"})] + fluid_factors(1.0, 0.12)),
        "restitution": Sweep(
            "restitution", run_restitution, "restitution_error",
            "restitution error vs e = 0.5 (ball, 1 m/s) [-]",
            {s: [(f"dt=t_c/{n}", {"steps_per_contact": n}) for n in v] for s, v in rst.items()},
            {"quick": 0, "default": 0, "fine": 0}, [],
            note="no fluid: CFL, EOS, integrator, viscosity, coupling and density diffusion do not apply"),
    }
    impact = impact_module()
    if impact is not None:  # spacings H/n of the water column height H
        fractions = {"quick": [10, 15], "default": [10, 12, 15, 20], "fine": [15, 30, 45, 60]}
        out["impact_pressure"] = Sweep(
            "impact_pressure", run_impact_pressure, "max_peak_error",
            "first-peak error vs Lobovsky 2014, worst sensor [-]",
            {s: [(f"dx=H/{n}", {"spacing": impact.H / n}) for n in v] for s, v in fractions.items()},
            {"quick": 0, "default": 1, "fine": 1}, fluid_factors(0.5, impact.H))
    return out


CASE_ORDER = ("dam_break", "hydrostatic", "impact_pressure", "floating_box", "restitution")


def missing_reason(name: str) -> str | None:
    """Why a known case cannot run yet (None if it can)."""
    if name == "impact_pressure" and impact_module() is None:
        return ("skipped: no impact_pressure validation case yet (bench/validate_impact.py, issue 8: the "
                "Lobovsky 2014 tank); it joins the sweep as soon as it exists")
    return None


# -- measuring ---------------------------------------------------------------------------------------
class SimClock:
    """Simulated seconds, substeps and fluid particles of every World stepped inside the block
    (World.step_frame is wrapped for the block's duration only)."""

    def __enter__(self):
        self.worlds = {}
        self._original = original = World.step_frame
        worlds = self.worlds

        def step_frame(world, *args, **kwargs):
            stats = original(world, *args, **kwargs)
            worlds[id(world)] = (world, world.time, world.substeps_total)
            return stats

        World.step_frame = step_frame
        return self

    def __exit__(self, *exc):
        World.step_frame = self._original

    @property
    def sim_time(self) -> float:
        return float(sum(t for _, t, _ in self.worlds.values()))

    @property
    def substeps(self) -> int:
        return int(sum(n for _, _, n in self.worlds.values()))

    @property
    def particles(self) -> int:
        return max((w.model.fluid_count for w, _, _ in self.worlds.values()), default=0)


def measure(sweep: Sweep, device: str, overrides: dict, size: str) -> dict:
    with SimClock() as clock:
        c0, w0 = time.process_time(), time.perf_counter()
        figures = sweep.run(device, dict(overrides), size)
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    scalars = {k: v for k, v in figures.items() if isinstance(v, (int, float, str, bool)) or v is None}
    sim = clock.sim_time
    return {"figures": scalars, "error": float(figures[sweep.error]), "sim_s": sim, "wall_s": wall, "cpu_s": cpu,
            "wall_s_per_sim_s": wall / sim if sim else float("nan"),
            "cpu_s_per_sim_s": cpu / sim if sim else float("nan"),
            "substeps": clock.substeps, "particles": clock.particles}


def plan(sweep: Sweep, size: str) -> list[dict]:
    """The runs of one case: the ladder, then each factor at the centre rung."""
    levels = sweep.levels[size]
    centre_label, centre = levels[sweep.centre[size]]
    runs = [{"factor": "resolution", "label": label, "level": label, "overrides": dict(o)} for label, o in levels]
    factors = sweep.factors[:sweep.quick_factors] if size == "quick" else sweep.factors
    runs += [{"factor": factor, "label": label, "level": centre_label, "overrides": {**centre, **o}}
             for factor, label, o in factors]
    return runs


def pareto_front(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the (cost, error) points that no other point beats on both: sorted by cost,
    each one more accurate than every cheaper one (non-finite points never count; an error equal
    to a cheaper run's within rounding, 1e-9 relative, is no improvement)."""
    order = sorted((i for i, (c, e) in enumerate(points) if math.isfinite(c) and math.isfinite(e)),
                   key=lambda i: (points[i][0], points[i][1]))
    front, best = [], math.inf
    for i in order:
        if points[i][1] < best * (1.0 - 1e-9):
            front.append(i)
            best = points[i][1]
    return front


def describe_machine(device: str) -> dict:
    import warp as wp

    d = wp.get_device(device)
    cpu_model = platform.processor() or platform.machine()
    try:
        cpu_model = next(line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                         if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {"device": device, "device_name": d.name, "host_cpu": cpu_model, "host_cores": os.cpu_count(),
            "kind": "cpu" if d.is_cpu else "gpu",
            "load_average_at_start": [round(x, 2) for x in os.getloadavg()]}


def compile_kernels(device: str) -> float:
    """Load every Warp module the cases use before timing anything; returns the seconds it took."""
    import warp as wp

    from .. import sim

    t0 = time.perf_counter()
    wp.load_module(sim, device=device, recursive=True)
    return time.perf_counter() - t0


def run(names, device: str, size: str = "default", max_wall: float | None = None, echo=None,
        after_run=None, precompile: bool = True) -> dict:
    """Sweep the named cases; ``after_run(result)`` sees the result after every run. ``precompile``
    loads every kernel before the clock starts (off only where no timing is read, as in the tests)."""
    echo = echo or (lambda text: print(text, file=sys.stderr, flush=True))
    table = sweeps()
    result = {"suite": "pareto", "size": size, "machine": describe_machine(device),
              "design": ("one factor at a time around the centre rung of a resolution ladder "
                         f"({'2' if size == 'quick' else 'at least 4'} levels); not the full product"),
              "cost": "wall (and process CPU) seconds per simulated second, kernels compiled beforehand",
              "compile_s": compile_kernels(device) if precompile else None, "cases": {}, "not_run": []}
    todo = []
    for name in names:
        reason = missing_reason(name)
        if reason:
            result["cases"][name] = {"skipped": reason}
            echo(f"{name}: {reason}")
            continue
        sweep = table[name]
        result["cases"][name] = {"error_figure": sweep.error, "error_label": sweep.error_label,
                                 "centre": sweep.levels[size][sweep.centre[size]][0], "note": sweep.note,
                                 "measured": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "runs": []}
        todo += [(name, r) for r in plan(sweep, size)]
    # every case's ladder first, then the factors: a --max-wall cut leaves each case its front
    todo.sort(key=lambda item: item[1]["factor"] != "resolution")
    t0 = time.perf_counter()
    for k, (name, spec) in enumerate(todo, 1):
        elapsed = time.perf_counter() - t0
        if max_wall is not None and elapsed > max_wall:
            result["not_run"] += [f"{n}: {s['label']}" for n, s in todo[k - 1:]]
            echo(f"stopping: {elapsed:.0f} s past --max-wall {max_wall:g}; {len(todo) - k + 1} runs not run")
            break
        echo(f"[{k}/{len(todo)} {elapsed:6.0f} s] {name} {spec['label']} ({spec['level']}) ...")
        try:
            row = {**spec, **measure(table[name], device, spec["overrides"], size)}
        except Exception as exc:  # a setting that diverges or is refused is a result too
            row = {**spec, "failed": f"{type(exc).__name__}: {exc}".splitlines()[0][:300]}
            echo(f"    failed: {row['failed']}")
        else:
            echo(f"    error {row['error']:.4g}, {row['wall_s_per_sim_s']:.3g} wall-s/sim-s "
                 f"({row['cpu_s_per_sim_s']:.3g} CPU-s/sim-s), {row['particles']} particles, {row['wall_s']:.1f} s")
        runs = result["cases"][name]["runs"]
        runs.append(row)
        mark_front(runs, cost_key(result["machine"]))
        if after_run is not None:
            after_run(result)
    result["machine"]["load_average_at_end"] = [round(x, 2) for x in os.getloadavg()]
    return result


def cost_key(machine: dict) -> str:
    """The cost the front is drawn on: wall seconds on a GPU; process CPU seconds on the CPU device,
    where Warp runs kernels on the calling thread, so CPU time is the wall time of an idle machine
    (the shared 2-core machine's wall time is mostly waiting; the JSON keeps both)."""
    return "cpu_s_per_sim_s" if machine["kind"] == "cpu" else "wall_s_per_sim_s"


COST_LABELS = {"cpu_s_per_sim_s": "cost: process CPU seconds per simulated second [s/s]",
               "wall_s_per_sim_s": "cost: wall seconds per simulated second [s/s]"}


def mark_front(runs: list[dict], key: str = "wall_s_per_sim_s") -> None:
    pts = [(r.get(key, math.nan), r.get("error", math.nan)) for r in runs]
    front = set(pareto_front(pts))
    for i, r in enumerate(runs):
        r["pareto"] = i in front


# -- figures and tables ---------------------------------------------------------------------------------
MARKERS = {"cfl": "s", "eos": "D", "integrator": "v", "viscosity": "^", "pressure_solver": "P", "coupling": "X"}


def figure(name: str, case: dict, machine: dict, size: str):
    from .figures import Figure

    key = cost_key(machine)
    mark_front(case["runs"], key)  # saved results may carry a front on another cost
    runs = [r for r in case["runs"] if "error" in r]
    ladder = [r for r in runs if r["factor"] == "resolution"]
    where = f"{machine['device']} ({machine['device_name']})" if machine["kind"] == "gpu" else \
        f"CPU ({machine['host_cpu']}, {machine['host_cores']} cores, shared)"
    levels = f"{ladder[0]['level']} .. {ladder[-1]['level']}" if ladder else ""
    factors = f", factors at {case['centre']}" if any(r["factor"] != "resolution" for r in runs) else ""
    fig = Figure(f"{name}: error against cost, resolution {levels}{factors}\n"
                 f"device {where}, sweep size '{size}'", COST_LABELS[key], case["error_label"], log=True,
                 note="one factor at a time around the centre rung; circled: Pareto front "
                      "(no cheaper run is more accurate). Source: hetfluid-bench pareto"
                      + (f". {case['note']}" if case.get("note") else ""))
    if ladder:
        fig.line([r[key] for r in ladder], [r["error"] for r in ladder],
                 "simulation, resolution ladder (other settings at their defaults)", color="tab:blue",
                 annotations=[r["level"] for r in ladder])
    for r in runs:
        if r["factor"] != "resolution":
            fig.markers([r[key]], [r["error"]], f"simulation, {r['label']} at {r['level']}",
                        marker=MARKERS.get(r["factor"], "*"))
    front = sorted((r for r in runs if r.get("pareto")), key=lambda r: r[key])
    if front:
        fig.front([r[key] for r in front], [r["error"] for r in front],
                  "Pareto front (no cheaper run is more accurate)")
    return fig


def write_figures(result: dict, folder) -> list[str]:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    tag = "cpu" if result["machine"]["kind"] == "cpu" else "gpu"
    written = []
    for name, case in result["cases"].items():
        if not any("error" in r for r in case.get("runs", [])):
            continue
        path = folder / f"pareto_{name}_{tag}.png"
        figure(name, case, result["machine"], result["size"]).save(path)
        written.append(str(path))
    return written


def cheapest_within(case: dict, budget: float, key: str) -> dict | None:
    ok = [r for r in case.get("runs", []) if "error" in r and r["error"] <= budget]
    return min(ok, key=lambda r: r[key]) if ok else None


def budget_table(cpu: dict, gpu: dict | None, budgets: dict) -> str:
    """Markdown: for each case and error budget, the cheapest setting measured on the CPU and the
    cost of the same setting on the GPU (where the GPU sweep ran it)."""
    key = cost_key(cpu["machine"])
    lines = ["| case | error budget | cheapest settings within it | error | CPU s per sim s (wall, busy) "
             "| GPU wall s per sim s |", "|---|---|---|---|---|---|"]
    for name, values in budgets.items():
        case = cpu["cases"].get(name, {})
        if "runs" not in case:
            continue
        for budget in values:
            best = cheapest_within(case, budget, key)
            if best is None:
                lines.append(f"| {name} | {budget:g} | no run within it | | | |")
                continue
            settings = best["level"] if best["factor"] == "resolution" else f"{best['level']}, {best['label']}"
            gpu_cost = ""
            if gpu is not None:
                twin = next((r for r in gpu["cases"].get(name, {}).get("runs", [])
                             if r.get("overrides") == best["overrides"] and "error" in r), None)
                gpu_cost = f"{twin['wall_s_per_sim_s']:.3g}" if twin else "not in the GPU sweep"
            lines.append(f"| {name} | {budget:g} | {settings} | {best['error']:.3g} | "
                         f"{best[key]:.3g} ({best['wall_s_per_sim_s']:.3g}) | {gpu_cost} |")
    return "\n".join(lines)


def replot(paths: list[str], folder: str | None, budgets: dict = None) -> int:
    """``--from-json CPU.json [GPU.json]``: figures of saved results and the error-budget table."""
    results = [json.loads(Path(p).read_text()) for p in paths]
    if folder:
        for result in results:
            for path in write_figures(result, folder):
                print(f"figure: {path}")
    cpu = next((r for r in results if r["machine"]["kind"] == "cpu"), results[0])
    gpu = next((r for r in results if r["machine"]["kind"] == "gpu"), None)
    print(budget_table(cpu, gpu, budgets or BUDGETS))
    return 0


# error budgets of the README table: a loose and a tight one per case (fractions)
BUDGETS = {"dam_break": (0.05, 0.04), "hydrostatic": (0.05, 0.03), "impact_pressure": (0.5, 0.25),
           "floating_box": (0.10, 0.03), "restitution": (0.03, 1e-4)}


def main_args(args, device: str) -> int:
    """``hetfluid-bench pareto`` (called by bench/cli.py)."""
    if args.from_json:
        return replot(args.from_json, args.out)
    names = args.case or list(CASE_ORDER)
    unknown = [n for n in names if n not in CASE_ORDER]
    if unknown:
        print(f"hetfluid-bench: error: unknown case {unknown[0]!r} (known: {', '.join(CASE_ORDER)})", file=sys.stderr)
        return 2
    size = "quick" if args.quick else args.size
    json_path = args.json or (str(Path(args.out) / f"pareto_{'cpu' if device == 'cpu' else 'gpu'}.json")
                              if args.out else None)
    earlier = None
    if args.update:
        if not (json_path and Path(json_path).is_file()):
            print("hetfluid-bench: error: --update needs an existing --json file", file=sys.stderr)
            return 2
        earlier = json.loads(Path(json_path).read_text())
        if earlier.get("size") != size or earlier["machine"]["device"] != device:
            print(f"hetfluid-bench: error: {json_path} holds size {earlier.get('size')!r} on "
                  f"{earlier['machine']['device']}, not {size!r} on {device}", file=sys.stderr)
            return 2

    def merged(r: dict) -> dict:  # --update: the earlier file's other cases kept as they were
        if earlier is None:
            return r
        cases = {**earlier["cases"], **r["cases"]}
        return {**r, "cases": {n: cases[n] for n in CASE_ORDER if n in cases}}

    result = run(names, device, size, args.max_wall,
                 after_run=lambda r: write_result(merged(r), json_path, echo=False))
    result = merged(result)
    write_result(result, json_path, echo=False)
    print(result["design"])
    for name, case in result["cases"].items():
        if "skipped" in case:
            print(f"{name}: {case['skipped']}")
            continue
        for r in case["runs"]:
            if "error" in r:
                print(f"{name:14s} {r['label']:30s} error {r['error']:.4g}  {r['wall_s_per_sim_s']:9.3g} wall-s/sim-s "
                      f"{r['cpu_s_per_sim_s']:9.3g} CPU-s/sim-s{'  front' if r['pareto'] else ''}")
            else:
                print(f"{name:14s} {r['label']:30s} {r.get('failed', '')}")
    if args.out:
        for path in write_figures(result, args.out):
            print(f"figure: {path}")
    if json_path:
        print(f"json: {json_path}")
    return 0
