"""Disk margins at the plant input (eq. 48)."""

import math

import numpy as np
import pytest

from offline_synthesis.margins import disk_margin_grid, disk_margins, gain_range

# L(s) = 1/(s+1) (A=-1, B=1, K=-1): S + (s-1)/2 = (s/2 + ... ) is first order, so its peak is
# at w = 0 or w = inf: |S(0) + (sig-1)/2| = |sig|/2, |S(inf) + (sig-1)/2| = |1+sig|/2,
# alpha = 1 / max(|sig|, |1+sig|) * 2.
SISO_ALPHA = {-2.0: 1.0, -1.0: 2.0, 0.0: 2.0, 1.0: 1.0, 2.0: 2 / 3}


def test_siso_known_answer():
    table = disk_margins([[-1.0]], [[1.0]], [[-1.0]])
    for s, a, la in zip(table.skews, table.multiloop_alpha, table.loop_alpha[:, 0]):
        assert a == pytest.approx(SISO_ALPHA[s], rel=1e-6)
        assert la == pytest.approx(a, rel=1e-9)  # one loop: both kinds coincide


@pytest.mark.parametrize("skew", [-1.0, 0.0, 1.0], ids=["T", "balanced", "S"])
def test_siso_matches_control_disk_margins(skew):
    """Two methods: python-control's grid-based disk_margins on the same loop."""
    A, B, K = [[-1.0, 2.0], [-2.0, -0.5]], [[0.0], [1.0]], [[-0.8, -1.5]]
    ours = disk_margins(A, B, K, skews=[skew]).multiloop_alpha[0]
    ref = disk_margin_grid(A, B, K, skew, np.logspace(-3, 3, 3000))
    assert ours == pytest.approx(ref, rel=1e-3)
    assert ours <= ref * (1 + 1e-9)  # a grid can only miss the peak: its alpha is larger


def test_mimo_against_mu():
    """The sigma_max multiloop margin is a lower bound on the mu-based one (control,
    AB13MD), and the loop-at-a-time margins match SISO disk margins of each broken loop."""
    rng = np.random.default_rng(0)
    A = -np.diag([0.5, 1.0, 2.0]) + 0.3 * rng.normal(size=(3, 3))
    B = rng.normal(size=(3, 2))
    K = -0.5 * B.T
    table = disk_margins(A, B, K, skews=[0.0])
    w = np.logspace(-3, 3, 400)
    mu = disk_margin_grid(A, B, K, 0.0, w)
    assert table.multiloop_alpha[0] <= mu * (1 + 1e-3)
    for j in range(2):
        # loop j broken, loop 1-j closed: plant A + B_k K_k, input j, output -K_j
        k = 1 - j
        Aj = A + B[:, [k]] @ K[[k], :]
        ref = disk_margin_grid(Aj, B[:, [j]], K[[j], :], 0.0, w)
        assert table.loop_alpha[0, j] == pytest.approx(ref, rel=2e-3)
    assert table.loop_alpha[0].min() >= table.multiloop_alpha[0] * (1 - 1e-9)


def test_decoupled_loops_multiloop_equals_worst_loop():
    A = np.diag([-1.0, -3.0])
    B = np.eye(2)
    K = np.diag([-1.0, -0.2])
    table = disk_margins(A, B, K)
    np.testing.assert_allclose(table.multiloop_alpha, table.loop_alpha.min(axis=1), rtol=1e-6)


@pytest.mark.parametrize("alpha, skew, expected", [
    (0.4, 0.0, (0.8 / 1.2, 1.2 / 0.8)),
    (0.5, 1.0, (1 / 1.5, 2.0)),
    (0.5, -1.0, (0.5, 1.5)),
    (2.0, 0.0, (0.0, math.inf)),
    (1.0, 1.0, (0.5, math.inf)),
    (1.0, -2.0, (0.0, 2.5 / 1.5)),
    (0.0, 0.0, (1.0, 1.0)),
], ids=["balanced", "S", "T", "balanced-unbounded", "S-unbounded", "skew-2-clipped", "zero"])
def test_gain_range(alpha, skew, expected):
    lo, hi = gain_range(alpha, skew)
    assert lo == pytest.approx(expected[0]) and hi == pytest.approx(expected[1])


def test_unstable_loop_has_zero_margin():
    table = disk_margins([[1.0]], [[1.0]], [[0.5]])
    assert all(a == 0 for a in table.multiloop_alpha)


@pytest.mark.parametrize("kwargs, match", [
    (dict(K=np.zeros((2, 2))), "K: expected shape 1x2"),
    (dict(input_names=("a", "b")), "input_names: expected 1"),
], ids=["K-shape", "names"])
def test_bad_inputs(kwargs, match):
    args = dict(A=-np.eye(2), B=np.ones((2, 1)), K=np.zeros((1, 2)))
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        disk_margins(**args)


def test_table_formats_and_serializes():
    import json
    table = disk_margins(-np.eye(2), np.eye(2), -0.5 * np.eye(2), input_names=("P1", "Q1"))
    text = table.format()
    assert "multiloop" in text and "sigma=-2" in text
    d = table.to_dict()
    json.dumps(d, allow_nan=False)
    assert d["worst_channel"][2] in ("P1", "Q1")
