"""Synthetic stable systems for the offline_synthesis tests (no pytest fixtures here)."""

import numpy as np

from offline_synthesis.linear import LinearModel


def synthetic_model(n=10, m=6, q=2, p=3, seed=0, zeta=(0.02, 0.15)) -> LinearModel:
    """Random stable model: ``n`` states, ``m`` inputs, ``q`` attacks, ``p`` outputs."""
    rng = np.random.default_rng(seed)
    n_osc = n // 3
    blocks = []
    for _ in range(n_osc):
        w = 2 * np.pi * rng.uniform(0.3, 2.0)
        z = rng.uniform(*zeta)
        blocks.append(np.array([[-z * w, w], [-w, -z * w]]))
    blocks += [np.array([[-rng.uniform(0.3, 20.0)]]) for _ in range(n - 2 * n_osc)]
    J = np.zeros((n, n))
    i = 0
    for blk in blocks:
        k = blk.shape[0]
        J[i:i + k, i:i + k] = blk
        i += k
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    V = Q * rng.uniform(0.5, 2.0, size=n)
    A = V @ J @ np.linalg.inv(V)
    B = rng.normal(size=(n, m)) * 0.02
    B[:, 1::2] *= 0.3  # reactive-power channels act more weakly on frequency
    Bd = -rng.normal(size=(n, q)) * 0.02
    C = rng.normal(size=(p, n)) * 0.05
    return LinearModel(
        A=A, B=B, Bd=Bd, C=C, D=np.zeros((p, m)), Dd=np.zeros((p, q)),
        state_names=tuple(f"x{i}" for i in range(n)),
        input_names=tuple(f"{pq}_EV{k // 2 + 1}" for k, pq in zip(range(m), "PQ" * m)),
        disturbance_names=tuple(f"P_att{k + 1}" for k in range(q)),
        output_names=tuple(f"f_G{k + 1}" for k in range(p)))
