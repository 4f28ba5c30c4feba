"""Stress suite: cases that push the solver where it tends to break, each held to a physics bound.

``hetfluid-bench stress [--case NAME] [--quick] [--device D] [--json F] [--markdown F] [--list]``

Every case (one function in :mod:`.stress_cases`) is registered in :data:`CASES` with a
description and its :class:`Bound`. A run reports, per case, the figures of
:mod:`.stress_cases` (NaN count, maximum speed, energy drift and growth, escaped or removed
particles, deepest body penetration, retries), the outcome and the wall time, and whether the
bound was met, with the reason. Outcomes:

- ``stable``: ran to the end, no dt-cut retry, every value finite
- ``recovered``: ran to the end with retries (the world rolled frames back and cut dt)
- ``clear error``: raised a ValueError or SimulationDiverged with a message (an intended refusal)
- ``FAIL``: crashed with any other exception, or ended with non-finite values
"""

from __future__ import annotations

import functools
import math
import os
import time
from dataclasses import dataclass, field
from typing import Callable

from ..sim.config import SolverConfig
from ..sim.scenes import BUILTIN_SCENES
from . import stress_cases as sc
from .stress_cases import ENERGY_TOLERANCE, Settings

RUNS = ("stable", "recovered")
OPS = {"<=": lambda a, b: a <= b, ">=": lambda a, b: a >= b}


@dataclass(frozen=True)
class Bound:
    """Allowed outcomes plus limits ``(figure, op, value)`` on the case's figures (op '<=' or '>=')."""

    outcomes: tuple = RUNS
    limits: tuple = ()

    def describe(self) -> str:
        parts = [f"outcome {' or '.join(self.outcomes)}"]
        parts += [f"{name} {op} {value:g}" for name, op, value in self.limits]
        return "; ".join(parts)

    def check(self, outcome: str, figures: dict) -> tuple[bool, str]:
        """(met, reason). A refused run ('clear error', where allowed) is not held to the figures it
        lacks; a figure that is None does not apply to the case (``escaped`` without a tank)."""
        if outcome not in self.outcomes:
            why = figures.get("error") or ("non-finite values" if figures.get("nan_count") else outcome)
            return False, f"outcome {outcome} not allowed ({why})"
        failed, met = [], []
        for name, op, value in self.limits:
            if name not in figures:
                if outcome != "clear error":
                    failed.append(f"{name} not measured")
                continue
            got = figures[name]
            if got is None:
                met.append(f"{name} n/a")
                continue
            if OPS[op](got, value):
                met.append(f"{name} {_num(got)} {op} {value:g}")
            else:
                failed.append(f"{name} {_num(got)}, bound {op} {value:g}")
        if failed:
            return False, "; ".join(failed)
        return True, "; ".join([f"outcome {outcome}"] + met)


@dataclass(frozen=True)
class StressCase:
    name: str
    group: str
    description: str
    run: Callable[[Settings], dict]
    bound: Bound = field(default_factory=Bound)


NO_NAN = ("nan_count", "<=", 0)
NO_ESCAPE = ("escaped", "<=", 0)
NO_GROWTH = ("energy_growth_rel", "<=", ENERGY_TOLERANCE)
R = 0.01  # [m] sphere radius of the body cases (spacing 0.02)


def no_penetration(radius: float = R) -> tuple:
    return ("penetration_m", "<=", radius)


def _case(name, group, description, run, outcomes=RUNS, *limits) -> StressCase:
    return StressCase(name, group, description, run, Bound(tuple(outcomes), tuple(limits)))


P = functools.partial
CASES_LIST = [
    # 1. resting tank
    _case("rest_tank_mu0.1", "rest", "hydrostatic tank at rest, viscosity 0.1 (default), 4 s (quick 1 s, dx 0.02)",
          P(sc.case_rest_tank, viscosity=0.1), RUNS, NO_NAN, NO_ESCAPE, NO_GROWTH),
    _case("rest_tank_mu0", "rest", "hydrostatic tank at rest, viscosity 0, 4 s (quick 1 s, dx 0.02)",
          P(sc.case_rest_tank, viscosity=0.0), RUNS, NO_NAN, NO_ESCAPE, NO_GROWTH),
    # 2. retry in a carving frame
    _case("retry_carve", "retry", "a body added inside the fluid; that frame's first attempt is forced to fail "
          "its runaway check: the retry must keep the carved fluid (not reset it to the origin) and end where "
          "an unforced frame ends",
          sc.case_retry_carve, ("recovered",), NO_NAN, ("attempts_in_carving_frame", ">=", 2),
          ("particles_at_origin", "<=", 0), ("deviation_from_unforced_dx", "<=", 0.5), NO_ESCAPE),
    # 3. fast but physical flows
    _case("free_fall_slab_2m", "fast_flow", "4 cm water slab dropped 2 m onto the floor of a closed tank",
          sc.case_free_fall_slab, ("stable",), NO_NAN, ("retries", "<=", 0), NO_ESCAPE, NO_GROWTH),
    _case("thrown_block_20", "fast_flow", "0.1 m water cube thrown at 20 m/s, free flight (faster than c0)",
          P(sc.case_thrown_block, speed=20.0), ("stable",), NO_NAN, ("retries", "<=", 0), NO_GROWTH,
          ("max_speed", "<=", 22.0)),
    # 4. walls hold
    _case("mueller_k3", "walls", "hydrostatic tank, Müller EOS k = 3 m²/s² (the default k): no leak, or refused",
          P(sc.case_mueller_low_k, k=3.0), RUNS + ("clear error",), NO_NAN, NO_ESCAPE),
    _case("mueller_k30", "walls", "hydrostatic tank, Müller EOS k = 30 m²/s²: no leak, or refused",
          P(sc.case_mueller_low_k, k=30.0), RUNS + ("clear error",), NO_NAN, NO_ESCAPE),
    _case("impact_half_c", "walls", "0.1 m water cube hits a closed tank's end wall at half the sound speed",
          sc.case_impact_half_c, RUNS, NO_NAN, NO_ESCAPE, NO_GROWTH),
    _case("heavy_body_on_fluid", "walls", "box of 10x water density laid on water in a closed tank",
          sc.case_heavy_body_on_fluid, RUNS, NO_NAN, NO_ESCAPE, NO_GROWTH, no_penetration()),
    _case("dam_break_explicit_euler", "walls", "dam break with the explicit Euler integrator",
          sc.case_dam_break_explicit, RUNS, NO_NAN, NO_ESCAPE, NO_GROWTH),
    # 5. bodies at speed (stress_rigid_cases; 'escaped' and 'energy_drift' as its docstrings define them)
    _case("box_floor_30", "bodies", "0.1 m box hits a floor at 30 m/s (quick: 0.05 s)",
          P(sc.case_rigid, case="case_floor_impact", speed=30.0, quick={"duration": 0.05}),
          RUNS, NO_NAN, ("escaped", "<=", 0), no_penetration(), ("energy_drift", "<=", ENERGY_TOLERANCE)),
    _case("box_floor_50", "bodies", "0.1 m box hits a floor at 50 m/s (quick: 0.05 s)",
          P(sc.case_rigid, case="case_floor_impact", speed=50.0, quick={"duration": 0.05}),
          RUNS, NO_NAN, ("escaped", "<=", 0), no_penetration(), ("energy_drift", "<=", ENERGY_TOLERANCE)),
    _case("ball_wall_50", "bodies", "3 cm ball into a 4 cm static wall at 50 m/s, no gravity (quick: 0.03 s)",
          P(sc.case_rigid, case="case_wall_impact", speed=50.0, quick={"duration": 0.03}),
          RUNS, NO_NAN, ("escaped", "<=", 0), no_penetration(), ("energy_drift", "<=", ENERGY_TOLERANCE)),
    _case("spawn_30mm_in_floor", "bodies", "0.1 m box spawned 30 mm into the floor: comes out, not launched "
          "(energy_drift = peak kinetic energy / m g depth; quick: 0.3 s)",
          P(sc.case_rigid, case="case_spawn_in_floor", depth=0.03, quick={"duration": 0.3}),
          RUNS, NO_NAN, ("escaped", "<=", 0), ("energy_drift", "<=", 1.0)),
    _case("overlap_10_bodies", "bodies", "10 boxes spawned within 5 cm of one point, no gravity: separate at most at "
          "max_separation_speed (energy_drift = peak kinetic energy / its allowance; quick: 4 boxes)",
          P(sc.case_rigid, case="case_overlapping_spawn", count=10, quick={"count": 4}),
          RUNS, NO_NAN, ("escaped", "<=", 0), ("max_speed", "<=", SolverConfig().max_separation_speed),
          ("energy_drift", "<=", 1.0)),
    _case("box_pile_343", "bodies", "7x7x7 boxes (6 cm) dropped into a tank, 2.5 s (quick: 2x2x2, 0.5 s)",
          P(sc.case_rigid, case="case_pile", quick={"side": 2, "duration": 0.5}),
          RUNS, NO_NAN, ("escaped", "<=", 0), no_penetration(), ("energy_drift", "<=", ENERGY_TOLERANCE),
          ("creep_after_sleep", "<=", 0.001)),
    # 6. far from the origin
    _case("far_1e4", "far", "dam break shifted by 1e4 m on every axis vs at the origin: front and energy "
          "during the surge",
          P(sc.case_far_from_origin, offset=1e4), RUNS, NO_NAN, NO_ESCAPE,
          ("front_error_vs_origin", "<=", 0.05), ("energy_error_vs_origin", "<=", 0.02)),
    _case("far_1e5", "far", "dam break shifted by 1e5 m on every axis vs at the origin: front and energy "
          "during the surge",
          P(sc.case_far_from_origin, offset=1e5), RUNS, NO_NAN, NO_ESCAPE,
          ("front_error_vs_origin", "<=", 0.05), ("energy_error_vs_origin", "<=", 0.02)),
    # 7. requests
    _case("request_fluid_box_1000m", "requests", "World.add_fluid_box of a 1000 m cube: refused, world unchanged",
          P(sc.case_huge_fluid_box, size=1000.0), ("clear error",), ("world_changed", "<=", 0), NO_NAN),
    # 8. extras
    _case("max_stable_cfl", "extra", "largest stable CFL per EOS/integrator pair, bisection on a small dam break "
          "(max_dt lifted): must reach the default cfl", sc.case_max_stable_cfl, RUNS,
          ("min_largest_stable_cfl", ">=", 0.4)),
    _case("body_into_fluid_20", "extra", "6 cm box shot into water at 20 m/s (closed tank)",
          P(sc.case_body_into_fluid, speed=20.0), RUNS, NO_NAN, NO_ESCAPE, no_penetration(), NO_GROWTH),
    _case("body_into_fluid_50", "extra", "6 cm box shot into water at 50 m/s (closed tank)",
          P(sc.case_body_into_fluid, speed=50.0), RUNS, NO_NAN, NO_ESCAPE, no_penetration(), NO_GROWTH),
    _case("ball_pile_1000", "extra", "1000 balls (2 cm) piling into a tank (quick: 125)", sc.case_ball_pile,
          RUNS, NO_NAN, no_penetration(), NO_GROWTH, ("bodies_outside", "<=", 0)),
    _case("soak_slosh", "extra", "sloshing tank, 125 particles, 100,000 substeps (quick: 3,000)", sc.case_soak_slosh,
          RUNS, NO_NAN, NO_ESCAPE, NO_GROWTH),
    _case("coincident_particles", "extra", "resting tank plus a particle exactly on top of another",
          sc.case_coincident_particles, RUNS, NO_NAN, NO_ESCAPE, ("coincident_pairs", ">=", 1),
          ("max_speed_over_c", "<=", 0.25)),
    _case("mass_ratio_1000", "extra", "heavy box on a 1000x lighter box on a floor",
          P(sc.case_mass_ratio, ratio=1000.0), RUNS, NO_NAN, ("gap_loss_m", "<=", 0.025), no_penetration(0.025),
          NO_GROWTH, ("max_speed", "<=", 1.0)),
    _case("degenerate_mesh", "extra", "mesh body with zero-area faces dropped on a floor: handled or refused",
          sc.case_degenerate_mesh, RUNS + ("clear error",), NO_NAN, no_penetration()),
] + [
    _case(f"rest_{name}", "builtin",
          f"built-in scene '{name}' with every default, 10 s (quick: coarser fluid, 1 s; teapot_rain 0.3 s, "
          "stack and momentum 0.5 s; many_bodies 1.5 s, quick 64 bodies for 0.05 s)",
          P(sc.case_builtin_rest, name=name), RUNS, NO_NAN, NO_ESCAPE, NO_GROWTH)
    for name in BUILTIN_SCENES
]
CASES = {c.name: c for c in CASES_LIST}


# -- running ---------------------------------------------------------------------------------------
def outcome_of(figures: dict) -> str:
    if "error" in figures:
        return "clear error" if figures.pop("clear", False) else "FAIL"
    if figures.get("nan_count"):
        return "FAIL"
    return "recovered" if figures.get("retries") else "stable"


def run_case(case: StressCase, settings: Settings) -> dict:
    t0 = time.perf_counter()
    try:
        figures = case.run(settings)
    except Exception as exc:  # noqa: BLE001 - a crashing case is a result (FAIL), not the end of the suite
        figures = sc.rejection(exc)
    wall = time.perf_counter() - t0
    outcome = outcome_of(figures)
    passed, reason = case.bound.check(outcome, figures)
    return {"group": case.group, "description": case.description, "bound": case.bound.describe(),
            "outcome": outcome, "pass": passed, "reason": reason, "wall_s": round(wall, 2), **figures}


def describe_device(device: str) -> str:
    import warp as wp

    d = wp.get_device(device)
    return f"{device} ({d.name}, {os.cpu_count()} host cores)" if d.is_cpu else f"{device} ({d.name})"


def run(names, device: str, quick: bool, progress: bool = True, echo=print, after_case=None) -> dict:
    """Run the named cases; returns the result dict that :func:`markdown` and the JSON writer take.

    ``after_case(result)``, if given, gets the result so far after every case (a long run can
    write its partial results as it goes).
    """
    result = {"suite": "stress", "device": device, "device_description": describe_device(device),
              "quick": bool(quick), "cases": {}}
    for name in names:
        settings = Settings(device, quick, progress, name)
        r = result["cases"][name] = run_case(CASES[name], settings)
        if echo:
            echo(f"{name}: {r['outcome']}, {'pass' if r['pass'] else 'FAIL'} ({r['reason']}) {r['wall_s']:.1f}s")
        failed = [n for n, r in result["cases"].items() if not r["pass"]]
        result["summary"] = {"cases": len(result["cases"]), "passed": len(result["cases"]) - len(failed),
                             "failed": failed}
        if after_case is not None:
            after_case(result)
    return result


# -- Markdown --------------------------------------------------------------------------------------
def _num(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool) or isinstance(v, int):
        return str(int(v))
    if not math.isfinite(v):
        return str(v)
    return f"{v:.3g}"


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def markdown(result: dict) -> str:
    mode = "quick" if result["quick"] else "default"
    lines = [f"Device: {result['device_description']}; {mode} resolution; "
             f"{result['summary']['passed']}/{result['summary']['cases']} cases within their bounds.", "",
             "| case | outcome | bound met | NaN | max speed [m/s] | energy drift [J] (rel) | energy growth (rel) "
             "| escaped / removed | deepest penetration [mm] | retries | wall [s] | reason |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in result["cases"].items():
        drift = ("–" if r.get("energy_drift_J") is None
                 else f"{_num(r['energy_drift_J'])} ({_num(r['energy_drift_rel'])})")
        pen = r.get("penetration_m")
        lines.append("| " + " | ".join(_cell(c) for c in (
            name, r["outcome"], "yes" if r["pass"] else "**no**", _num(r.get("nan_count")), _num(r.get("max_speed")),
            drift, _num(r.get("energy_growth_rel")), f"{_num(r.get('escaped'))} / {_num(r.get('removed'))}",
            "–" if pen is None else _num(1e3 * pen), _num(r.get("retries")), f"{r['wall_s']:.1f}",
            r["reason"])) + " |")
    lines += ["", "| case | description | bound |", "|---|---|---|"]
    lines += [f"| {name} | {_cell(r['description'])} | {_cell(r['bound'])} |" for name, r in result["cases"].items()]
    return "\n".join(lines) + "\n"
