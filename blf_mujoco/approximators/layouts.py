"""Fixed layouts of centres shared by the approximators: a full grid, or explicit centres."""

from __future__ import annotations

import numpy as np

from blf_mujoco.errors import ConfigValueError

KEY = "controller.approximator"
MAX_GRID = 100_000  # centres


def grid_centers(dim: int, points: int, half_width: float = 1.0) -> np.ndarray:
    """A full grid of ``points`` per dimension over [-half_width, half_width]^dim."""
    axis = np.linspace(-half_width, half_width, points)
    mesh = np.meshgrid(*([axis] * dim), indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


def fixed_centers(layout: str, grid_points: int, centers, dim: int) -> np.ndarray:
    """Centres for ``layout`` "grid" or "explicit" (in normalised X units), validated.

    Errors name ``controller.approximator.<key>``; ``centers`` is allowed only with "explicit".
    """
    if layout == "grid":
        if centers is not None:
            raise ConfigValueError(f"{KEY}.centers", "centers are only used with layout 'explicit'")
        if grid_points**dim > MAX_GRID:
            raise ConfigValueError(f"{KEY}.grid_points", f"a grid of {grid_points}^{dim} = "
                                   f"{grid_points**dim} centres is too large")
        return grid_centers(dim, grid_points)
    if layout != "explicit":
        raise ValueError(f"not a fixed layout: {layout!r}")
    if centers is None:
        raise ConfigValueError(f"{KEY}.centers", "layout 'explicit' needs centers")
    out = np.asarray(centers, dtype=float)
    if out.ndim != 2 or out.shape[1] != dim or len(out) == 0:
        raise ConfigValueError(f"{KEY}.centers", f"expected a non-empty list of rows of {dim} "
                               f"numbers ([q, q'] of this arm)")
    return out
