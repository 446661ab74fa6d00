"""A small synthetic grid model and gain set for tests and the smoke run (no ANDES).

``make_model`` gives a stable, lightly damped 10-generator LinearModel with the
contract's channel layout (38 EV inputs P/Q interleaved over the 19 EV buses,
4 attack inputs, 10 frequency-deviation outputs in Hz); ``make_gains`` an LQR
state feedback K (u = K x) and an observer gain L for it.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from evshield_base.contract import ATTACK_BUSES, EV_BUSES


def make_model(n_gen: int = 10, seed: int = 1):
    from offline_synthesis.linear import LinearModel

    rng = np.random.default_rng(seed)
    n = 2 * n_gen                                  # (angle-like, speed-like) per generator
    A = np.zeros((n, n))
    for g in range(n_gen):
        w = 2 * np.pi * (0.6 + 0.1 * g)            # 0.6 .. 1.5 Hz modes
        z = 0.05
        A[2 * g:2 * g + 2, 2 * g:2 * g + 2] = [[0.0, 1.0], [-w * w, -2 * z * w]]
    A += 0.02 * rng.standard_normal((n, n))        # weak coupling
    m, q = 2 * len(EV_BUSES), len(ATTACK_BUSES)
    B = np.zeros((n, m))
    B[1::2, 0::2] = -2e-4 * (1 + rng.random((n_gen, m // 2)))   # more load -> lower speed
    B[1::2, 1::2] = -2e-5 * rng.random((n_gen, m // 2))
    Bd = np.zeros((n, q))
    Bd[1::2, :] = -2e-4 * (1 + rng.random((n_gen, q)))
    C = np.zeros((n_gen, n))
    C[np.arange(n_gen), 2 * np.arange(n_gen) + 1] = 1.0         # Hz per speed state
    assert np.max(np.linalg.eigvals(A).real) < 0
    gens = [f"G{30 + g}" for g in range(n_gen)]
    return LinearModel(
        A=A, B=B, Bd=Bd, C=C, D=np.zeros((n_gen, m)), Dd=np.zeros((n_gen, q)),
        state_names=tuple(f"s{i}" for i in range(n)),
        input_names=tuple(f"{pq}_EV{b}_{u}" for b in EV_BUSES for pq, u in (("P", "MW"), ("Q", "Mvar"))),
        disturbance_names=tuple(f"P_ATK{b}_MW" for b in ATTACK_BUSES),
        output_names=tuple(f"df_{g}_Hz" for g in gens))


def make_gains(model, r_weight: float = 1e-6):
    """(K, L): LQR state feedback u = K x and a continuous observer gain L (A - L C stable)."""
    A, B, C = model.A, model.B, model.C
    n, m = B.shape
    X = scipy.linalg.solve_continuous_are(A, B, 100.0 * np.eye(n), r_weight * np.eye(m))
    K = -np.linalg.solve(r_weight * np.eye(m), B.T @ X)
    Y = scipy.linalg.solve_continuous_are(A.T, C.T, np.eye(n), 1e-2 * np.eye(C.shape[0]))
    L = Y @ C.T / 1e-2
    return K, L


def save_gains(stem, K, L, A, B, C, frame_period_s: float = 0.01, case_hash: str = "synthetic",
               controller: str = "synthetic"):
    """Write a real gain file (``offline_synthesis.gainfile``) for a full-order synthetic design.

    The "reduced" model is the model itself (T = I); verification figures are empty.
    """
    from offline_synthesis.gainfile import GainFile, save_gain_file
    from offline_synthesis.observer import discrete_observer

    A, B, C = (np.asarray(M, dtype=float) for M in (A, B, C))
    n, m = B.shape
    obs = discrete_observer(A, B, C, L, frame_period_s)
    gain = GainFile(
        K=np.asarray(K, float), L=np.asarray(L, float), Ar=A, Br=B,
        Bdr=np.zeros((n, len(ATTACK_BUSES))), Cr=C, T=np.eye(n), Ti=np.eye(n), Ad_obs=obs.Ad,
        Bd_obs=obs.Bd, Ld_obs=obs.Ld, frame_period_s=float(frame_period_s), controller=controller,
        robust=False, order=n, eps=0.0, lam=None, M=0.0, r_weight=0.0, case_hash=case_hash,
        model_digest="", solver="test", status="test", gamma2=None, rho=None, alpha=None,
        verification={}, margins=None,
        input_names=tuple(f"{pq}_EV{b}_{u}" for b in EV_BUSES for pq, u in (("P", "MW"), ("Q", "Mvar")))[:m],
        output_names=tuple(f"df_G{i}_Hz" for i in range(C.shape[0])),
        disturbance_names=tuple(f"P_ATK{b}_MW" for b in ATTACK_BUSES))
    return save_gain_file(stem, gain)[0]


def write_files(directory, frame_period_s: float = 0.01):
    """Write ``model.npz`` and the gain file ``gains`` (.npz + .json) into ``directory``."""
    from pathlib import Path

    directory = Path(directory)
    model = make_model()
    K, L = make_gains(model)
    model.save(directory / "model.npz")
    gains = save_gains(directory / "gains", K, L, model.A, model.B, model.C, frame_period_s)
    return directory / "model.npz", gains
