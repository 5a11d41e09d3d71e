"""The paper's DTW distance compiled with numba: the batch path's (`campaign`, `tune`) scorer.

    D[i, j] = |A_i - B_j| + min(D[i-1, j-1], D[i-1, j], D[i, j-1])

Every cell is the same arithmetic as in dtaidistance's C loop with the
paper's settings (``hil.scoring.dtw``): |a - b| plus the smallest of three
neighbours (the smallest is exact, whatever order it is found in: no NaN,
no negative zero, the values are sums of absolute values; dtaidistance adds
a zero penalty), so the two give the same number bit for bit
(tests/test_dtw_reference.py). Only the order in which cells are filled
differs: by anti-diagonals (i + j = k), whose cells depend on the two
diagonals before and not on each other, so the inner loop runs on SIMD
lanes. A row-by-row loop is bound by the chain D[i, j-1] -> D[i, j]
(~1.3 ns a cell); this one takes ~0.25 ns, dtaidistance ~5 ns (it checks
window, step and pruning bounds in every cell). Every run of a campaign
scores four distances (x and z, against the ankle path and the feasible
one) over up to ~4900 samples: at dtaidistance's speed DTW is a third of a campaign's CPU time.
"""

from __future__ import annotations

import numpy as np
from numba import njit, uint64


@njit(cache=True, _nrt=False)  # type: ignore[call-overload]  # numba's stubs omit its private _nrt
def _diagonal(d0, d1, d2, a, br, lo, count, j0):
    # Cells (i, k - i) for i = lo .. lo + count - 1 into d0[i + 1]; d1, d2: diagonals k - 1, k - 2 (same layout);
    # br is b reversed, so b[k - i] = br[j0 + i - lo]. Unsigned indices: numba then adds no negative-index
    # wraparound, and LLVM vectorises the loop. No reference counting: called once per diagonal.
    for ii in range(count):
        i = uint64(lo + ii)
        v = d2[i]  # D[i - 1, j - 1]
        up = d1[i]  # D[i - 1, j]
        v = up if up < v else v
        left = d1[i + uint64(1)]  # D[i, j - 1]
        v = left if left < v else v
        d0[i + uint64(1)] = abs(a[i] - br[uint64(j0 + ii)]) + v


@njit(cache=True)
def distance(a, b):
    """Return D[n-1, m-1] for the float64 series ``a`` (n,) and ``b`` (m,) (O(n + m) memory)."""
    n, m = a.shape[0], b.shape[0]
    br = np.empty(m)
    for j in range(m):
        br[j] = b[m - 1 - j]
    # Diagonal k is kept in bufs[k % 3], cell (i, k - i) at index i + 1. Outside the matrix is inf: index 0 (row
    # -1) is never written, nor is an index past the top row while the diagonals grow (k < n), and once they
    # shrink the stale indices below a diagonal's first row are never read again. Diagonal -1 (bufs[2]): all inf.
    bufs = (np.full(n + 1, np.inf), np.full(n + 1, np.inf), np.full(n + 1, np.inf))
    bufs[0][1] = abs(a[0] - b[0])  # D[0, 0]
    for k in range(1, n + m - 1):
        lo = max(0, k - m + 1)
        hi = min(n - 1, k)
        _diagonal(bufs[k % 3], bufs[(k + 2) % 3], bufs[(k + 1) % 3], a, br, lo, hi - lo + 1, m - 1 - k + lo)
    return bufs[(n + m - 2) % 3][n]
