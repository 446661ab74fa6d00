"""A recorder still behind when the run finishes: the frames it has not taken die with the
plant's process, so the plant stays (``finish_drain_s``) until the bag holds every PMU frame,
and every node leaves only once its subscribers have acknowledged what it published
(``evshield_base.rosnode.wait_for_acks``, at most ``ACK_WAIT_S``); a recorder behind both
fails the run with one line instead of leaving an incomplete bag.

Seen with ``study --jobs 2`` on 2 cores: two chains at SCHED_FIFO starved both recorders,
one of them was 121 frames behind when its plant exited, and the row's metrics came from the
first 3.8 s of a 5 s run.  The other nodes' messages it had not taken died with their
processes too (a row's bag held EV answers 0-82 of 501: no EV energy in the report).  Here
the recorder is stopped (SIGSTOP) for the last second of a short lock-step run on the linear
plant and resumed 1.5 s later (3.5 s later for the failure).
"""

from __future__ import annotations

import signal
import threading

import numpy as np
from itest_support import Bag, scenario

from evshield_base import contract as ct
from evshield_base.rosnode import ACK_WAIT_S

from evshield import scenario as scenario_mod
from evshield import session

END_S, STOP_AT_S, STOPPED_S = 3.0, 2.0, 1.5


def lagging_run(tmp_path, domain_id, gain, stopped_s: float = STOPPED_S, **nodes):
    sc = scenario(domain_id, gain, duration_s=END_S, attack__start_s=1.0, nodes__grid_sim=nodes)
    run_dir = tmp_path / "run"
    stopped = []

    def on_tick(graph, group):
        if not stopped and graph.sim_ns >= STOP_AT_S * 1e9:
            rec = group["recorder"]
            rec.signal(signal.SIGSTOP)
            stopped.append(threading.Timer(stopped_s, rec.signal, (signal.SIGCONT,)))
            stopped[0].start()

    try:
        out = session.run_once(scenario_mod.from_dict(sc, base_dir=tmp_path), run_dir,
                               progress=False, on_tick=on_tick)
    finally:
        for timer in stopped:
            timer.join()
    assert stopped, "the run ended before the recorder was stopped"
    return out


#: Topics with one message per frame in a lock-step run without faults.
PER_FRAME = (ct.CLOCK, ct.STATE_ESTIMATE, ct.EV_COMMAND, ct.EV_APPLIED, ct.ATTACK)


def test_the_bag_of_a_lagging_recorder_holds_every_message(tmp_path, domain_id, real_gains):
    out = lagging_run(tmp_path, domain_id, real_gains)
    assert out.ok, out.error
    bag = Bag(out.bag_dir)
    seq, _, _ = bag.pmu()
    n = int(END_S / 0.01) + 1
    assert seq.size == n and np.all(np.diff(seq) == 1), (seq.size, n)
    # the nodes the launcher stopped waited for the recorder's acknowledgements
    counts = {t.name: len(bag.raw.get(t.name, [])) for t in PER_FRAME}
    assert counts == {t.name: n for t in PER_FRAME}, counts


def test_without_the_wait_the_run_fails_instead_of_an_incomplete_bag(tmp_path, domain_id,
                                                                    real_gains, monkeypatch):
    # the recorder stopped for longer than the plant waits for its acknowledgements when it
    # leaves, and the plant's own wait for its report off: the frames are gone with the plant
    # (the launcher waits long enough for the resumed recorder to have taken the rest)
    stopped_s = ACK_WAIT_S + STOPPED_S
    monkeypatch.setattr(session, "RECORDER_DRAIN_S", 2.0 * stopped_s)
    out = lagging_run(tmp_path, domain_id, real_gains, stopped_s=stopped_s, finish_drain_s=0.0)
    assert not out.ok
    assert "the recorder holds" in out.error and "the bag is incomplete" in out.error, out.error
    assert "\n" not in out.error
    seq, _, _ = Bag(out.bag_dir).pmu()
    assert seq.size < int(END_S / 0.01) + 1          # what was lost, and why the run failed
