"""The static-exciter New England case (issue 13): data, modal targets, linearization checks.

Targets (issue 13): without stabilizers at least one electromechanical mode
is damped below 3 % (or unstable); with them every electromechanical mode is
damped >= 5 % and the inter-area mode 5-10 %.  The linearization is checked
against the generalized eigenvalues of the full, unreduced DAE Jacobian (for
both cases: ANDES's state folding once froze IEEEST inputs) and against the
nonlinear simulation (50 MW step, < 2 % relative RMS, as ``test_grid.py``
does for the base case).  Cost: about 40 s on one core.
"""

import numpy as np
import pytest
import scipy.linalg

from offline_synthesis import case_build
from offline_synthesis.grid import DEFAULT_CASE, LOAD_BUSES, GridCase, case_digest
from offline_synthesis.linear import LinearModel
from offline_synthesis.modes import electromechanical_modes, inter_area_mode
from offline_synthesis.pss_tuning import dae_pencil
from step_check import assert_same_system, step_against_linear

CASE = DEFAULT_CASE.parent / "ieee39_static_exciters.xlsx"
LINEAR = DEFAULT_CASE.parent / "ieee39_linear_static_exciters.npz"
GAIN = DEFAULT_CASE.parent.parent / "gains" / "mixed_robust_static_exciters"
DT_S = 0.01


@pytest.fixture(scope="module", params=[False, True], ids=["no-pss", "pss"])
def linearized(request):
    g = GridCase(CASE, pss=request.param)
    g.init()
    return request.param, g, g.linearize()


def em_modes(grid, model):
    # 30 % mechanical share: with stabilizers some swing modes share their
    # eigenvectors with PSS states; all 9 of the 10-machine grid must be found
    modes = electromechanical_modes(model, grid.gen_names, min_mech_share=0.3)
    assert len(modes) >= 9
    return modes


def test_case_file_rebuilds_to_the_same_bytes(tmp_path):
    out = case_build.build_static_exciters(tmp_path / "case.xlsx")
    assert out.read_bytes() == CASE.read_bytes()


def test_same_network_loads_machines_and_governor_droops():
    base, new = case_build.load_system(DEFAULT_CASE), case_build.load_system(CASE)
    for model in ("Bus", "Line", "PQ", "PV", "Slack", "Shunt", "GENROU"):
        for name, param in getattr(base, model).num_params.items():
            np.testing.assert_array_equal(getattr(getattr(new, model), name).v, param.v,
                                          err_msg=f"{model}.{name}")
    for name in ("R", "VMAX", "VMIN", "Dt", "syn"):
        assert list(getattr(new.TGOV1N, name).v) == list(getattr(base.TGOV1N, name).v)
    for name, value in case_build.GOVERNOR_PARAMS.items():
        assert list(getattr(new.TGOV1N, name).v) == [value] * 10
    assert new.IEEEX1.n == 0 and new.SEXS.n == 10 and new.IEEEST.n == 10
    assert sorted(new.SEXS.syn.v) == sorted(base.GENROU.idx.v)
    assert list(new.SEXS.K.v) == [200.0] * 10
    assert set(new.IEEEST.avr.v) == set(new.SEXS.idx.v)
    assert list(new.IEEEST.T1.v) == list(case_build.PSS_PARAMS["T1"])


def test_without_pss_a_swing_mode_is_unstable_or_below_3_percent():
    g = GridCase(CASE, pss=False)
    g.init()
    modes = em_modes(g, g.linearize())
    assert min(m.damping_ratio for m in modes) < 0.03


def test_with_pss_every_swing_mode_5_percent_and_inter_area_5_to_10(linearized):
    pss, g, model = linearized
    if not pss:
        pytest.skip("targets with stabilizers")
    assert np.linalg.eigvals(model.A).real.max() < 0
    modes = em_modes(g, model)
    assert min(m.damping_ratio for m in modes) >= 0.05
    ia = inter_area_mode(modes)
    assert ia is not None and "G39" in ia.group_a + ia.group_b
    assert 0.05 <= ia.damping_ratio <= 0.10


def full_dae_eigenvalues(grid):
    """Finite generalized eigenvalues of (J, E), the unreduced DAE pencil."""
    J, E, _ = dae_pencil(grid)
    w = scipy.linalg.eigvals(J, E)
    return w[np.isfinite(w) & (np.abs(w) < 1e6)]


@pytest.mark.parametrize("case", [DEFAULT_CASE, CASE], ids=["evshield", "static-exciters"])
@pytest.mark.parametrize("pss", [False, True], ids=["no-pss", "pss"])
def test_linearization_matches_the_full_dae_pencil(case, pss):
    """Every eigenvalue of A is one of the DAE pencil's, and the swing modes are all there."""
    g = GridCase(case, pss=pss)
    g.init()
    model = g.linearize()
    ref = full_dae_eigenvalues(g)
    lam = np.linalg.eigvals(model.A)
    gap = np.array([np.min(np.abs(ref - x)) / max(1.0, abs(x)) for x in lam])
    assert gap.max() < 1e-6
    # the other way: every pencil mode in the swing band is a mode of A (the
    # frozen-input bug left the true ones out and kept shifted copies)
    band = ref[(ref.imag > 2 * np.pi * 0.1) & (ref.imag < 2 * np.pi * 3.0)]
    for x in band:
        assert np.min(np.abs(lam - x)) / abs(x) < 1e-6, x
    # the pencil's only finite modes that A lacks: the angle-reference zero mode
    # and inert states removed on purpose (real, non-oscillatory)
    assert ref.size - lam.size <= 10


def test_linear_matches_nonlinear_50mw_step_bus4(linearized):
    pss, _, model = linearized
    if not pss:
        pytest.skip("the PSS model is the one committed and used for synthesis")
    y_nl, rel_rms = step_against_linear(GridCase(CASE, pss=True), model,
                                        np.array([0.0, 50.0, 0.0, 0.0]), dt_s=DT_S)
    assert y_nl.min() < -0.01  # the step really moved the frequency
    assert rel_rms < 0.02


def test_exciter_output_limits_bind_and_hold():
    """800 MW over buses 3, 4, 24, 29 without stabilizers: the swings grow until the
    exciters sit on their ceiling or floor, and the field voltage they apply (``vout``,
    the machines' ``vf``) does not go past them."""
    g = GridCase(CASE, pss=False)
    g.init()
    sexs = g.system.SEXS
    state, out = np.asarray(sexs.LAW_y.a), np.asarray(sexs.vout.a)
    emax, emin = np.asarray(sexs.EMAX.v), np.asarray(sexs.EMIN.v)
    g.set_attack([200.0] * 4)
    binding = 0
    worst = 0.0
    for k in range(int(10.0 / DT_S)):
        g.advance((k + 1) * DT_S)
        x, v = g.system.dae.x[state], g.system.dae.y[out]
        binding += bool(np.any((x >= emax - 1e-6) | (x <= emin + 1e-6)))
        worst = max(worst, float(np.max(v - emax)), float(np.max(emin - v)))
    assert binding >= 50          # on a limit for at least 0.5 s in all
    assert worst < 0.05           # pu past a limit, at most (Newton tolerance)


def test_committed_linear_model_is_the_fresh_linearization(linearized):
    pss, _, fresh = linearized
    if not pss:
        pytest.skip("the committed model has the stabilizers in service")
    assert_same_system(LinearModel.load(LINEAR), fresh)


def test_gain_is_tied_to_its_case():
    """The gain made for this case names its case digest and is refused on the other one."""
    from offline_synthesis.errors import GainFileError
    from offline_synthesis.gainfile import load_gain_file

    own = case_digest(CASE, pss=True, ev_buses=LOAD_BUSES)
    other = case_digest(DEFAULT_CASE, pss=True, ev_buses=LOAD_BUSES)
    gain = load_gain_file(GAIN, own)
    assert gain.model_digest == LinearModel.load(LINEAR).digest()
    with pytest.raises(GainFileError) as err:
        load_gain_file(GAIN, other)
    assert "\n" not in str(err.value) and other in str(err.value)
    with pytest.raises(GainFileError):
        load_gain_file(GAIN.parent / "mixed_robust", own)


def test_pss_tuning_reproduces_the_committed_stabilizer_data():
    """pss_tuning's phase fit gives the committed lead constants, and its gain rule KS = 3
    (KS = 2 leaves a swing mode below 5 %); the full sweep is ``python -m offline_synthesis.pss_tuning``."""
    from offline_synthesis import pss_tuning as pt

    g = GridCase(CASE, pss=False)
    g.init()
    freqs = np.linspace(pt.BAND_HZ[0], pt.BAND_HZ[1], 19)
    gep = pt.exciter_torque_response(g, freqs)
    # GEP lags (the loop the stabilizer must compensate) and grows with frequency
    lag = -np.degrees(np.angle(gep))
    assert np.all(lag[:, -1] > lag[:, 0]) and np.all(lag[:, -1] > 60)
    lead = tuple(pt.fit_lead(gep[i], freqs)[0] for i in range(gep.shape[0]))
    assert lead == case_build.PSS_PARAMS["T1"] == case_build.PSS_PARAMS["T3"]
    results = pt.sweep_gain(lead, gains=(2.0, 3.0))
    assert results[0].min_damping < pt.MIN_DAMPING <= results[1].min_damping
    assert pt.choose_gain(results).ks == case_build.PSS_PARAMS["KS"]
    assert pt.pss_data(lead, 3.0).items() <= case_build.PSS_PARAMS.items()
