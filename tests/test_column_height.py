"""The dam break's residual column height: the SPH half-density surface on the back wall, with the
fluid mirrored in the free-slip walls (bench/surface.py)."""

import numpy as np
import pytest

from hetfluid_ros.bench.surface import half_density_height_at_wall

DEPTH = 0.0487  # the dam-break slab between its side walls [m]


def _block(spacing: float, height: float, width: float = 0.146) -> np.ndarray:
    """A lattice filling [0, width] x [0, DEPTH] x [0, height], half a spacing to each face."""
    axes = [np.arange(0.5 * spacing, extent, spacing) for extent in (width, DEPTH, height)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _wall_height(x: np.ndarray, spacing: float) -> float:
    return half_density_height_at_wall(x, spacing, 2.0 * spacing, 1000.0 * spacing ** 3, (0.0, DEPTH))


@pytest.mark.parametrize("spacing", [0.146 / 12, 0.146 / 18])
def test_a_resting_block_reads_its_height_at_the_wall(spacing):
    height = 0.292 - 0.292 % spacing  # whole layers
    assert _wall_height(_block(spacing, height), spacing) == pytest.approx(height, abs=0.05 * spacing)


def test_no_fluid_at_the_wall_reads_zero():
    spacing = 0.146 / 12
    away = _block(spacing, 0.1) + np.array([0.2, 0.0, 0.0])
    assert _wall_height(away, spacing) == 0.0
