"""Tune the static-exciter case's IEEEST stabilizers by phase compensation.

The method is the classic one of Larsen & Swann ("Applying power system
stabilizers", IEEE Trans. PAS-100, 1981, parts I-III) and Kundur (*Power
System Stability and Control*, 1994, section 12.5): a speed-input
stabilizer makes a damping torque when its phase lead cancels the phase lag
of the exciter-machine loop ``GEP(s)``, the transfer function from the
stabilizer's injection point (the exciter's summing junction) to the
machine's electrical torque with every rotor angle and speed held constant.
Run::

    python -m offline_synthesis.pss_tuning

It prints ``GEP`` of each machine, the fitted lead-lag constants, the gain
sweep and the chosen data; ``case_build.PSS_PARAMS`` holds the result.

Steps
-----
1. ``GEP_i(j w)`` of every machine ``i`` from the full, unreduced DAE Jacobian
   of the case without stabilizers (:func:`exciter_torque_response`): the
   pencil ``s E - J`` with the rows and columns of every ``delta`` and
   ``omega`` removed, input at the row of exciter ``i``'s ``vi`` equation
   (where ANDES adds the stabilizer output ``vsout``), output the machine's
   electrical torque ``te``.
2. Stabilizer structure: IEEEST ``MODE = 1`` (rotor speed deviation, pu),
   the base case's 16 Hz filter (``A1``, ``A2``), washout
   ``s T5 / (1 + s T6)`` with ``T5 = T6 =`` :data:`WASHOUT_S`, two equal lead-lag
   stages ``(1 + s T1) / (1 + s T2)``, ``T3 = T1``, ``T4 = T2 =`` :data:`LAG_S`.
   Per machine, ``T1`` minimizes the squared phase error
   ``arg(F(jw) GEP_i(jw)) - TARGET_DEG`` over :data:`BAND_HZ` (:func:`fit_lead`):
   a slight under-compensation, :data:`TARGET_DEG` = -15 degrees, keeps a
   positive synchronizing torque (Larsen & Swann part III).
3. Gain: one ``KS`` for all machines (each on its own base), the smallest of
   :data:`GAIN_SWEEP` with every electromechanical mode damped >= 5 %
   (:func:`sweep_gain`, on the linearization of each variant).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
from pathlib import Path

import numpy as np

#: Band of the phase fit, Hz (inter-area to local modes).
BAND_HZ = (0.2, 2.0)
#: Target phase of the compensated loop F(jw) GEP(jw), degrees (slightly under-compensated).
TARGET_DEG = -15.0
#: Lag time constant of each lead-lag stage (T2 = T4), s.
LAG_S = 0.05
#: Washout time constants T5 = T6, s (Kundur's two-area example: 10 s).
WASHOUT_S = 10.0
#: Stabilizer gains tried, pu speed -> pu exciter input (machine base).
GAIN_SWEEP = (1.0, 2.0, 3.0, 5.0, 7.5, 10.0, 15.0, 20.0, 30.0)
#: Required damping ratio of every electromechanical mode with stabilizers.
MIN_DAMPING = 0.05


def dae_pencil(grid):
    """``(J, E, n)``: the full DAE Jacobian ``[[fx, fy], [gx, gy]]``, ``diag(Tf, 0)``, n states.

    ``grid`` must be initialized.  ``E z' = J z`` is the linearization of
    ``Tf x' = f(x, y), 0 = g(x, y)`` with ``z = (x, y)``, before any reduction.
    """
    from kvxopt import matrix

    ss = grid.system
    dae = ss.dae
    ss.j_update(models=ss.exist.pflow_tds)

    def dense(M):
        return np.array(matrix(M))

    J = np.block([[dense(dae.fx), dense(dae.fy)], [dense(dae.gx), dense(dae.gy)]])
    E = np.diag(np.concatenate([np.asarray(dae.Tf, dtype=float), np.zeros(dae.m)]))
    return J, E, dae.n


def exciter_torque_response(grid, freqs_hz) -> np.ndarray:
    """``GEP_i(j 2 pi f)``, shape (n_gen, n_freq): exciter input -> electrical torque.

    Every rotor angle and speed is held at its operating point; ``grid``
    (initialized, stabilizers out of service) must have one exciter with a
    ``vi`` input per machine, in machine order.
    """
    ss = grid.system
    J, E, n = dae_pencil(grid)
    frozen = np.concatenate([ss.GENROU.delta.a, ss.GENROU.omega.a])
    keep = np.setdiff1d(np.arange(J.shape[0]), frozen)
    Jk, Ek = J[np.ix_(keep, keep)], E[np.ix_(keep, keep)]
    pos = {int(z): i for i, z in enumerate(keep)}
    exc = ss.SEXS
    syn_of = list(exc.syn.v)
    out = np.empty((ss.GENROU.n, len(freqs_hz)), dtype=complex)
    for i, gen in enumerate(ss.GENROU.idx.v):
        k = syn_of.index(gen)
        b = np.zeros(keep.size)
        b[pos[n + int(exc.vi.a[k])]] = 1.0
        row = pos[n + int(ss.GENROU.te.a[i])]
        for j, f in enumerate(freqs_hz):
            out[i, j] = np.linalg.solve(2j * np.pi * f * Ek - Jk, b)[row]
    return out


def stabilizer_response(freqs_hz, T1, T2=LAG_S, T5=WASHOUT_S, T6=WASHOUT_S,
                        A1=None, A2=None) -> np.ndarray:
    """IEEEST's ``F(j w)`` / KS: filter, two equal lead-lags, washout."""
    from .case_build import PSS_A1_S, PSS_A2_S2

    A1 = PSS_A1_S if A1 is None else A1
    A2 = PSS_A2_S2 if A2 is None else A2
    s = 2j * np.pi * np.asarray(freqs_hz, dtype=float)
    return (1 / (1 + A1 * s + A2 * s ** 2)) * ((1 + s * T1) / (1 + s * T2)) ** 2 \
        * (s * T5 / (1 + s * T6))


def fit_lead(gep, freqs_hz, target_deg=TARGET_DEG, lag_s=LAG_S,
             candidates=np.round(np.arange(0.05, 1.0001, 0.005), 3)) -> tuple[float, float]:
    """``(T1, rms phase error in degrees)`` minimizing the phase error of ``F GEP`` in the band."""
    best = None
    for T1 in candidates:
        ph = np.degrees(np.angle(stabilizer_response(freqs_hz, T1, lag_s) * gep))
        err = float(np.sqrt(np.mean((ph - target_deg) ** 2)))
        if best is None or err < best[1]:
            best = (float(T1), err)
    return best


@dataclasses.dataclass(frozen=True)
class GainResult:
    """Modal figures of one stabilizer gain.

    Attributes
    ----------
    ks : float
    min_damping : float              smallest electromechanical damping ratio
    inter_area_hz, inter_area_damping : float
    n_modes : int                    electromechanical modes found
    spectral_abscissa : float        1/s
    """

    ks: float
    min_damping: float
    inter_area_hz: float
    inter_area_damping: float
    n_modes: int
    spectral_abscissa: float


def modal_summary(model, gen_names, ks=float("nan")) -> GainResult:
    """:class:`GainResult` of a linear model (electromechanical modes at 30 % mechanical share)."""
    from .modes import electromechanical_modes, inter_area_mode

    modes = electromechanical_modes(model, gen_names, min_mech_share=0.3)
    ia = inter_area_mode(modes)
    return GainResult(ks=float(ks), min_damping=min(m.damping_ratio for m in modes),
                      inter_area_hz=ia.freq_hz if ia else float("nan"),
                      inter_area_damping=ia.damping_ratio if ia else float("nan"),
                      n_modes=len(modes),
                      spectral_abscissa=float(np.linalg.eigvals(model.A).real.max()))


def pss_data(T1, ks) -> dict:
    """IEEEST parameters (``case_build.PSS_PARAMS`` form) for lead constants ``T1`` and gain ``ks``."""
    T1 = tuple(float(t) for t in T1)
    return dict(MODE=1, T1=T1, T2=LAG_S, T3=T1, T4=LAG_S, T5=WASHOUT_S, T6=WASHOUT_S,
                KS=float(ks))


def sweep_gain(T1, gains=GAIN_SWEEP, workdir=None) -> list[GainResult]:
    """Linearize the case with stabilizers of lead ``T1`` at each gain."""
    from .case_build import static_exciter_system, write_reproducible
    from .grid import GridCase

    out = []
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        path = Path(tmp) / "variant.xlsx"
        for ks in gains:
            write_reproducible(static_exciter_system(pss=pss_data(T1, ks)), path)
            grid = GridCase(path, pss=True)
            grid.init()
            out.append(modal_summary(grid.linearize(), grid.gen_names, ks))
    return out


def choose_gain(results, min_damping=MIN_DAMPING) -> GainResult:
    """The smallest gain with every electromechanical mode damped >= ``min_damping``."""
    ok = [r for r in results if r.min_damping >= min_damping and r.spectral_abscissa < 0]
    if not ok:
        raise RuntimeError(f"no gain of {[r.ks for r in results]} damps every "
                           f"electromechanical mode by {100 * min_damping:.0f} %")
    return min(ok, key=lambda r: r.ks)


def main(argv=None) -> int:
    """``python -m offline_synthesis.pss_tuning``: print the tuning and the chosen data."""
    from .case_build import static_exciter_system, write_reproducible
    from .grid import GridCase

    parser = argparse.ArgumentParser(prog="python -m offline_synthesis.pss_tuning",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--target-deg", type=float, default=TARGET_DEG)
    args = parser.parse_args(argv)

    freqs = np.linspace(BAND_HZ[0], BAND_HZ[1], 19)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "no_pss.xlsx"
        write_reproducible(static_exciter_system(), path)
        grid = GridCase(path, pss=False)
        grid.init()
        gep = exciter_torque_response(grid, freqs)
    print("## GEP(jw): exciter input -> electrical torque, angles and speeds fixed\n")
    shown = [0, 3, 6, 9, 12, 15, 18]
    print("| machine | " + " | ".join(f"{freqs[j]:.1f} Hz" for j in shown) + " | T1 (s) | rms phase error (°) |")
    print("|---|" + "---|" * (len(shown) + 2))
    T1 = []
    for i, name in enumerate(grid.gen_names):
        t1, err = fit_lead(gep[i], freqs, args.target_deg)
        T1.append(t1)
        print(f"| {name} | " + " | ".join(f"{abs(gep[i, j]):.1f} ∠{np.degrees(np.angle(gep[i, j])):.0f}°"
                                         for j in shown) + f" | {t1:.3f} | {err:.1f} |")
    print("\n## Gain sweep (every stabilizer the same KS)\n")
    print("| KS | min EM damping | inter-area f (Hz) | inter-area damping | EM modes | abscissa (1/s) |")
    print("|---|---|---|---|---|---|")
    results = sweep_gain(T1)
    for r in results:
        print(f"| {r.ks:g} | {r.min_damping:.3f} | {r.inter_area_hz:.3f} | "
              f"{r.inter_area_damping:.3f} | {r.n_modes} | {r.spectral_abscissa:.3f} |")
    best = choose_gain(results)
    print(f"\nchosen: KS = {best.ks:g}\nPSS_PARAMS update: {pss_data(T1, best.ks)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
