"""Modal analysis of a :class:`~offline_synthesis.linear.LinearModel`.

Electromechanical modes are the oscillatory eigenvalues whose right
eigenvectors are dominated by rotor-speed and rotor-angle states.  For each
one we report frequency (Hz), damping ratio, the participating generators
(normalized participation factors of their speed and angle states), and the
generators' mode shape in speed (which swing against which).
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np

from .linear import LinearModel

#: Frequency band of electromechanical modes, Hz.
EM_BAND_HZ = (0.1, 3.0)


@dataclasses.dataclass(frozen=True)
class Mode:
    """One electromechanical mode.

    Attributes
    ----------
    eigenvalue : complex     1/s (the one with positive imaginary part)
    freq_hz : float          imag / 2 pi
    damping_ratio : float    -real / |eigenvalue|
    participation : dict     generator -> normalized participation (max 1)
    group_a, group_b : tuple of str
        Generators swinging in phase (real part of the speed mode shape,
        relative to the largest, >= 0.25 resp. <= -0.25).
    kind : str               'inter-area' or 'local'
    """

    eigenvalue: complex
    freq_hz: float
    damping_ratio: float
    participation: dict
    group_a: tuple
    group_b: tuple
    kind: str


def _generator_of(state_name: str) -> str | None:
    """'omega GENROU 3' -> 'GENROU 3'; None for non-mechanical states."""
    m = re.match(r"^(omega|delta) (\S+ \S+)$", state_name)
    return m.group(2) if m else None


def electromechanical_modes(model: LinearModel, gen_names=None, band_hz=EM_BAND_HZ,
                            min_mech_share: float = 0.5) -> list[Mode]:
    """Electromechanical modes of ``model``, sorted by frequency.

    Parameters
    ----------
    model : LinearModel
        State names must follow ANDES's ``'omega GENROU k'`` convention.
    gen_names : sequence of str, optional
        Display names of the GENROU generators, in their order (other machines keep
        ANDES's names, e.g. ``'GENCLS 3'``).
    band_hz : (float, float)
        Frequency band searched, Hz.
    min_mech_share : float
        Minimum share of the mode's participation held by speed/angle states.

    Notes
    -----
    Participation factor of state k in mode i: ``|v_ki w_ik|`` with right
    eigenvectors ``v`` and left eigenvectors ``w = V^-1``.  A mode is called
    inter-area when at least half of the generators swing in it with a
    speed amplitude >= 0.25 of the largest, local otherwise.
    """
    w, V = np.linalg.eig(model.A)
    W = np.linalg.inv(V)
    P = np.abs(V * W.T)
    gens = sorted({g for g in map(_generator_of, model.state_names) if g},
                  key=lambda s: (s.split()[0] != "GENROU", int(s.split()[-1])))
    # gen_names name the GENROU machines (the PMUs' generators); classical machines (GENCLS)
    # keep ANDES's name
    display = {g: g for g in gens}
    if gen_names is not None:
        display.update(zip([g for g in gens if g.startswith("GENROU ")], gen_names))
    speed_idx = {g: model.state_names.index(f"omega {g}") for g in gens
                 if f"omega {g}" in model.state_names}
    modes = []
    for i, lam in enumerate(w):
        f = lam.imag / (2 * np.pi)
        if not band_hz[0] <= f <= band_hz[1]:
            continue
        part = {}
        for k, name in enumerate(model.state_names):
            g = _generator_of(name)
            if g:
                part[g] = part.get(g, 0.0) + P[k, i]
        share = sum(part.values()) / P[:, i].sum()
        if share < min_mech_share:
            continue
        top = max(part.values())
        part = {display[g]: v / top for g, v in sorted(part.items(), key=lambda kv: -kv[1])}
        shape = {display[g]: V[k, i] for g, k in speed_idx.items()}
        ref = max(shape.values(), key=abs)
        phase = {g: np.real(s / ref) for g, s in shape.items()}
        strong = [g for g in part if abs(phase[g]) >= 0.25]
        group_a = tuple(g for g in strong if phase[g] >= 0)
        group_b = tuple(g for g in strong if phase[g] < 0)
        kind = "inter-area" if 2 * len(strong) >= len(gens) else "local"
        modes.append(Mode(complex(lam), float(f), float(-lam.real / abs(lam)), part,
                          group_a, group_b, kind))
    return sorted(modes, key=lambda m: m.freq_hz)


def inter_area_mode(modes: list[Mode]) -> Mode | None:
    """The lowest-frequency inter-area mode, or None."""
    return next((m for m in modes if m.kind == "inter-area"), None)


def format_modes(modes: list[Mode], title: str = "") -> str:
    """Markdown table of modes."""
    lines = [f"**{title}**", ""] if title else []
    lines += ["| # | eigenvalue (1/s) | f (Hz) | damping ratio | kind | participating generators | swing groups |",
              "|---|---|---|---|---|---|---|"]
    for i, m in enumerate(modes, 1):
        top = ", ".join(f"{g} {v:.2f}" for g, v in list(m.participation.items())[:4])
        groups = f"{' '.join(m.group_a)} vs {' '.join(m.group_b) or '-'}"
        lines.append(f"| {i} | {m.eigenvalue.real:.3f} ± {m.eigenvalue.imag:.3f}j | {m.freq_hz:.3f} | "
                     f"{m.damping_ratio:.3f} | {m.kind} | {top} | {groups} |")
    return "\n".join(lines)
