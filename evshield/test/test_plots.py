"""The generator-frequency PNG and the studies' curves and histogram."""

import numpy as np

from evshield.plots import frequency_figure


def test_png_is_written(tmp_path):
    t = np.arange(0, 10, 0.01)
    f = 60 - 0.01 * np.outer(np.clip(t - 5, 0, None), np.linspace(0.8, 1.2, 10))
    names = [f"G{i}" for i in range(30, 40)]
    p = frequency_figure(tmp_path / "f.png", t, f, names, title="test", attack_s=5.0,
                         baseline=(t, 60 + 2 * (f - 60)), ev=(t, np.sin(t)))
    data = p.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


def test_study_curves_and_histogram_are_written(tmp_path):
    from evshield.plots import histogram_figure, line_figure

    line = line_figure(tmp_path / "fig26.png", [0, 50, 100], {"robust mixed": [0.35, 0.13, 0.04]},
                       xlabel="resources (%)", ylabel="max |Δf| (Hz)", title="Fig. 26",
                       hlines={"no mitigation": 0.35})
    hist = histogram_figure(tmp_path / "fig23.png", np.random.default_rng(0).gamma(9, 0.002, 5000),
                            xlabel="per-minute max |Δf| (Hz)", title="Fig. 23",
                            vlines={"threshold": 0.03})
    for png in (line, hist):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 4_000


def test_png_is_savefig_quantized_to_the_byte(tmp_path):
    """The Agg pixels quantized directly make the file savefig's PNG read back and quantized
    would make (the full-colour PNG between them is skipped)."""
    from PIL import Image

    from evshield import plots

    plt = plots._pyplot()

    def figure():
        fig, ax = plt.subplots(figsize=(7, 4))
        t = np.arange(0, 30, 0.01)
        for i in range(10):
            ax.plot(t, 60 + 0.001 * i * np.sin(t + i), linewidth=1.0, label=f"G{30 + i}")
        ax.legend(fontsize=7, ncol=5, frameon=False)
        fig.tight_layout()
        return fig

    fig = figure()
    fig.savefig(tmp_path / "ref.png", dpi=110)
    plt.close(fig)
    with Image.open(tmp_path / "ref.png") as im:
        im.convert("RGB").quantize(colors=64, method=Image.Quantize.MEDIANCUT).save(
            tmp_path / "ref.png", optimize=True)
    plots._save(plt, figure(), tmp_path / "new.png")
    assert (tmp_path / "new.png").read_bytes() == (tmp_path / "ref.png").read_bytes()
