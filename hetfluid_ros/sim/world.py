"""The step: adaptive substeps per output frame, with divergence detection and dt-cut retries."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import warp as wp

from .boundary import compute_boundary_forces
from .fluid import FluidSolver
from .model import Model
from .state import State


class SimulationDiverged(RuntimeError):
    """The step kept producing NaN/inf or runaway speeds even after repeated dt cuts."""


@dataclass
class FrameStats:
    frame: int
    time: float  # simulated time at the end of the frame [s]
    substeps: int
    dt: float  # substep used [s]
    retries: int
    max_speed: float  # [m/s]
    wall_s: float


class World:
    """Owns one model's state and solver and advances it frame by frame.

    The substep follows the CFL (sound speed plus flow speed), viscous and force limits,
    evaluated from the previous frame's maxima (one small device->host copy per frame). A frame
    that produces a non-finite value or a speed above ``model.max_speed`` is rolled back and
    retried with half the time step; after ``max_retries`` cuts it raises SimulationDiverged.
    """

    max_retries = 8

    def __init__(self, model: Model):
        self.model = model
        self.solver = FluidSolver(model)
        self.state = model.state()
        self._snapshot = State(self.state.count, model.device)
        self.time = 0.0
        self.frame = 0
        self.substeps_total = 0
        self.dt_scale = 1.0
        self._last_speed = float(np.abs(model.initial_fluid_velocities).max(initial=0.0)) * math.sqrt(3)
        self._last_accel = float(np.linalg.norm(model.config.gravity))

    # -- time step ----------------------------------------------------------------------------
    def stable_dt(self) -> float:
        m, cfg = self.model, self.model.config
        dt = cfg.cfl * m.h / (m.sound_speed + self._last_speed)
        dt = min(dt, 0.25 * math.sqrt(m.h / max(self._last_accel, 1e-9)))
        if cfg.viscosity > 0:
            dt = min(dt, 0.125 * m.h * m.h * m.rest_density / cfg.viscosity)
        return min(dt, cfg.max_dt) * self.dt_scale

    def step_frame(self, frame_dt: float | None = None) -> FrameStats:
        """Advance one output frame (default ``config.frame_dt``) in equal substeps."""
        frame_dt = frame_dt or self.model.config.frame_dt
        t0 = time.perf_counter()
        retries = 0
        while True:
            self._snapshot.copy_from(self.state)
            dt_target = self.stable_dt()
            substeps = max(1, math.ceil(frame_dt / dt_target - 1e-9))
            dt = frame_dt / substeps
            self.solver.reset_monitors()
            for _ in range(substeps):
                self.solver.substep(self.state, dt)
            bad = int(self.solver.bad_count.numpy()[0]) if self.state.count else 0
            if bad == 0:
                break
            retries += 1
            self.state.copy_from(self._snapshot)
            self.dt_scale *= 0.5
            if retries > self.max_retries:
                raise SimulationDiverged(
                    f"frame {self.frame}: {bad} particles non-finite or faster than "
                    f"{self.model.max_speed:.3g} m/s after {retries - 1} dt cuts (dt {dt:.3g} s); "
                    "reduce the spacing, raise the viscosity or the sound speed")
        if self.state.count:
            self._last_speed = float(self.solver.max_speed.numpy()[0])
            self._last_accel = float(self.solver.max_accel.numpy()[0])
        if retries == 0:
            self.dt_scale = min(1.0, self.dt_scale * 1.25)
        self.time += frame_dt
        self.frame += 1
        self.substeps_total += substeps
        return FrameStats(self.frame, self.time, substeps, dt, retries, self._last_speed,
                          time.perf_counter() - t0)

    # -- scene edits (applied between frames) ---------------------------------------------------
    def add_fluid_box(self, lo, hi, velocity=(0.0, 0.0, 0.0)) -> int:
        """Fill [lo, hi] with fluid on the model's lattice; returns the number of particles added.

        The sound speed (EOS stiffness) stays the one chosen at scene load.
        """
        from . import sampling

        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError("fluid box: lo and hi must be 3 finite numbers each")
        if np.any(hi <= lo):
            raise ValueError(f"fluid box: hi {hi.tolist()} must exceed lo {lo.tolist()} on every axis")
        pts = sampling.fluid_box(lo, hi, self.model.config.spacing)
        vel = np.broadcast_to(np.asarray(velocity, float), pts.shape)
        self._replace_state(np.concatenate([self.positions(), pts]), np.concatenate([self.velocities(), vel]))
        return len(pts)

    def reset(self) -> None:
        """Back to the scene's initial fluid and time zero."""
        self._replace_state(self.model.initial_fluid_positions, self.model.initial_fluid_velocities)
        self.time, self.frame, self.substeps_total, self.dt_scale = 0.0, 0, 0, 1.0

    def _replace_state(self, positions, velocities) -> None:
        self.state = State.from_numpy(positions, velocities, self.model.device)
        self._snapshot = State(self.state.count, self.model.device)
        self.refresh_fields()

    # -- diagnostics --------------------------------------------------------------------------
    def refresh_fields(self) -> None:
        """Recompute density, pressure and accelerations for the current positions."""
        self.solver.evaluate(self.state)

    def boundary_forces(self) -> np.ndarray:
        """Force [N] on every static boundary sample from the fluid, shape (nb, 3)."""
        m = self.model
        self.refresh_fields()
        out = wp.zeros(m.boundary_count, dtype=wp.vec3, device=m.device)
        if m.boundary_count and self.state.count:
            wp.launch(compute_boundary_forces, m.boundary_count,
                      [self.solver.fluid_hash.id, self.state.x, self.state.v, self.state.rho, self.state.p,
                       m.boundary_positions, m.boundary_psi, m.boundary_friction, m.particle_mass,
                       m.config.viscosity, m.h, m.gradient_correction, self.solver.contact_range, self.solver.contact_k,
                       self.solver.contact_c, out], device=m.device)
        return out.numpy().astype(np.float64)

    def positions(self) -> np.ndarray:
        return self.state.x.numpy()

    def velocities(self) -> np.ndarray:
        return self.state.v.numpy()

    def densities(self) -> np.ndarray:
        return self.state.rho.numpy()

    def pressures(self) -> np.ndarray:
        return self.state.p.numpy()
