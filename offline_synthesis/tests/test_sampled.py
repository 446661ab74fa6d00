"""Sampled-loop synthesis and the loop as it runs (frame-period ZOH plant, observer, delay).

Every claim is checked against an independent computation: spectral radii of the sampled
closed loop, Lyapunov / SLICOT norms, the continuous-time design as T -> 0, and a
time-stepping simulation of plant + observer with the command delay as an event.
"""

import control
import numpy as np
import pytest
import scipy.linalg

from offline_synthesis.lmi import (SynthesisOptions, h2_norm_squared, h2_norm_squared_sampled,
                                   hinf_norm, hinf_norm_sampled, sampled_plant, synthesize)
from offline_synthesis.observer import discrete_observer, lqr_observer
from offline_synthesis.verify import (delay_margin, discrete_loop_matrix, sampled_io,
                                      verify_gain)

from synthetic_systems import synthetic_model

DESIGNS = [(c, r) for c in ("mixed", "h2") for r in (False, True)]
DESIGN_IDS = [f"{c}-{'robust' if r else 'nominal'}" for c, r in DESIGNS]


@pytest.fixture(scope="module")
def model():
    """The ``small_model`` of conftest (module scope: the designs are shared)."""
    return synthetic_model(n=10, m=6, q=2, p=3, seed=1)


@pytest.fixture(scope="module")
def sampled(model):
    """Sampled designs at 10 ms frames, keyed by (controller, robust)."""
    opts = SynthesisOptions(frame_period_s=0.01)
    return {case: synthesize(model, *case, opts) for case in DESIGNS}


def radius(M) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def sampled_h2_squared(model, res):
    """``||w -> [y; r u]||_2^2 / T`` of the sampled loop (continuous-time units), by a discrete
    Lyapunov equation."""
    T, m = res.frame_period_s, model.n_inputs
    Phi, Gam, Gd = sampled_plant(model.A, model.B, model.Bd, T)
    Cz = np.vstack([model.C + model.D @ res.K, res.r_weight * res.K])
    return h2_norm_squared_sampled(Phi + Gam @ res.K, Gd, Cz, T)


# --- synthesis --------------------------------------------------------------------------------

@pytest.mark.parametrize("case", DESIGNS, ids=DESIGN_IDS)
def test_sampled_design_meets_pole_bound(model, sampled, case):
    res = sampled[case]
    T = res.frame_period_s
    Phi, Gam, _ = sampled_plant(model.A, model.B, model.Bd, T)
    assert T == 0.01 and res.status == "optimal"
    assert radius(Phi + Gam @ res.K) <= np.exp(-res.lam * T) + 1e-9
    assert max(res.residuals.values()) <= 1e-6


@pytest.mark.parametrize("case", DESIGNS, ids=DESIGN_IDS)
def test_sampled_design_passes_verification_within_bounds(model, sampled, case):
    res = sampled[case]
    ver = verify_gain(model, res.K, res, n_draws=50)
    assert ver.passed, ver.failures
    assert ver.design_frame_period_s == res.frame_period_s
    assert ver.spectral_abscissa <= -res.lam + 1e-4
    assert ver.h2_norm**2 <= res.gamma2 * (1 + 1e-3)
    if res.rho is not None:
        assert ver.hinf_norm <= res.rho * (1 + 1e-3)
        assert ver.hinf_norm < ver.hinf_open_loop  # the gain attenuates the attack
    if res.robust:
        assert ver.mc_fraction_stable[list(ver.mc_levels).index(res.eps)] == 1.0


@pytest.mark.parametrize("case", DESIGNS, ids=DESIGN_IDS)
def test_sampled_bounds_hold_by_independent_norms(model, sampled, case):
    """Sampled H2 by a discrete Lyapunov equation, sampled H-inf by AB13DD on ss(.., dt)."""
    res = sampled[case]
    T = res.frame_period_s
    assert sampled_h2_squared(model, res) <= res.gamma2 * (1 + 1e-4)
    if res.rho is not None:
        Phi, Gam, Gd = sampled_plant(model.A, model.B, model.Bd, T)
        hinf = hinf_norm_sampled(Phi + Gam @ res.K, Gd, model.C, model.Dd, T)
        assert hinf <= res.rho * (1 + 1e-4)


@pytest.mark.parametrize("case", [("h2", False)], ids=["h2-nominal"])
def test_verified_sampled_h2_equals_lyapunov(model, sampled, case):
    """verify_gain's sampled H2 norm (SLICOT AB13BD) vs the discrete Lyapunov equation."""
    res = sampled[case]
    ver = verify_gain(model, res.K, res, n_draws=1)
    assert ver.h2_norm**2 == pytest.approx(sampled_h2_squared(model, res), rel=1e-6)


@pytest.mark.parametrize("robust", [False, True], ids=["nominal", "robust"])
def test_sampled_h2_design_tends_to_continuous(model, sampled, robust):
    """As T -> 0 the sampled H2 design's gamma2 approaches the continuous design's."""
    cont = synthesize(model, "h2", robust).gamma2
    coarse = sampled[("h2", robust)].gamma2
    fine = synthesize(model, "h2", robust, SynthesisOptions(frame_period_s=1e-3)).gamma2
    assert abs(fine - cont) < abs(coarse - cont)
    assert fine == pytest.approx(cont, rel=0.01)


@pytest.mark.parametrize("T", [1e-2, 1e-3, 1e-4], ids=["10ms", "1ms", "0.1ms"])
def test_sampled_open_loop_h2_two_methods_and_limit(model, T):
    """h2_norm_squared_sampled = ||.||_2^2 / T by SLICOT, and -> the continuous H2 norm^2."""
    Phi, _, Gd = sampled_plant(model.A, model.B, model.Bd, T)
    s = h2_norm_squared_sampled(Phi, Gd, model.C, T)
    slicot = control.norm(control.ss(Phi, Gd, model.C, 0, T), p=2) ** 2 / T
    assert s == pytest.approx(slicot, rel=1e-8)
    cont = h2_norm_squared(model.A, model.Bd, model.C)
    # w held over the frame: the error is second order in T (10 T^2 is ~3x its coefficient)
    assert s == pytest.approx(cont, rel=10 * T**2)


def test_sampled_open_loop_h2_error_shrinks(model):
    cont = h2_norm_squared(model.A, model.Bd, model.C)
    err = [abs(h2_norm_squared_sampled(*sampled_plant(model.A, model.B, model.Bd, T)[::2],
                                       model.C, T) - cont) for T in (1e-2, 1e-3, 1e-4)]
    assert err[0] > 50 * err[1] > 2500 * err[2]  # second order in T


def test_sampled_hinf_open_loop_tends_to_continuous(model):
    cont = hinf_norm(model.A, model.Bd, model.C, model.Dd)
    Phi, _, Gd = sampled_plant(model.A, model.B, model.Bd, 1e-3)
    assert hinf_norm_sampled(Phi, Gd, model.C, model.Dd, 1e-3) == pytest.approx(cont, rel=1e-2)


def test_sampled_plant_is_the_zoh(model):
    """Phi, Gamma, Gamma_d from one expm of the augmented matrix (independent of c2d_zoh)."""
    T, n = 0.02, model.n_states
    BB = np.hstack([model.B, model.Bd])
    aug = np.zeros((n + BB.shape[1],) * 2)
    aug[:n, :n], aug[:n, n:] = model.A, BB
    E = scipy.linalg.expm(aug * T)
    Phi, Gam, Gd = sampled_plant(model.A, model.B, model.Bd, T)
    np.testing.assert_allclose(Phi, E[:n, :n], rtol=0, atol=1e-13)
    np.testing.assert_allclose(np.hstack([Gam, Gd]), E[:n, n:], rtol=0, atol=1e-13)


@pytest.mark.parametrize("controller, kwargs", [
    ("hinf", {}),
    ("mixed", {"hinf_effort": True}),
], ids=["hinf", "mixed-with-effort"])
def test_sampled_hinf_effort_channel_raises(model, controller, kwargs):
    opts = SynthesisOptions(frame_period_s=0.01, **kwargs)
    with pytest.raises(ValueError, match="sampled-loop .* H-inf design supports"):
        synthesize(model, controller, False, opts)


@pytest.mark.parametrize("T", [0.0, -0.01, float("nan"), 10.0],
                         ids=["zero", "negative", "nan", "too-long"])
def test_bad_frame_period_raises(T):
    with pytest.raises(ValueError, match="frame_period_s: expected None or a period"):
        SynthesisOptions(frame_period_s=T)


# --- the loop as it runs ----------------------------------------------------------------------

@pytest.fixture(scope="module")
def loop(model):
    """(model, K, L): the small model as full and reduced, a continuous H2 gain, LQR observer."""
    K = synthesize(model, "h2", False).K
    L = lqr_observer(model.A, model.C, np.eye(model.n_states), 1e-6 * np.eye(model.n_outputs))
    return model, K, L


def _zoh_step(A, B, x, u, h):
    """x(t + h) for x' = A x + B u, u constant: one expm of the augmented matrix."""
    n = A.shape[0]
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n], aug[:n, n] = A, B @ u
    return (scipy.linalg.expm(aug * h) @ np.append(x, 1.0))[:n]


def simulate(model, K, L, T, delay_s, x0, xp0, u_before, w, n_frames):
    """Plant in continuous time; observer, command and attack on frames; delay as an event.

    ``u_before[j]`` is the command of frame ``-1 - j``; every command of frame ``j`` takes
    effect at ``j T + delay_s`` and stays until the next one does.  Returns the states
    ``(x_k, xp_k)`` at the frame instants and the outputs ``y_k``.
    """
    obs = discrete_observer(model.A, model.B, model.C, L, T)
    M = np.linalg.solve(obs.Ad, obs.Ld)
    commands = [(-(j + 1) * T + delay_s, u) for j, u in enumerate(u_before)][::-1]
    x, xp = x0.copy(), xp0.copy()
    xs, xps, ys = [x], [xp], []
    B_all = np.hstack([model.B, model.Bd])
    for k in range(n_frames):
        y = model.C @ x
        ys.append(y)
        xc = xp + M @ (y - model.C @ xp)
        u = K @ xc
        commands.append((k * T + delay_s, u))
        xp = obs.Ad @ xc + obs.Bd @ u
        t0, t1 = k * T, (k + 1) * T
        events = sorted({t for t, _ in commands if t0 + 1e-12 < t < t1 - 1e-12} | {t0, t1})
        for a, b in zip(events[:-1], events[1:]):
            active = [c for t, c in commands if t <= a + 1e-12][-1]
            x = _zoh_step(model.A, B_all, x, np.concatenate([active, w[k]]), b - a)
        xs.append(x)
        xps.append(xp)
    return np.array(xs), np.array(xps), np.array(ys)


@pytest.mark.parametrize("delay_frames", [0.0, 0.3, 1.0, 1.5, 2.7],
                         ids=["none", "0.3T", "1T", "1.5T", "2.7T"])
def test_loop_matrix_reproduces_simulation(loop, delay_frames):
    model, K, L = loop
    T, n, r, m, q = 0.01, model.n_states, model.n_states, model.n_inputs, 2
    delay = delay_frames * T
    F = discrete_loop_matrix(model, model, K, L, T, delay)
    d = int(np.floor(delay_frames + 1e-9))
    n_reg = 0 if delay == 0 else d + 1
    assert F.shape == (n + r + m * n_reg,) * 2
    Bw, Cy = sampled_io(model, F.shape[0], T)
    rng = np.random.default_rng(7)
    x0, xp0 = rng.normal(size=n), rng.normal(size=r)
    u_before = [rng.normal(size=m) * 10 for _ in range(n_reg)]
    n_frames = 12
    w = rng.normal(size=(n_frames, q)) * 10
    xs, xps, ys = simulate(model, K, L, T, delay, x0, xp0, u_before, w, n_frames)
    z = np.concatenate([x0, xp0] + u_before)
    scale = np.abs(xs).max()
    for k in range(n_frames):
        np.testing.assert_allclose(Cy @ z, ys[k], rtol=0, atol=1e-9 * np.abs(ys).max())
        z = F @ z + Bw @ w[k]
        np.testing.assert_allclose(z[:n], xs[k + 1], rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(z[n:n + r], xps[k + 1], rtol=0, atol=1e-9 * scale)


def test_negative_delay_raises(loop):
    model, K, L = loop
    with pytest.raises(ValueError, match="delay_s must be >= 0"):
        discrete_loop_matrix(model, model, K, L, 0.01, -0.001)


def _next_grid_point(tau, step=0.001):
    """The scan of delay_margin: step_s to 20 ms, then 5 ms steps from 25 ms."""
    return tau + step if tau < 0.02 - 1e-12 else max(tau + 0.005, 0.025)


@pytest.mark.parametrize("scale", [1.0, 5.0, 10.0, 30.0, 100.0],
                         ids=["x1", "x5", "x10", "x30", "x100"])
def test_delay_margin_is_on_the_stability_boundary(loop, scale):
    """Loop stable at the margin, unstable at the next delay scanned; inf / nan at the ends."""
    model, K, L = loop
    K = scale * K
    T = 0.01

    def rad(tau):
        return radius(discrete_loop_matrix(model, model, K, L, T, tau))

    dm = delay_margin(model, model, K, L, T)
    if np.isnan(dm):
        assert rad(0.0) >= 1
    elif np.isinf(dm):
        assert rad(0.1) < 1 and rad(0.0) < 1
    else:
        assert rad(dm) < 1
        assert rad(_next_grid_point(dm)) >= 1
        assert all(rad(tau) < 1 for tau in np.arange(0.0, dm, 0.001))
