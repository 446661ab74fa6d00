"""Least-norm static output-feedback eigenvalue shifting on small synthetic systems."""

import numpy as np
import pytest

from offline_synthesis.eigshift import least_norm_destabilizing_gain, shift_eigenvalues
from offline_synthesis.errors import DimensionError, SynthesisError


def _block(s, w):
    return np.array([[s, -w], [w, s]])


@pytest.fixture
def two_mode():
    """Two lightly damped modes (-0.5 +- 3j, -1 +- 7j) in a random basis; 2 inputs, 3 outputs."""
    rng = np.random.default_rng(7)
    A0 = np.zeros((4, 4))
    A0[:2, :2], A0[2:, 2:] = _block(-0.5, 3.0), _block(-1.0, 7.0)
    T = rng.normal(size=(4, 4)) + 3 * np.eye(4)
    A = T @ A0 @ np.linalg.inv(T)
    return A, rng.normal(size=(4, 2)), rng.normal(size=(3, 4))


def upper(ev):
    return np.flatnonzero(ev.imag > 0)


@pytest.mark.parametrize("target, keep_imag", [
    (0.2, True), ([0.3, -0.2], True), (0.2, False),
], ids=["both-to-0.2", "different-targets", "imag-free"])
def test_modes_move_to_the_given_real_parts(two_mode, target, keep_imag):
    A, B, C = two_mode
    sel = lambda ev: upper(ev)[np.argsort(ev[upper(ev)].imag)]  # noqa: E731 (3j first, 7j second)
    r = shift_eigenvalues(A, B, C, sel, target, keep_imag=keep_imag)
    assert r.converged
    ev = np.linalg.eigvals(A - B @ r.G @ C)           # residual from numpy, not from the result
    up = ev[ev.imag > 0][np.argsort(ev[ev.imag > 0].imag)]
    np.testing.assert_allclose(up.real, np.broadcast_to(target, (2,)), atol=1e-5)
    if keep_imag:
        np.testing.assert_allclose(up.imag, [3.0, 7.0], atol=1e-5)


def test_one_mode_moved_leaves_the_gain_smaller_than_two(two_mode):
    A, B, C = two_mode
    one = shift_eigenvalues(A, B, C, lambda ev: [upper(ev)[np.argmin(ev[upper(ev)].imag)]], 0.2)
    both = shift_eigenvalues(A, B, C, upper, 0.2)
    assert one.converged and both.converged
    assert np.linalg.norm(one.G) < np.linalg.norm(both.G)


def test_least_norm_destabilizing_gain_is_on_the_boundary(two_mode):
    A, B, C = two_mode
    d = least_norm_destabilizing_gain(A, B, C, candidates=2)
    ev = np.linalg.eigvals(A - B @ d.G @ C)
    assert ev.real.max() == pytest.approx(0.0, abs=1e-5)
    assert np.linalg.eigvals(A - 0.9 * B @ d.G @ C).real.max() < 0
    assert d.norm == pytest.approx(np.linalg.norm(d.G))
    assert d.norm == min(n for _, n in d.candidates if n is not None)


def test_non_convergence_is_reported_not_raised(two_mode):
    A, B, C = two_mode
    r = shift_eigenvalues(A, B, C, upper, 0.2, max_iter=1)
    assert not r.converged and r.iterations == 1


def test_unreachable_mode_gives_synthesis_error():
    # the mode is not observable: no output feedback moves it
    A = _block(-0.5, 3.0)
    with pytest.raises(SynthesisError, match="no candidate"):
        least_norm_destabilizing_gain(A, np.ones((2, 1)), np.zeros((1, 2)), max_iter=10)


@pytest.mark.parametrize("A, B, C, match", [
    (np.zeros((3, 4)), np.zeros((3, 1)), np.zeros((1, 3)), "A: expected shape"),
    (np.zeros((4, 4)), np.zeros((3, 1)), np.zeros((1, 4)), "Bw: expected shape"),
    (np.zeros((4, 4)), np.zeros((4, 1)), np.zeros((1, 3)), "Cy: expected shape"),
], ids=["A-not-square", "Bw-rows", "Cy-cols"])
def test_bad_shapes_raise(A, B, C, match):
    with pytest.raises(DimensionError, match=match):
        shift_eigenvalues(A, B, C, upper, 0.0)
    with pytest.raises(ValueError, match=match):
        least_norm_destabilizing_gain(A, B, C)


def test_bad_start_gain_and_selection(two_mode):
    A, B, C = two_mode
    with pytest.raises(DimensionError, match="G0"):
        shift_eigenvalues(A, B, C, upper, 0.0, G0=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="no eigenvalue"):
        shift_eigenvalues(A, B, C, lambda ev: [], 0.0)
    with pytest.raises(ValueError, match="Im >= 0"):
        shift_eigenvalues(A, B, C, lambda ev: np.flatnonzero(ev.imag < 0), 0.0)
