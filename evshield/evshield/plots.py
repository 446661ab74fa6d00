"""PNG figures: a run's generator frequencies, drawn like the paper's Figs. 5-19, and the
curves and histograms of the studies (Figs. 3, 23, 26).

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
    plt = _pyplot()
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
    return _save(plt, fig, Path(path))


def _save(plt, fig, path: Path, dpi: int = 110, colors: int = 64) -> Path:
    """Render ``fig`` at ``dpi`` and write it as a PNG with an adaptive palette of ``colors``
    (line plots on white lose nothing visible and shrink about 4x, which keeps committed reports
    small); closes the figure.

    The Agg canvas's pixels are quantized directly: the same file, to the byte, as
    ``savefig(path, dpi=dpi)`` read back and quantized, without writing and reading a full-colour
    PNG in between (0.7-1.0 s -> 0.5-0.65 s for a run's three panels)."""
    from PIL import Image

    fig.set_dpi(dpi)
    fig.canvas.draw()
    rgb = Image.fromarray(np.asarray(fig.canvas.buffer_rgba())).convert("RGB")
    plt.close(fig)
    rgb.quantize(colors=colors, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)
    return path


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _finish(plt, fig, ax, path, title: str, xlabel: str, ylabel: str, legend: bool) -> Path:
    """Title, labels, grid and legend of a one-axes figure; save it as PNG and close it."""
    ax.set_title(title, fontsize=10)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, linewidth=0.3)
    if legend:
        ax.legend(fontsize=8, frameon=False)
    fig.tight_layout()
    return _save(plt, fig, Path(path))


def line_figure(path: str | Path, x, series: dict, *, xlabel: str, ylabel: str, title: str,
                hlines: dict | None = None, step: bool = False, marker: str = "o") -> Path:
    """One curve per entry of ``series`` (label -> (len(x),) array) against ``x``.

    ``hlines`` (label -> y) are drawn dashed, e.g. a no-mitigation level or a threshold.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    x = np.asarray(x, dtype=float)
    for label, y in series.items():
        if step:
            ax.step(x, np.asarray(y, dtype=float), where="post", linewidth=1.2, label=label)
        else:
            ax.plot(x, np.asarray(y, dtype=float), marker=marker, markersize=4, linewidth=1.2,
                    label=label)
    for i, (label, y) in enumerate((hlines or {}).items()):
        ax.axhline(y, color=f"C{len(series) + i}", linestyle="--", linewidth=1.0, label=label)
    return _finish(plt, fig, ax, path, title, xlabel, ylabel, legend=True)


def histogram_figure(path: str | Path, values, *, xlabel: str, title: str, bins: int = 60,
                     vlines: dict | None = None) -> Path:
    """Probability histogram of ``values`` (fraction of samples per bin), log count axis,
    with labelled vertical lines (label -> x), e.g. a percentile and a threshold."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    v = np.asarray(values, dtype=float).reshape(-1)
    ax.hist(v, bins=bins, weights=np.full(v.size, 1.0 / max(v.size, 1)), color="C0", alpha=0.8)
    ax.set_yscale("log")
    for i, (label, x) in enumerate((vlines or {}).items()):
        ax.axvline(x, color=f"C{i + 1}", linestyle="--", linewidth=1.0, label=label)
    return _finish(plt, fig, ax, path, title, xlabel, "probability", legend=bool(vlines))
