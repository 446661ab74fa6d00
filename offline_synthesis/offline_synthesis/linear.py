"""Linear state-space model of the grid with named, unit-carrying channels.

The model is

    x' = A x + B u + Bd w
    y  = C x + D u + Dd w

with ``u`` the EV set-point changes (MW / Mvar, ordered P1, Q1, P2, Q2, ...
over the EV buses), ``w`` the attack load per attacked bus (MW, positive =
more load) and ``y`` the generator frequency deviations (Hz).  The time
unit is seconds.  States are deviations from the operating point in
ANDES's per-unit on the 100 MVA system base (rotor speeds in pu, angles in
rad), and are only meaningful through ``C``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np
import scipy.linalg

from .errors import DimensionError


def as_matrix(name: str, M, shape: tuple[int | None, int | None]) -> np.ndarray:
    """Return ``M`` as a 2-D float array, checking its shape.

    Parameters
    ----------
    name : str
        Name used in the error message.
    M : array_like
        The matrix.
    shape : (int or None, int or None)
        Expected shape; ``None`` accepts any size on that axis.

    Raises
    ------
    DimensionError
        If the shape does not match.
    """
    arr = np.array(M, dtype=float, ndmin=2)
    if arr.ndim != 2 or any(e is not None and e != f for e, f in zip(shape, arr.shape)):
        want = "x".join("*" if e is None else str(e) for e in shape)
        raise DimensionError(f"{name}: expected shape {want}, found {arr.shape}")
    return arr


@dataclasses.dataclass(frozen=True)
class LinearModel:
    """Continuous-time LTI grid model.

    Attributes
    ----------
    A : (n, n) array     state matrix, 1/s
    B : (n, m) array     EV inputs, per MW (P) or Mvar (Q)
    Bd : (n, q) array    attack inputs, per MW
    C : (p, n) array     outputs, Hz per state unit
    D : (p, m) array     Hz per MW/Mvar (zero for this grid)
    Dd : (p, q) array    Hz per MW (zero for this grid)
    state_names, input_names, disturbance_names, output_names : tuple of str
    """

    A: np.ndarray
    B: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    D: np.ndarray
    Dd: np.ndarray
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    disturbance_names: tuple[str, ...]
    output_names: tuple[str, ...]

    def __post_init__(self):
        A = as_matrix("A", self.A, (None, None))
        n = A.shape[0]
        as_matrix("A", A, (n, n))
        B = as_matrix("B", self.B, (n, None))
        Bd = as_matrix("Bd", self.Bd, (n, None))
        C = as_matrix("C", self.C, (None, n))
        p, m, q = C.shape[0], B.shape[1], Bd.shape[1]
        D = as_matrix("D", self.D, (p, m))
        Dd = as_matrix("Dd", self.Dd, (p, q))
        for field, val in zip("A B Bd C D Dd".split(), (A, B, Bd, C, D, Dd)):
            object.__setattr__(self, field, val)
        for field, size in (("state_names", n), ("input_names", m),
                            ("disturbance_names", q), ("output_names", p)):
            names = tuple(getattr(self, field))
            if len(names) != size:
                raise DimensionError(f"{field}: expected {size} names, found {len(names)}")
            object.__setattr__(self, field, names)

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.B.shape[1]

    @property
    def n_outputs(self) -> int:
        return self.C.shape[0]

    def digest(self) -> str:
        """SHA-256 of the matrices and channel names (hex), for gain-file checks."""
        h = hashlib.sha256()
        for M in (self.A, self.B, self.Bd, self.C, self.D, self.Dd):
            h.update(np.ascontiguousarray(np.round(M, 12)).tobytes())
        h.update(json.dumps([self.state_names, self.input_names,
                             self.disturbance_names, self.output_names]).encode())
        return h.hexdigest()

    def save(self, path: str | Path) -> None:
        """Write the model to an ``.npz`` file (compressed)."""
        np.savez_compressed(path, A=self.A, B=self.B, Bd=self.Bd, C=self.C, D=self.D, Dd=self.Dd,
                 names=np.array(json.dumps({
                     "state_names": self.state_names, "input_names": self.input_names,
                     "disturbance_names": self.disturbance_names,
                     "output_names": self.output_names})))

    @classmethod
    def load(cls, path: str | Path) -> "LinearModel":
        """Read a model written by :meth:`save`."""
        with np.load(path, allow_pickle=False) as z:
            names = json.loads(str(z["names"]))
            return cls(A=z["A"], B=z["B"], Bd=z["Bd"], C=z["C"], D=z["D"], Dd=z["Dd"], **names)


def c2d_zoh(A, B, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization.

    Parameters
    ----------
    A : (n, n) array_like
    B : (n, m) array_like
    dt_s : float
        Sample period, seconds (> 0).

    Returns
    -------
    Ad : (n, n) ndarray
        ``expm(A dt)``.
    Bd : (n, m) ndarray
        ``int_0^dt expm(A s) ds B``.
    """
    A = as_matrix("A", A, (None, None))
    n = A.shape[0]
    B = as_matrix("B", B, (n, None))
    if not dt_s > 0:
        raise ValueError(f"dt_s must be positive, got {dt_s}")
    m = B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = scipy.linalg.expm(M * dt_s)
    return E[:n, :n], E[:n, n:]
