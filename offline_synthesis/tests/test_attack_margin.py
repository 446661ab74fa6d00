"""Attack-gain margins: destabilizing scales against closed-form answers and the boundary."""

import math

import numpy as np
import pytest

from offline_synthesis.attack_margin import (attack_gain_margins, destabilizing_scale,
                                             spectral_radius)
from offline_synthesis.eigshift import least_norm_destabilizing_gain
from offline_synthesis.errors import SynthesisError
from offline_synthesis.lmi import synthesize
from offline_synthesis.linear import c2d_zoh
from offline_synthesis.observer import lqr_observer
from offline_synthesis.verify import discrete_loop_matrix, observer_loop_matrix, sampled_io

from synthetic_systems import synthetic_model

T = 0.01


def rotation(theta):
    return np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])


def _root(a, theta):
    """Smallest c > 0 with |a e^{i theta} - c| = 1 (the eigenvalues of a R(theta) - c I)."""
    return a * np.cos(theta) + np.sqrt(a**2 * np.cos(theta) ** 2 + 1 - a**2)


# (F, Bw, Cy, D, exact smallest destabilizing c)
EXACT = [
    (np.array([[0.5]]), np.eye(1), np.eye(1), np.eye(1), 1.5),  # 0.5 - c = -1
    (np.array([[-0.5]]), np.eye(1), np.eye(1), -np.eye(1), 1.5),  # -0.5 + c = 1
    (np.array([[0.5]]), np.array([[2.0]]), np.array([[0.25]]), np.array([[2.0]]), 1.5),
    (0.9 * rotation(np.pi / 3), np.eye(2), np.eye(2), np.eye(2), _root(0.9, np.pi / 3)),
    # F - c [[1, 0], [1, 0]] is lower triangular: eigenvalues 0.5 - c and 0.2
    (np.diag([0.5, 0.2]), np.array([[1.0], [1.0]]), np.array([[1.0, 0.0]]), np.eye(1), 1.5),
]


@pytest.mark.parametrize("F, Bw, Cy, D, exact", EXACT,
                         ids=["scalar", "scalar-negative", "scalar-scaled", "rotation",
                              "triangular"])
@pytest.mark.parametrize("rtol", [1e-3, 1e-6], ids=["rtol1e-3", "rtol1e-6"])
def test_destabilizing_scale_exact(F, Bw, Cy, D, exact, rtol):
    c = destabilizing_scale(F, Bw, Cy, D, rtol=rtol)
    assert exact <= c <= exact * (1 + rtol)  # bisection returns the unstable end
    E = Bw @ D @ Cy
    assert spectral_radius(F - c * E) >= 1 > spectral_radius(F - c / (1 + rtol) ** 2 * E)


@pytest.mark.parametrize("F, Bw, Cy, D", [
    (np.diag([0.5, 0.5]), np.array([[1.0], [0.0]]), np.array([[0.0, 1.0]]), np.eye(1)),
    (np.array([[0.5]]), np.eye(1), np.eye(1), np.zeros((1, 1))),
], ids=["nilpotent-feedback", "zero-direction"])
def test_destabilizing_scale_inf_when_never_unstable(F, Bw, Cy, D):
    assert destabilizing_scale(F, Bw, Cy, D) == math.inf


def test_destabilizing_scale_respects_c_max():
    F, one = np.array([[0.5]]), np.eye(1)
    assert destabilizing_scale(F, one, one, one, c_max=1.0) == math.inf
    assert destabilizing_scale(F, one, one, one, c_max=4.0) == pytest.approx(1.5, rel=1e-3)


@pytest.mark.parametrize("F", [np.array([[1.2]]), np.array([[-1.0]]), 1.1 * rotation(0.3)],
                         ids=["unstable", "marginal", "unstable-rotation"])
def test_destabilizing_scale_zero_when_not_schur(F):
    k = F.shape[0]
    assert destabilizing_scale(F, np.eye(k), np.eye(k), np.eye(k)) == 0.0


# --- margins of a synthetic loop --------------------------------------------------------------

@pytest.fixture(scope="module")
def loop():
    """The conftest small model as full and reduced model, a continuous H2 gain, LQR observer."""
    model = synthetic_model(n=10, m=6, q=2, p=3, seed=1)
    K = synthesize(model, "h2", False).K
    L = lqr_observer(model.A, model.C, np.eye(10), 1e-6 * np.eye(3))
    return model, K, L


@pytest.fixture(scope="module")
def directions():
    rng = np.random.default_rng(3)
    return {"random-a": rng.normal(size=(2, 3)), "random-b": 1e3 * rng.normal(size=(2, 3)),
            "single-pair": np.array([[1.0, 0, 0], [0, 0, 0]])}


@pytest.fixture(scope="module")
def margins(loop, directions):
    model, K, L = loop
    return attack_gain_margins(model, model, K, L, T, directions)


def _sampled_loops(model, K, L):
    """{'defended': (F, Bw, Cy), 'undefended': (F, Bw, Cy)} of the sampled loops."""
    F = discrete_loop_matrix(model, model, K, L, T)
    Bw, Cy = sampled_io(model, F.shape[0], T)
    Phi, Gd = c2d_zoh(model.A, model.Bd, T)
    return {"defended": (F, Bw, Cy), "undefended": (Phi, Gd, model.C)}


def _on_boundary(F, Bw, Cy, D, g):
    E = Bw @ (D / np.linalg.norm(D)) @ Cy
    return spectral_radius(F - 0.99 * g * E) < 1 <= spectral_radius(F - 1.01 * g * E)


def test_margins_one_per_direction_then_worst(margins, directions):
    assert [m.direction for m in margins] == list(directions) + ["worst"]
    for m in margins:
        assert m.ratio == m.defended_mw_per_hz / m.undefended_mw_per_hz
        assert math.isfinite(m.defended_mw_per_hz) and math.isfinite(m.undefended_mw_per_hz)


@pytest.mark.parametrize("which", ["defended", "undefended"])
def test_direction_gains_are_on_the_stability_boundary(loop, directions, margins, which):
    F, Bw, Cy = _sampled_loops(*loop)[which]
    for m in margins[:-1]:
        g = getattr(m, f"{which}_mw_per_hz")
        assert _on_boundary(F, Bw, Cy, directions[m.direction], g), m


@pytest.mark.parametrize("which", ["defended", "undefended"])
def test_worst_is_smallest_and_on_the_boundary(loop, directions, margins, which):
    model, K, L = loop
    worst = getattr(margins[-1], f"{which}_mw_per_hz")
    assert all(worst <= getattr(m, f"{which}_mw_per_hz") for m in margins[:-1])
    # the candidate directions: the given ones and the continuous loop's least-norm gain
    if which == "defended":
        A = observer_loop_matrix(model, model, K, L)
        B = np.vstack([model.Bd, np.zeros((10, 2))])
        C = np.hstack([model.C, np.zeros((3, 10))])
    else:
        A, B, C = model.A, model.Bd, model.C
    candidates = list(directions.values()) + [least_norm_destabilizing_gain(A, B, C).G]
    F, Bw, Cy = _sampled_loops(model, K, L)[which]
    assert any(_on_boundary(F, Bw, Cy, D, worst) for D in candidates)


def test_defence_raises_the_worst_margin(margins):
    assert margins[-1].ratio > 1


def test_direction_scale_does_not_matter(loop, directions, margins):
    model, K, L = loop
    D = directions["random-a"]
    again = attack_gain_margins(model, model, K, L, T, {"scaled": 7.5 * D}, worst=False)
    assert len(again) == 1
    assert again[0].defended_mw_per_hz == pytest.approx(margins[0].defended_mw_per_hz, rel=1e-3)
    assert again[0].undefended_mw_per_hz == pytest.approx(margins[0].undefended_mw_per_hz,
                                                          rel=1e-3)


def test_unstable_defended_loop_raises(loop):
    model, K, L = loop
    assert spectral_radius(discrete_loop_matrix(model, model, 100 * K, L, T)) >= 1
    with pytest.raises(SynthesisError, match="defended sampled loop is unstable"):
        attack_gain_margins(model, model, 100 * K, L, T)


def test_bad_direction_shape_raises(loop):
    model, K, L = loop
    with pytest.raises(ValueError, match="direction bad"):
        attack_gain_margins(model, model, K, L, T, {"bad": np.ones((3, 2))}, worst=False)


@pytest.mark.parametrize("with_directions", [True, False], ids=["directions", "none"])
def test_worst_search_without_a_boundary_mode_counts_the_directions_only(
        loop, directions, margins, monkeypatch, with_directions):
    """A least-norm search in which no mode reaches Re(s) = 0 (as on a very robust defended
    loop) is not a failed design: 'worst' is then the smallest gain over the directions."""
    import offline_synthesis.attack_margin as am

    def no_boundary(A, Bw, Cy, *args, **kwargs):
        raise SynthesisError("no candidate mode reached Re(s) = 0.0 in 60 steps")

    monkeypatch.setattr(am, "least_norm_destabilizing_gain", no_boundary)
    model, K, L = loop
    got = am.attack_gain_margins(model, model, K, L, T, directions if with_directions else None)
    worst = got[-1]
    assert worst.direction == "worst"
    if with_directions:
        assert worst.defended_mw_per_hz == min(m.defended_mw_per_hz for m in margins[:-1])
        assert worst.undefended_mw_per_hz == min(m.undefended_mw_per_hz for m in margins[:-1])
    else:
        assert len(got) == 1
        assert math.isinf(worst.defended_mw_per_hz) and math.isinf(worst.undefended_mw_per_hz)
