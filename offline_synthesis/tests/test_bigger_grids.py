"""NPCC 140-bus and WECC 179-bus through the case pipeline (issue 12): each case file loads its
ANDES case (PSS/E raw + dyr with the documented fixes), linearizes to a Hurwitz model equal to
the committed one, and the model follows the nonlinear plant for a 50 MW load step (< 2 %
relative RMS, the check every case passes).  Cost: about 15 s on one core."""

import numpy as np
import pytest

from offline_synthesis.case_spec import load_case_spec
from offline_synthesis.grid import GridCase
from offline_synthesis.linear import LinearModel
from step_check import assert_same_system, step_against_linear


@pytest.fixture(scope="module", params=["npcc", "wecc"])
def grid(request):
    g = GridCase(request.param)
    g.init()
    return g, g.linearize()


def test_the_linearization_is_hurwitz_and_the_committed_model(grid):
    g, model = grid
    spec = g.spec
    assert np.linalg.eigvals(model.A).real.max() < -0.005          # the fixes took (README.md)
    assert model.n_inputs == 2 * len(spec.ev_buses) and model.n_outputs == len(g.gen_names)
    assert len(set(g.gen_names)) == len(g.gen_names)                # two machines on a bus differ
    assert_same_system(LinearModel.load(spec.linear_model), model)


def test_a_small_load_step_follows_the_linear_model(grid):
    g0, model = grid
    g = GridCase(g0.spec)
    w = np.full(len(g.attack_buses), 50.0 / len(g.attack_buses))
    y_nl, err = step_against_linear(g, model, w)
    assert np.abs(y_nl).max() > 1e-3                                # the step moved the grid
    assert err < 0.02


@pytest.mark.parametrize("name, fix", [("npcc", "IEEEX1"), ("wecc", "IEEEST")])
def test_without_its_fix_the_case_has_an_unstable_mode(name, fix):
    import dataclasses

    spec = load_case_spec(name)
    bare = dataclasses.replace(spec, changes=tuple(c for c in spec.changes if c.model != fix))
    g = GridCase(bare)
    g.init()
    assert np.linalg.eigvals(g.linearize().A).real.max() > 0.005
