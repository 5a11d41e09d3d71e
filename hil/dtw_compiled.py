"""The paper's DTW distance compiled with numba: the batch path's (`campaign`, `tune`) scorer.

    D[i, j] = |A_i - B_j| + min(D[i-1, j-1], D[i-1, j], D[i, j-1])

the same arithmetic, cell for cell, as dtaidistance's C loop with the
paper's settings (``hil.dtw``: |a - b| plus the smallest neighbour, which
is exact; dtaidistance adds a zero penalty), so the two give the same
number bit for bit (tests/test_dtw_reference.py), at 3-4x the speed: the C
loop checks window, step and pruning bounds in every cell. Every run of a
campaign scores four distances (x and z, against the ankle path and the
feasible one) over up to ~4900 samples, which made DTW a third of a
campaign's CPU time.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def distance(a, b):
    """Return D[n-1, m-1] for the float64 series ``a`` (n,) and ``b`` (m,), two rows at a time (O(m) memory)."""
    n, m = a.shape[0], b.shape[0]
    prev = np.full(m + 1, np.inf)  # row i - 1; prev[0] is the border column D[i - 1, -1]
    cur = np.full(m + 1, np.inf)
    prev[0] = 0.0  # D[-1, -1]: the path starts at (0, 0)
    for i in range(n):
        ai = a[i]
        left = np.inf  # D[i, j - 1]
        for j in range(m):
            v = prev[j]  # D[i - 1, j - 1]
            up = prev[j + 1]  # D[i - 1, j]
            if up < v:
                v = up
            if left < v:
                v = left
            left = abs(ai - b[j]) + v
            cur[j + 1] = left
        prev, cur = cur, prev
        prev[0] = np.inf  # below the first row the border column is unreachable
    return prev[m]
