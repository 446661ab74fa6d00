"""The committed robust mixed gains meet the case studies' reduction goals on the linear loop.

The microscope of the nonlinear rows: each gain's sampled full-order loop (observer on frames,
as observer_node runs it) under the paper's attacks, as ``evshield synthesize --tune`` judges
it, against the same loop without feedback.  On both New England cases the nonlinear rows of
the reports agree with these figures to about half a percent (README, *Both grids*), so a gain
that misses a goal here misses it in the study too.
"""

from pathlib import Path

import pytest

from evshield.cmd_synthesize import paper_attacks
from evshield.studies import REDUCTION_GOALS_PCT
from offline_synthesis.gainfile import load_gain_file
from offline_synthesis.linear import LinearModel
from offline_synthesis.tune import reductions

PKG = Path(__file__).resolve().parents[2] / "offline_synthesis" / "offline_synthesis"

GAINS = [("ieee39_linear", "mixed_robust"),
         ("ieee39_linear_static_exciters", "mixed_robust_static_exciters")]


@pytest.mark.parametrize("model, gain", GAINS, ids=[g for _, g in GAINS])
def test_robust_mixed_gain_meets_the_reduction_goals(model, gain):
    full = LinearModel.load(PKG / "case" / f"{model}.npz")
    g = load_gain_file(PKG / "gains" / gain)
    assert g.model_digest == full.digest()   # the gain was made on this model
    attacks, _ = paper_attacks(full, g.frame_period_s)
    red = reductions(full, g, attacks)
    assert {"attack 1", "attack 2", "attack 3"} <= set(red)
    misses = [f"{name}: {mx:.2f} / {me:.2f} % (goals {REDUCTION_GOALS_PCT[int(name[-1])]})"
              for name, (mx, me) in red.items()
              if mx < REDUCTION_GOALS_PCT[int(name[-1])][0] + 0.3
              or me < REDUCTION_GOALS_PCT[int(name[-1])][1] + 0.3]
    assert not misses, f"{gain} misses (with a 0.3 % margin for the nonlinear plant): {misses}"
