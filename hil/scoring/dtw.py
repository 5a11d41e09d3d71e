"""Dynamic Time Warping as the paper defines it, on dtaidistance's C kernels.

The paper (reference/paper.tex, Sec. IV) accumulates

    D[i, j] = |A_i - B_j| + min(D[i-1, j-1], D[i-1, j], D[i, j-1])

and reports D at the end of the minimum path: a sum of absolute differences,
in metres. dtaidistance's default local cost is the squared difference with a
square root at the end; its ``inner_dist="euclidean"`` is, for univariate
series, the absolute difference with no final transformation
(dtaidistance.innerdistance.Euclidean), i.e. exactly the paper's D. The test
``tests/test_dtw_reference.py`` pins this against a brute-force O(nm) loop.

dtaidistance 2.5's public ``warping_path_fast`` drops ``inner_dist`` on its
way to C (and so does its low-memory variant): its path minimises the squared
cost, not the paper's. We call the C kernel ``dtw_cc.warping_path`` with the
settings dtaidistance itself derives (``DTWSettings.c_kwargs``), which carry
``inner_dist``; the test checks the path's cost equals the distance.

A process that calls ``warm_up()`` (the campaign's and the tuning study's
workers) scores with ``hil.scoring.dtw_compiled`` instead: the same numbers, bit for
bit, ~20x sooner. Others (`hil fly`, its lag switch, plots) keep the C
kernel: the compiled one costs numba's import and first load (~1 s), which
a flight process does not otherwise pay, and which must not land inside its
setpoint loop.

Memory: the distance keeps two rows (O(m)); the path needs the full n x m
matrix, so the campaign never asks for it and plots only ask on downsampled
series (a 4900 x 4900 float64 matrix of trial S8-T1 would take 190 MB).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from dtaidistance import dtw as _dtw
from dtaidistance import dtw_cc as _dtw_cc

_PAPER_COST = {"inner_dist": "euclidean", "use_pruning": False}  # |a_i - b_j|, plain sum
_compiled = None  # hil.scoring.dtw_compiled.distance once warm_up() loaded it in this process


def warm_up() -> None:
    """Load (or compile) the compiled distance and score with it from now on in this process (and its forks)."""
    global _compiled
    from hil.scoring.dtw_compiled import distance  # lazy: loads numba, which this module does not need at import

    distance(np.zeros(2), np.zeros(2))
    _compiled = distance


def _series(a: np.ndarray, name: str) -> np.ndarray:
    arr = np.ascontiguousarray(a, dtype=np.float64).reshape(-1)
    if arr.size == 0:
        raise ValueError(f"dtw: series {name} is empty")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"dtw: series {name} has non-finite values")
    return arr


def dtw_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Return the paper's DTW minimum-path distance between ``a`` and ``b`` (units of the series)."""
    sa, sb = _series(a, "a"), _series(b, "b")
    if _compiled is not None:
        return float(_compiled(sa, sb))
    return float(_dtw.distance_fast(sa, sb, **_PAPER_COST))


def dtw_distance_c(a: np.ndarray, b: np.ndarray) -> float:
    """Return ``dtw_distance`` by dtaidistance's C kernel whatever ``warm_up`` did (the compiled one's reference)."""
    return float(_dtw.distance_fast(_series(a, "a"), _series(b, "b"), **_PAPER_COST))


def dtw_path(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return the minimum warping path as a (K, 2) int array of (i, j) pairs, from (0, 0) to (n-1, m-1).

    Builds the full n x m matrix in C (8 n m bytes): downsample long series first.
    """
    sa, sb = _series(a, "a"), _series(b, "b")
    settings = _dtw.DTWSettings.for_dtw(sa, sb, **_PAPER_COST).c_kwargs()
    path = _dtw_cc.warping_path(sa, sb, include_distance=False, **settings)
    return np.asarray(path, dtype=np.int64).reshape(-1, 2)


@dataclass(frozen=True, eq=False)
class CostMatrix:
    """Accumulated DTW cost of two (possibly downsampled) series, with its minimum path."""

    acc: np.ndarray  # (r, c) m, accumulated cost D[i, j] of the downsampled series
    ia: np.ndarray  # (r,) int, original sample index of each row (series a)
    ib: np.ndarray  # (c,) int, original sample index of each column (series b)
    path: np.ndarray  # (K, 2) int, minimum path in downsampled (row, column) indices
    distance: float  # m, D[r-1, c-1] of the downsampled series (not the full-resolution distance)
    stride: int  # samples of the original series per row/column


def cost_matrix(a: np.ndarray, b: np.ndarray, max_len: int = 400) -> CostMatrix:
    """Return the accumulated cost matrix and minimum path, downsampled so no side exceeds ``max_len``.

    Both series are decimated with the same stride so the diagonal keeps its
    meaning (equal time on both axes). For plots only: the distance of the
    decimated series is smaller than the full one and is not the paper's value.
    """
    sa, sb = _series(a, "a"), _series(b, "b")
    stride = max(1, int(np.ceil(max(sa.size, sb.size) / max_len)))
    ia = np.arange(0, sa.size, stride)
    ib = np.arange(0, sb.size, stride)
    da, db = np.ascontiguousarray(sa[ia]), np.ascontiguousarray(sb[ib])
    distance, paths = _dtw.warping_paths_fast(da, db, **_PAPER_COST)
    acc = np.asarray(paths)[1:, 1:]
    path = dtw_path(da, db)
    return CostMatrix(acc=acc, ia=ia, ib=ib, path=path, distance=float(distance), stride=stride)
