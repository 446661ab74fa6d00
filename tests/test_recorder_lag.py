"""A recorder still behind when the run finishes: the frames it has not taken die with the
plant's process, so the plant stays (``finish_drain_s``) until the bag holds every PMU frame;
without that wait the run fails with one line instead of leaving an incomplete bag.

Seen with ``study --jobs 2`` on 2 cores: two chains at SCHED_FIFO starved both recorders,
one of them was 121 frames behind when its plant exited, and the row's metrics came from the
first 3.8 s of a 5 s run.  Here the recorder is stopped (SIGSTOP) for the last second of a
short lock-step run on the linear plant and resumed 1.5 s later.
"""

from __future__ import annotations

import signal
import threading

import numpy as np
from itest_support import Bag, scenario

from evshield import scenario as scenario_mod
from evshield import session

END_S, STOP_AT_S, STOPPED_S = 3.0, 2.0, 1.5


def lagging_run(tmp_path, domain_id, gain, **nodes):
    sc = scenario(domain_id, gain, duration_s=END_S, attack__start_s=1.0, nodes__grid_sim=nodes)
    run_dir = tmp_path / "run"
    stopped = []

    def on_tick(graph, group):
        if not stopped and graph.sim_ns >= STOP_AT_S * 1e9:
            rec = group["recorder"]
            rec.signal(signal.SIGSTOP)
            stopped.append(threading.Timer(STOPPED_S, rec.signal, (signal.SIGCONT,)))
            stopped[0].start()

    try:
        out = session.run_once(scenario_mod.from_dict(sc, base_dir=tmp_path), run_dir,
                               progress=False, on_tick=on_tick)
    finally:
        for timer in stopped:
            timer.join()
    assert stopped, "the run ended before the recorder was stopped"
    return out


def test_the_plant_waits_for_a_lagging_recorder(tmp_path, domain_id, real_gains):
    out = lagging_run(tmp_path, domain_id, real_gains)
    assert out.ok, out.error
    seq, _, _ = Bag(out.bag_dir).pmu()
    n = int(END_S / 0.01) + 1
    assert seq.size == n and np.all(np.diff(seq) == 1), (seq.size, n)


def test_without_the_wait_the_run_fails_instead_of_an_incomplete_bag(tmp_path, domain_id,
                                                                    real_gains, monkeypatch):
    # the launcher's own wait for the recorder, shortened: the frames are gone with the plant
    monkeypatch.setattr(session, "RECORDER_DRAIN_S", 2.0 * STOPPED_S)
    out = lagging_run(tmp_path, domain_id, real_gains, finish_drain_s=0.0)
    assert not out.ok
    assert "the recorder holds" in out.error and "the bag is incomplete" in out.error, out.error
    assert "\n" not in out.error
    seq, _, _ = Bag(out.bag_dir).pmu()
    assert seq.size < int(END_S / 0.01) + 1          # what was lost, and why the run failed
