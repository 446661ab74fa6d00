"""Disk margins at the plant input (paper section 5.1, eq. 48, Table 3).

Each EV channel ``j`` delivers ``F_j u_j`` instead of ``u_j`` with

    F_j = (1 + a (1 - sigma)/2 delta_j) / (1 - a (1 + sigma)/2 delta_j),  |delta_j| <= 1

(eq. 48).  The loop ``u = K x`` stays stable for every such ``F`` iff
``a < 1 / mu(S + (sigma - 1)/2 I)`` (Seiler, Packard and Gahinet, "An
introduction to disk margins", IEEE Control Systems 2020), where
``S = (I + L)^-1`` is the input sensitivity of ``L(s) = -K (sI - A)^-1 B``:

    S(s) = I + K (sI - A - B K)^-1 B.

Two margins are reported:

* **simultaneous multiloop** (all 38 channels perturbed at once,
  independently): ``a_multi = 1 / ||S + (sigma - 1)/2 I||_inf``.  The maximum
  singular value bounds the structured singular value from above, so this is
  a guaranteed (conservative) lower bound on the true multiloop disk margin;
  it is one state-space H-inf norm (SLICOT AB13DD), milliseconds.
* **loop-at-a-time** (channel ``j`` perturbed alone, the others nominal):
  ``a_j = 1 / ||S_jj + (sigma - 1)/2||_inf``, exact; the table gives the worst
  channel.

``control.disk_margins`` (python-control 0.10.2, mu upper bound by AB13MD on
a frequency grid) is the cross-check: it computes the multiloop margin with
the diagonal structure (less conservative than ours) but took 500 s for 38
loops on 200 frequencies, and a grid can miss the peak.
"""

from __future__ import annotations

import dataclasses
import math
import time

import control
import numpy as np

from .linear import as_matrix

#: Skews of the paper's Table 3.
SKEWS = (-2.0, -1.0, 0.0, 1.0, 2.0)


def gain_range(alpha: float, skew: float) -> tuple[float, float]:
    """Real-axis interval ``[F_min, F_max]`` of the disk (48) of size ``alpha``.

    Parameters
    ----------
    alpha : float
        Disk size ``a >= 0``.
    skew : float
        Skew ``sigma``.

    Returns
    -------
    (float, float)
        Smallest and largest stable gain factor.  ``F_min`` is clipped to 0
        once the disk contains 0 (the channel may then be switched off);
        ``F_max`` is ``inf`` once the disk reaches infinity.
    """
    if not alpha >= 0:
        raise ValueError(f"alpha: expected >= 0, got {alpha}")
    a, s = float(alpha), float(skew)
    num_lo, den_lo = 1 - a * (1 - s) / 2, 1 + a * (1 + s) / 2
    num_hi, den_hi = 1 + a * (1 - s) / 2, 1 - a * (1 + s) / 2
    lo = 0.0 if (num_lo <= 0 or den_lo <= 0) else num_lo / den_lo
    hi = math.inf if den_hi <= 0 else num_hi / den_hi
    return lo, hi


def sensitivity(A, B, K) -> control.StateSpace:
    """Input sensitivity ``S = I + K (sI - A - B K)^-1 B`` as a state-space system."""
    A = as_matrix("A", A, (None, None))
    n = A.shape[0]
    B = as_matrix("B", B, (n, None))
    K = as_matrix("K", K, (B.shape[1], n))
    return control.ss(A + B @ K, B, K, np.eye(B.shape[1]))


def _hinf(A, B, C, D, dt_s=None) -> float:
    sys = control.ss(A, B, C, D) if dt_s is None else control.ss(A, B, C, D, dt_s)
    return float(control.linfnorm(sys, tol=1e-9)[0])


@dataclasses.dataclass(frozen=True)
class DiskMarginTable:
    """Result of :func:`disk_margins`; one entry per skew in ``skews``.

    Attributes
    ----------
    skews : tuple of float
    multiloop_alpha : tuple of float
        Guaranteed simultaneous multiloop disk size ``1 / ||S + (s-1)/2 I||_inf``.
    multiloop_gain : tuple of (float, float)
        Its gain range ``(F_min, F_max)`` (every channel independently).
    loop_alpha : (len(skews), m) ndarray
        Loop-at-a-time disk size per channel.
    loop_gain : tuple of (float, float)
        Gain range of the worst channel, loop-at-a-time.
    worst_channel : tuple of str
        Name of that channel.
    compute_time_s : float
    """

    skews: tuple
    multiloop_alpha: tuple
    multiloop_gain: tuple
    loop_alpha: np.ndarray
    loop_gain: tuple
    worst_channel: tuple
    compute_time_s: float

    def to_dict(self) -> dict:
        """JSON-serializable form (``inf`` as the string 'inf')."""
        def f(x):
            x = float(x)
            return x if math.isfinite(x) else str(x)
        return {
            "kind": "disk margin at the plant input (eq. 48); multiloop = simultaneous, "
                    "independent perturbation of all channels (sigma_max bound, conservative); "
                    "loop = one channel at a time (worst channel)",
            "skews": [f(s) for s in self.skews],
            "multiloop_alpha": [f(a) for a in self.multiloop_alpha],
            "multiloop_gain_min": [f(g[0]) for g in self.multiloop_gain],
            "multiloop_gain_max": [f(g[1]) for g in self.multiloop_gain],
            "loop_alpha_min": [f(a) for a in self.loop_alpha.min(axis=1)],
            "loop_gain_min": [f(g[0]) for g in self.loop_gain],
            "loop_gain_max": [f(g[1]) for g in self.loop_gain],
            "worst_channel": list(self.worst_channel),
            "compute_time_s": self.compute_time_s,
        }

    def format(self) -> str:
        """Table 3 layout: one line per kind, ``min/max`` per skew."""
        head = "kind        " + " ".join(f"{'sigma=' + format(s, 'g'):>13s}" for s in self.skews)
        def row(name, gains):
            return f"{name:12s}" + " ".join(f"{g[0]:6.2f}/{g[1]:<6.2f}" for g in gains)
        return "\n".join([head, row("multiloop", self.multiloop_gain),
                          row("loop-at-time", self.loop_gain)])


def disk_margins(A, B, K, skews=SKEWS, input_names=None, loop_at_a_time: bool = True,
                 dt_s: float | None = None) -> DiskMarginTable:
    """Disk margins of ``u = K x`` at the plant input for each skew.

    Parameters
    ----------
    A : (n, n) array_like
        Plant state matrix, 1/s.
    B : (n, m) array_like
        Plant input matrix.
    K : (m, n) array_like
        State feedback, ``u = K x``.
    skews : sequence of float, optional
        Skews ``sigma`` (default -2, -1, 0, 1, 2 as in Table 3).
    input_names : sequence of str, optional
        Channel names for ``worst_channel`` (default ``u0, u1, ...``).
    loop_at_a_time : bool, optional
        Also compute the per-channel margins (m SISO H-inf norms per skew).
    dt_s : float, optional
        Sampled loop: ``A``, ``B`` are the ZOH ``Phi``, ``Gamma`` at this period and ``u_k =
        K x_k``; the sensitivity ``I + K (zI - Phi - Gamma K)^-1 Gamma`` is then discrete.

    Returns
    -------
    DiskMarginTable
        All disk sizes are 0 if ``A + B K`` is not Hurwitz.
    """
    t0 = time.perf_counter()
    A = as_matrix("A", A, (None, None))
    n = A.shape[0]
    B = as_matrix("B", B, (n, None))
    m = B.shape[1]
    K = as_matrix("K", K, (m, n))
    skews = tuple(float(s) for s in skews)
    names = tuple(input_names) if input_names is not None else tuple(f"u{j}" for j in range(m))
    if len(names) != m:
        raise ValueError(f"input_names: expected {m} names, found {len(names)}")
    Acl = A + B @ K
    ev = np.linalg.eigvals(Acl)
    stable = np.max(ev.real) < 0 if dt_s is None else np.max(np.abs(ev)) < 1
    multi, multi_gain, loop_gain, worst = [], [], [], []
    loop = np.zeros((len(skews), m))
    for i, s in enumerate(skews):
        d = (1 + s) / 2  # S + (s - 1)/2 I = ss(A + B K, B, K, (1 + s)/2 I)
        a = 1.0 / _hinf(Acl, B, K, d * np.eye(m), dt_s) if stable else 0.0
        multi.append(a)
        multi_gain.append(gain_range(a, s))
        if loop_at_a_time and stable:
            for j in range(m):
                loop[i, j] = 1.0 / _hinf(Acl, B[:, j:j + 1], K[j:j + 1, :], np.array([[d]]),
                                         dt_s)
        jw = int(np.argmin(loop[i])) if loop_at_a_time else 0
        worst.append(names[jw] if loop_at_a_time else "")
        loop_gain.append(gain_range(loop[i, jw], s) if loop_at_a_time else (math.nan, math.nan))
    return DiskMarginTable(skews=skews, multiloop_alpha=tuple(multi),
                           multiloop_gain=tuple(multi_gain), loop_alpha=loop,
                           loop_gain=tuple(loop_gain), worst_channel=tuple(worst),
                           compute_time_s=time.perf_counter() - t0)


def disk_margin_grid(A, B, K, skew: float, omega) -> float:
    """Cross-check: ``control.disk_margins`` (mu on a grid) of ``L = -K (sI - A)^-1 B``.

    Returns the disk size ``alpha``.  Slow for many loops (AB13MD per frequency).
    """
    A = as_matrix("A", A, (None, None))
    n = A.shape[0]
    B = as_matrix("B", B, (n, None))
    K = as_matrix("K", K, (B.shape[1], n))
    L = control.ss(A, B, -K, np.zeros((K.shape[0], B.shape[1])))
    dm, _, _ = control.disk_margins(L, np.asarray(omega, dtype=float), skew=skew)
    return float(dm)
