"""The frequency-feedback dynamic attack against the committed gains: the linear microscope
(eigenvalues of grid + observer + defender + attack, sampled as it runs) and a run through the
ROS graph on four load buses that no study uses."""

import json

import numpy as np
import pytest

from attacker_node.core import attacker_model
from attacker_node.dynamic import design_frequency_feedback_attack
from evshield.studies import ATTACK4_BUSES, ATTACKER_PARAMS
from itest_support import GAIN_FILE, explain, run_evshield, scenario
from offline_synthesis.gainfile import load_gain_file
from offline_synthesis.linear import LinearModel, c2d_zoh
from offline_synthesis.verify import discrete_loop_matrix, sampled_io

#: Four EV (load) buses that neither the paper's attacks nor the studies attack.
OTHER_BUSES = [7, 15, 21, 27]
GAINS = ("mixed_robust", "h2_robust", "hinf_robust")


@pytest.fixture(scope="module")
def attacks(linear_model):
    full = LinearModel.load(linear_model)
    out = {}
    for name, buses, lam in (("attack 3", [3, 4, 24, 29], ATTACKER_PARAMS[3]["lambda_att"]),
                             ("attack 4", ATTACK4_BUSES, ATTACKER_PARAMS[4]["lambda_att"]),
                             ("other buses", OTHER_BUSES, ATTACKER_PARAMS[3]["lambda_att"])):
        own = attacker_model(full, buses)
        out[name] = (own, design_frequency_feedback_attack(own, lambda_att=lam))
    return full, out


@pytest.mark.parametrize("gain", GAINS)
@pytest.mark.parametrize("which", ["attack 3", "attack 4", "other buses"])
def test_defended_grid_is_stable_under_the_dynamic_attack(attacks, real_gains, gain, which):
    _, atk = attacks
    own, att = atk[which]
    g = load_gain_file(GAIN_FILE.with_name(gain))
    dt = float(g.frame_period_s)
    F = discrete_loop_matrix(own, g.observer_model(), g.K, g.L, dt)
    Bw, Cy = sampled_io(own, F.shape[0], dt)
    attacked = F - Bw @ att.K @ Cy                       # w_k = -K_att df_k, held over the frame
    radius = np.max(np.abs(np.linalg.eigvals(attacked)))
    assert radius < 1, f"{gain} under {which}: spectral radius {radius:.6f}"
    # the attack is real: without the defender the same loop is unstable, at its design rate
    Phi, Gd = c2d_zoh(own.A, own.Bd, dt)
    undefended = np.max(np.abs(np.linalg.eigvals(Phi - Gd @ att.K @ own.C)))
    assert np.log(undefended) / dt > att.lambda_att * 0.99


def test_dynamic_attack_on_other_buses_dies_out_through_the_graph(tmp_path, domain_id, real_gains,
                                                                  linear_model):
    """Frequency feedback on buses 7, 15, 21, 27 (linear plant whose attack loads are those
    buses' load columns), defender always engaged: it dies out; without mitigation it grows."""
    full = LinearModel.load(linear_model)
    own = attacker_model(full, OTHER_BUSES)
    plant = tmp_path / "plant_other_buses.npz"
    own.save(plant)
    sc = scenario(domain_id, real_gains, duration_s=25.0, compare_no_mitigation=True,
                  plant={"type": "linear", "model": str(plant)},
                  controller={"gain_file": str(real_gains), "always_engaged": True},
                  attack={"type": "dynamic", "start_s": 5.0, "magnitude_mw": 800.0,
                          "buses": OTHER_BUSES, "model": str(plant)},
                  nodes={"attacker": {"lambda_att": ATTACKER_PARAMS[3]["lambda_att"]}})
    proc, run_dir = run_evshield(sc, tmp_path, "--quiet", timeout=400)
    assert proc.returncode == 0, explain(proc, run_dir)
    m = json.loads((run_dir / "metrics.json").read_text())
    assert m["missed_deadlines"] == 0
    assert m["tail"]["max_abs_dev_hz"] <= 0.005
    base = m["no_mitigation"]["overall"]["max_abs_dev_hz"]
    assert base > 0.05                                   # unmitigated, the loads saturate
    assert m["reduction_pct"]["max"] >= 95
