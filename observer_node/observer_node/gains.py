"""Reading gain files for the run-time nodes (same file in observer_node and defender_node).

No ROS import.
"""

from __future__ import annotations

import dataclasses

import numpy as np


class GainError(ValueError):
    """A gain file is missing, unreadable or for another case."""




@dataclasses.dataclass(frozen=True)
class Gains:
    """What the run-time nodes use from a gain file (see ``offline_synthesis.gainfile``).

    Attributes
    ----------
    K : (m, r) ndarray      u = K x_hat, MW / Mvar per state unit
    L : (r, p) ndarray      continuous observer gain
    Ar, Br, Cr : ndarray    reduced model (r, r), (r, m), (p, r)
    frame_period_s : float  frame period the gains were made for, s
    case_hash : str         identity of the grid case
    controller : str        controller name (h2, hinf, mixed, ...)
    """

    K: np.ndarray
    L: np.ndarray
    Ar: np.ndarray
    Br: np.ndarray
    Cr: np.ndarray
    frame_period_s: float
    case_hash: str
    controller: str


def load_gains(path: str, expected_case_hash: str | None = None) -> Gains:
    """Read a gain file with ``offline_synthesis.gainfile.load_gain_file``.

    When that module is not available, a plain ``.npz`` with arrays ``K, L,
    Ar, Br, Cr`` and scalars ``frame_period_s, case_hash, controller`` is read
    instead (the format the unit and smoke tests write).

    Raises
    ------
    GainError
        Missing/unreadable file, or ``case_hash`` differs from ``expected_case_hash``.
    """
    try:
        from offline_synthesis.gainfile import load_gain_file
    except ImportError:
        load_gain_file = None
    try:
        if load_gain_file is not None:
            gf = load_gain_file(path, expected_case_hash=expected_case_hash or None)
            return Gains(K=np.asarray(gf.K, float), L=np.asarray(gf.L, float),
                         Ar=np.asarray(gf.Ar, float), Br=np.asarray(gf.Br, float),
                         Cr=np.asarray(gf.Cr, float), frame_period_s=float(gf.frame_period_s),
                         case_hash=str(gf.case_hash), controller=str(getattr(gf, "controller", "")))
        with np.load(path, allow_pickle=False) as z:
            g = Gains(K=z["K"], L=z["L"], Ar=z["Ar"], Br=z["Br"], Cr=z["Cr"],
                      frame_period_s=float(z["frame_period_s"]), case_hash=str(z["case_hash"]),
                      controller=str(z["controller"]) if "controller" in z else "")
    except (OSError, KeyError, ValueError) as exc:
        raise GainError(f"gain file {path}: {exc}") from None
    if expected_case_hash and g.case_hash != expected_case_hash:
        raise GainError(f"gain file {path} is for case {g.case_hash[:12]}, expected "
                            f"{expected_case_hash[:12]}")
    return g


def save_test_gains(path: str, K, L, Ar, Br, Cr, frame_period_s: float, case_hash: str = "test",
                    controller: str = "test") -> None:
    """Write the plain ``.npz`` gain format read by :func:`load_gains` (tests only)."""
    np.savez(path, K=K, L=L, Ar=Ar, Br=Br, Cr=Cr, frame_period_s=frame_period_s,
             case_hash=case_hash, controller=controller)
