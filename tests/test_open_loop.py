"""A no-mitigation run without its control room (``controller.open_loop``): the plant, the
attacker and the recorder only, and the frequencies of the disabled defender's full graph."""

from __future__ import annotations

import json

import numpy as np
from itest_support import Bag, explain, irregular_counters, run_evshield, scenario

from evshield_base import contract


def test_open_loop_gives_the_disabled_defenders_frequencies(tmp_path, domain_id, real_gains):
    # seeded delays and EV uncertainty: the disabled defender's zeros stay zeros through the CMS
    over = dict(duration_s=8.0, controller__enabled=False, delays__type="gaussian",
                delays__mean_ms=4.0, delays__std_ms=2.0, delays__max_ms=8.0,
                uncertainty__ev_response=0.05)
    p1, full = run_evshield(scenario(domain_id, real_gains, **over), tmp_path / "full", "--quiet")
    assert p1.returncode == 0, explain(p1, full)
    p2, bare = run_evshield(scenario(domain_id, real_gains, controller__open_loop=True, **over),
                            tmp_path / "open", "--quiet")
    assert p2.returncode == 0, explain(p2, bare)
    runs = {d: json.loads((d / "run.json").read_text()) for d in (full, bare)}
    assert set(runs[bare]["pids"]) == {"recorder", "grid_sim", "attacker"}
    assert set(runs[full]["pids"]) == {"recorder", "grid_sim", "observer", "defender",
                                       "cms_ocpp_bridge", "attacker"}
    assert runs[bare]["open_loop"] is True and runs[full]["open_loop"] is False
    # the plant waited for the attacker alone and never for an absent CMS
    c = runs[bare]["counters"]
    assert c["ev_answers"] == "0" and c["attack_answers"] == "801" and c["absent_ev_frames"] == "0"
    assert irregular_counters(bare) == {} and irregular_counters(full) == {}
    a, b = Bag(full / "bag"), Bag(bare / "bag")
    (seq_a, t_a, f_a), (seq_b, t_b, f_b) = a.pmu(), b.pmu()
    assert len(seq_a) == len(seq_b) == 801
    assert np.array_equal(t_a, t_b) and np.array_equal(f_a, f_b)
    assert np.abs(f_b - contract.NOMINAL_FREQ_HZ).max() > 0.05        # the attack hit
    assert not b.messages.get(contract.EV_APPLIED.name) and not b.messages.get(contract.EV_COMMAND.name)
    assert all(np.all(x.values == 0.0) for x in a.applied())
    m_a, m_b = (json.loads((d / "metrics.json").read_text()) for d in (full, bare))
    assert m_a["overall"] == m_b["overall"] and m_a["generators"] == m_b["generators"]
    assert m_b["ev"]["energy_mwh"] == m_a["ev"]["energy_mwh"] == 0.0
