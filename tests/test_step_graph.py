"""Captured fluid steps (sim/step_graph.py): replaying one captured step is bit-identical to
launching every kernel, and the graph path really runs (a count of replays, so a silent fallback
to direct launches fails the test)."""

import numpy as np
import pytest
import warp as wp

from hetfluid_ros.sim import step_graph
from hetfluid_ros.sim.scenes import load_scene
from hetfluid_ros.sim.world import World


def _run(monkeypatch, scene: str, frames: int, **params):
    replays = []
    real = wp.capture_launch
    monkeypatch.setattr(step_graph.wp, "capture_launch", lambda graph: (replays.append(1), real(graph)))
    world = World(load_scene(scene, params).finalize("cpu"))
    for _ in range(frames):
        world.step_frame()
    fields = (world.positions(), world.velocities(), world.densities(), world.pressures())
    return fields, len(replays), world.substeps_total


@pytest.mark.parametrize("extra", [{}, {"density_diffusion": 0.1}], ids=["kernel_sum", "continuity"])
def test_replayed_steps_equal_direct_launches(monkeypatch, extra):
    params = dict(spacing=0.025, **extra)
    direct, direct_replays, steps = _run(monkeypatch, "dam_break", 2, graph_capture="off", **params)
    graphed, replays, graphed_steps = _run(monkeypatch, "dam_break", 2, graph_capture="on", **params)
    assert direct_replays == 0
    assert replays == steps - 2 * 1  # every step but the first of each frame is a replay
    assert graphed_steps == steps
    for a, b in zip(direct, graphed):
        assert np.array_equal(a, b)


def test_dfsph_and_bodies_launch_directly(monkeypatch):
    _, replays, _ = _run(monkeypatch, "dam_break", 1, spacing=0.025, pressure_solver="dfsph")
    assert replays == 0  # its Jacobi loop reads the residual on the host: nothing to capture
    _, replays, _ = _run(monkeypatch, "floating_box", 1, spacing=0.04)
    assert replays == 0  # bodies: the active set changes every broad-phase window


def test_a_step_that_refuses_capture_runs_directly_with_a_warning(monkeypatch):
    ran = []

    class Refuses:
        def __init__(self, **kwargs):
            pass

        def __enter__(self):
            raise RuntimeError("not capturable here")

        def __exit__(self, *exc):
            return False

    monkeypatch.setattr(step_graph.wp, "ScopedCapture", Refuses)
    with pytest.warns(RuntimeWarning, match="graph capture failed"):
        ok = step_graph.run_steps(lambda: ran.append(1), 5, "cpu")
    assert not ok and len(ran) == 5  # nothing lost: every step ran
