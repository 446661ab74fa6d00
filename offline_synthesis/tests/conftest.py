"""Synthetic stand-ins for the grid model (the real one needs ANDES and minutes).

``synthetic_model`` builds a stable system with lightly damped oscillatory
modes (damping ratio 2-15 %, 0.3-2 Hz, like inter-area and local
electromechanical modes) and a few real modes, in a random well-conditioned
basis, with grid-like channel names and magnitudes (Hz per MW ~ 1e-3).
"""

from __future__ import annotations

import pytest
from synthetic_systems import synthetic_model

from offline_synthesis.linear import LinearModel


@pytest.fixture
def small_model() -> LinearModel:
    """10 states, 6 inputs (3 EV buses), 2 attacks, 3 outputs."""
    return synthetic_model(n=10, m=6, q=2, p=3, seed=1)


@pytest.fixture
def medium_model() -> LinearModel:
    """24 states, 8 inputs, 2 attacks, 4 outputs (reduction tests)."""
    return synthetic_model(n=24, m=8, q=2, p=4, seed=2)
