"""GridBlockCache: block evaluation on the grid equals point evaluation, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from components.gridcache import GridBlockCache


def _function(t: np.ndarray) -> np.ndarray:
    """An element-wise function of time with two columns (nothing polynomial to hide errors)."""
    return np.column_stack([np.sin(3.0 * t) * np.exp(-t), np.sqrt(1.0 + t * t)])


@pytest.mark.parametrize("t_start, step", [(0.0, 1e-3), (0.25, 0.1), (-1.0, 3e-4)])
def test_following_walks_the_grid_like_at(t_start: float, step: float) -> None:
    n_steps = 50
    walked = GridBlockCache(_function, t_start, step, block=7)  # several block refills
    rows = [walked.at(t_start)]
    for n in range(n_steps):
        row = walked.following(t_start + n * step, step)
        if row is None:  # end of a block: the caller falls back to at()
            row = walked.at(t_start + (n + 1) * step)
        rows.append(row)
    direct = [_function(np.array([t_start + n * step]))[0].tolist() for n in range(n_steps + 1)]
    assert rows == direct


def test_following_refuses_anything_but_the_next_grid_step() -> None:
    cache = GridBlockCache(_function, 0.0, 0.1, block=16)
    assert cache.following(0.0, 0.1) is None  # nothing returned yet
    cache.at(0.2)
    assert cache.following(0.1, 0.1) is None  # not the point returned last
    assert cache.following(0.2, 0.05) is None  # another step size
    assert cache.following(0.2 + 1e-12, 0.1) is None  # off the grid
    assert cache.following(0.2, 0.1) == cache.at(0.30000000000000004)


def test_at_off_grid_is_none_and_bad_step_is_refused() -> None:
    cache = GridBlockCache(_function, 0.0, 0.1)
    assert cache.at(0.05) is None
    assert cache.at(-0.1) is None
    with pytest.raises(ValueError, match="step"):
        GridBlockCache(_function, 0.0, 0.0)
