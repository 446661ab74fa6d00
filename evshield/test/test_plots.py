"""The generator-frequency PNG."""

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
