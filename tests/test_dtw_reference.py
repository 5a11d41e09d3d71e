"""DTW is the paper's: local cost |a_i - b_j|, minimum-path sum (checked against a brute-force O(nm) loop)."""

import numpy as np
import pytest

from hil.scoring import dtw


def brute_force(a, b):
    """The paper's recursion, literally: D[i,j] = |a_i - b_j| + min(D[i-1,j-1], D[i-1,j], D[i,j-1])."""
    n, m = len(a), len(b)
    d = np.full((n + 1, m + 1), np.inf)
    d[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            d[i, j] = abs(a[i - 1] - b[j - 1]) + min(d[i - 1, j - 1], d[i - 1, j], d[i, j - 1])
    return d[n, m], d[1:, 1:]


@pytest.mark.unit
@pytest.mark.parametrize("n,m,seed", [(40, 40, 0), (57, 23, 1), (1, 9, 2), (120, 95, 3)])
def test_distance_equals_brute_force_on_random_series(n, m, seed):
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=n), rng.normal(size=m) * 0.5 + 0.1
    want, _ = brute_force(a, b)
    assert dtw.dtw_distance(a, b) == pytest.approx(want, rel=1e-12, abs=1e-12)


@pytest.mark.unit
def test_distance_is_not_dtaidistance_default_sqrt_of_squares():
    a, b = np.array([0.0, 1.0, 2.0]), np.array([0.0, 0.0, 0.0])
    # |diffs| sum to 3 along the best path; sqrt(1 + 4) would be the library default.
    assert dtw.dtw_distance(a, b) == pytest.approx(3.0)


@pytest.mark.unit
def test_path_cost_equals_distance_and_path_is_monotone_from_corner_to_corner():
    rng = np.random.default_rng(7)
    a, b = np.cumsum(rng.normal(size=80)), np.cumsum(rng.normal(size=70))
    path = dtw.dtw_path(a, b)
    assert tuple(path[0]) == (0, 0) and tuple(path[-1]) == (79, 69)
    steps = np.diff(path, axis=0)
    assert np.all((steps >= 0) & (steps <= 1)) and np.all(steps.sum(axis=1) >= 1)
    cost = float(np.sum(np.abs(a[path[:, 0]] - b[path[:, 1]])))
    assert cost == pytest.approx(dtw.dtw_distance(a, b), rel=1e-12)


@pytest.mark.unit
def test_identical_series_have_zero_distance_and_diagonal_path():
    a = np.sin(np.linspace(0, 6, 50))
    assert dtw.dtw_distance(a, a) == 0.0
    path = dtw.dtw_path(a, a)
    assert np.array_equal(path[:, 0], path[:, 1])


@pytest.mark.unit
def test_cost_matrix_is_the_accumulated_matrix_and_downsamples_long_series():
    rng = np.random.default_rng(4)
    a, b = rng.normal(size=30), rng.normal(size=25)
    _, want = brute_force(a, b)
    cm = dtw.cost_matrix(a, b)
    assert cm.stride == 1 and np.allclose(cm.acc, want)
    assert cm.distance == pytest.approx(want[-1, -1])
    long_a = np.sin(np.linspace(0, 60, 4900))
    cm = dtw.cost_matrix(long_a, long_a * 0.9, max_len=300)
    assert max(cm.acc.shape) <= 300 and cm.stride == 17
    assert cm.ia[1] == 17 and cm.path[-1].tolist() == [cm.acc.shape[0] - 1, cm.acc.shape[1] - 1]


@pytest.mark.unit
def test_non_finite_series_is_refused():
    with pytest.raises(ValueError, match="non-finite"):
        dtw.dtw_distance(np.array([0.0, np.nan]), np.array([0.0, 1.0]))


@pytest.mark.sim
@pytest.mark.parametrize("n,m,seed", [(1, 1, 0), (1, 9, 1), (9, 1, 2), (57, 23, 3), (300, 310, 4), (900, 880, 5)])
def test_compiled_distance_equals_dtaidistance_bit_for_bit(n, m, seed):
    # campaign tables and tune results were made with dtaidistance's C kernel: the compiled one must not move a bit
    from hil.scoring.dtw_compiled import distance

    rng = np.random.default_rng(seed)
    a, b = np.cumsum(rng.normal(size=n)) * 0.01, np.cumsum(rng.normal(size=m)) * 0.01
    assert distance(a, b) == dtw.dtw_distance_c(a, b)
    assert distance(b, a) == dtw.dtw_distance_c(b, a)
    want, _ = brute_force(a[:40], b[:40])
    assert distance(a[:40], b[:40]) == want


@pytest.mark.unit
def test_compiled_distance_fills_every_shape_of_matrix_right():
    # it fills the matrix by anti-diagonals: the ends of each diagonal are where a slip would hide
    from hil.scoring.dtw_compiled import distance

    rng = np.random.default_rng(11)
    for n, m in [(2, 2), (2, 3), (3, 2), *(tuple(int(v) for v in rng.integers(1, 30, 2)) for _ in range(150))]:
        a, b = rng.normal(size=n), rng.normal(size=m)
        assert distance(a, b) == brute_force(a, b)[0], (n, m)


@pytest.mark.unit
def test_after_warm_up_the_distance_is_the_compiled_one(monkeypatch):
    monkeypatch.setattr(dtw, "_compiled", None)
    a, b = np.sin(np.linspace(0, 9, 200)), np.cos(np.linspace(0, 9, 190))
    before = dtw.dtw_distance(a, b)
    dtw.warm_up()
    assert dtw._compiled is not None
    assert dtw.dtw_distance(a, b) == before
