"""PNG figures of a run, drawn like the paper's generator-frequency figures (Figs. 5-19).

One line per generator, frequency in Hz against time in s, the attack start
marked; with a no-mitigation run, a second panel shows it on its own scale
(the paper shows the two cases as separate figures).  Matplotlib's Agg
backend only: no display needed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _axes_frequency(ax, t_s, f_hz, names, title, attack_s=None):
    for i, name in enumerate(names):
        ax.plot(t_s, f_hz[:, i], linewidth=1.0, label=name)
    if attack_s is not None:
        ax.axvline(attack_s, color="0.5", linestyle=":", linewidth=0.8)
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("Time (s)")
    ax.set_ylabel("Frequency (Hz)")
    ax.grid(True, linewidth=0.3)
    ax.ticklabel_format(axis="y", useOffset=False)
    if len(t_s):
        ax.set_xlim(float(t_s[0]), float(t_s[-1]))


def frequency_figure(path: str | Path, t_s, f_hz, names, *, title: str,
                     baseline: tuple | None = None, baseline_title: str = "no mitigation",
                     attack_s: float | None = None, ev: tuple | None = None) -> Path:
    """Write the generator-frequency PNG.

    Parameters
    ----------
    path : path of the PNG
    t_s : (T,) array       s
    f_hz : (T, g) array    generator frequencies, Hz
    names : g str
    title : str
    baseline : (t_s, f_hz), optional   the no-mitigation run, drawn in a second panel
    attack_s : float, optional         attack start, drawn as a dotted line
    ev : (t_s, p_total_mw), optional   total EV power, drawn in a bottom panel
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = 1 + (baseline is not None) + (ev is not None)
    fig, axes = plt.subplots(panels, 1, figsize=(8, 3.2 * panels), squeeze=False)
    axes = axes[:, 0]
    f_hz = np.asarray(f_hz)
    _axes_frequency(axes[0], np.asarray(t_s), f_hz, names, title, attack_s)
    k = 1
    if baseline is not None:
        _axes_frequency(axes[k], np.asarray(baseline[0]), np.asarray(baseline[1]), names,
                        baseline_title, attack_s)
        k += 1
    if ev is not None:
        ax = axes[k]
        ax.step(np.asarray(ev[0]), np.asarray(ev[1]), where="post", linewidth=1.0, color="C3")
        ax.set_title("EV power used by the defender (sum over buses)", fontsize=10)
        ax.set_xlabel("Time (s)")
        ax.set_ylabel("EV power (MW)")
        ax.grid(True, linewidth=0.3)
        if len(t_s):
            ax.set_xlim(float(t_s[0]), float(t_s[-1]))
    axes[0].legend(loc="upper right", fontsize=7, ncol=5, frameon=False)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
