"""Property-based tests (hypothesis) of cms_ocpp_bridge.core: CmsBridge.process and
SetpointKeeper.on_command / on_frame in any order.

What the EVs apply is finite and within the capacity times (1 + uncertainty); a frame is
answered at most once; held set-points nobody refreshes ramp down monotonically and are zero
after their validity and the expiry ramp.
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings, strategies as st

from cms_ocpp_bridge.core import ClusterQuantizer, CmsBridge, CmsConfig, CmsError, SetpointKeeper

PROPS = settings(max_examples=200, deadline=None, database=None, derandomize=True,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

PERIOD_NS = 10_000_000
REL, ABS = 1e-9, 1e-9           # float round-off allowed on the capacity bound (MW)


@st.composite
def configs(draw, validity=None):
    n = draw(st.integers(1, 4))
    cap_p = draw(st.lists(st.one_of(st.just(0.0), st.floats(0.0, 500.0)), min_size=n, max_size=n))
    cap_q = draw(st.lists(st.floats(0.0, 500.0), min_size=n, max_size=n))
    return CmsConfig(
        capacity_p_mw=np.array(cap_p), capacity_q_mvar=np.array(cap_q),
        clusters_per_bus=np.array(draw(st.lists(st.integers(1, 5), min_size=n, max_size=n))),
        delay_mode=draw(st.sampled_from(["fixed", "gaussian"])),
        delay_s=draw(st.sampled_from([0.0, 0.004, 0.02])),
        delay_per=draw(st.sampled_from(["bus", "channel"])),
        uncertainty=draw(st.sampled_from([0.0, 0.05, 0.3])),
        uncertainty_per_frame=draw(st.booleans()),
        resource_cap_mw=draw(st.sampled_from([0.0, 0.0, 10.0, 300.0])),
        baseline_p_mw=draw(st.one_of(st.none(), st.lists(st.floats(-1e3, 1e3), min_size=n, max_size=n))),
        seed=draw(st.integers(0, 2**16)),
        ocpp_mode=draw(st.sampled_from(["off", "off", "off", "template", "dataclass"])),
        validity_s=validity if validity is not None else draw(st.sampled_from([0.01, 0.05, 0.5])),
        expiry_ramp_s=draw(st.sampled_from([0.0, 0.02, 0.05])),
        stale_frames=draw(st.integers(0, 4)))


def capacity(config):
    cap = np.empty(2 * config.n_ev)
    cap[0::2], cap[1::2] = config.capacity_p_mw, config.capacity_q_mvar
    return cap


def within(config, applied):
    bound = capacity(config) * (1 + config.uncertainty)
    return np.all(np.isfinite(applied)) and np.all(np.abs(applied) <= bound * (1 + REL) + ABS)


def commands_within_capacity(config):
    """Commands the defender can send: each channel within its capacity."""
    n = 2 * config.n_ev
    return st.lists(st.floats(-1.0, 1.0), min_size=n, max_size=n).map(
        lambda share: np.array(share) * capacity(config))


@PROPS
@given(configs().flatmap(lambda c: st.tuples(st.just(c), st.lists(commands_within_capacity(c),
                                                                   min_size=1, max_size=5))))
def test_applied_is_finite_and_within_capacity_for_commands_within_capacity(case):
    config, us = case
    bridge = CmsBridge(config)
    for u in us:
        res = bridge.process(u)
        assert within(config, res.applied), (u, res.applied)
        assert np.all(res.delay_s >= 0) and res.delay_s.shape == u.shape


@PROPS
@given(configs().flatmap(lambda c: st.tuples(
    st.just(c), st.lists(st.floats(allow_nan=False, allow_infinity=False),
                         min_size=2 * c.n_ev, max_size=2 * c.n_ev).map(np.array))))
@example(case=(CmsConfig(capacity_p_mw=np.array([0.0]), capacity_q_mvar=np.array([0.0]),
                         clusters_per_bus=np.array([1]), ocpp_mode="off"), np.array([1.0, 0.0])))
def test_applied_is_finite_and_within_capacity_for_any_finite_command(case):
    config, u = case
    with np.errstate(all="ignore"):
        assert within(config, CmsBridge(config).process(u).applied)


@PROPS
@given(configs().flatmap(lambda c: st.tuples(st.just(c), commands_within_capacity(c))),
       st.integers(1, 20), st.sampled_from([7.4, 11.0, 24.0, 50.0]))
@example(case=(CmsConfig(capacity_p_mw=np.array([0.2]), capacity_q_mvar=np.array([0.0]),
                         clusters_per_bus=np.array([1]), ocpp_mode="off"), np.array([0.2, 0.0])),
         evs=10, rate_kw=24.0)
def test_quantized_applied_is_within_capacity(case, evs, rate_kw):
    config, u = case
    bridge = CmsBridge(config, ClusterQuantizer(evs, rate_kw))
    assert within(config, bridge.process(u).applied)


@st.composite
def keeper_events(draw, config, max_seq=30):
    n = 2 * config.n_ev
    out = []
    for _ in range(draw(st.integers(0, 30))):
        seq = draw(st.integers(-1, max_seq))
        stamp = draw(st.one_of(st.just(seq * PERIOD_NS), st.integers(0, 10**12)))
        kind = draw(st.sampled_from(["cmd", "cmd", "frame", "again", "bad_cmd"]))
        if kind == "cmd":
            out.append(("cmd", seq, stamp, draw(commands_within_capacity(config))))
        elif kind == "bad_cmd":
            out.append(("cmd", seq, stamp, draw(st.sampled_from(
                [np.full(n, np.nan), np.zeros(n + 1), np.zeros(0), np.r_[np.inf, np.zeros(n - 1)]]))))
        else:
            out.append(("frame", seq, stamp, kind == "again"))
    return out


def feed(keeper, evs, config, answered):
    """Feed ``evs``; check every answer; return the end of validity of the last command taken."""
    until = None
    for kind, seq, stamp, arg in evs:
        if kind == "cmd":
            try:
                res = keeper.on_command(seq, stamp, arg)
            except CmsError:
                continue
            if res is not None:
                until = stamp + np.rint(res.delay_s * 1e9).astype(np.int64) + keeper.validity_ns
        else:
            res = keeper.on_frame(seq, stamp, again=arg)
        if res is None:
            continue
        assert within(config, res.applied)
        assert np.all(np.isfinite(res.validity_s))
        assert seq not in answered, f"frame {seq} answered twice"
        assert not answered or seq > max(answered), "an older frame answered after a newer one"
        answered.append(seq)
    return until


@PROPS
@given(configs().flatmap(lambda c: st.tuples(st.just(c), keeper_events(c))), st.data())
def test_keeper_answers_each_frame_once_and_expired_set_points_ramp_to_zero(case, data):
    config, evs = case
    keeper = SetpointKeeper(CmsBridge(config))
    answered: list[int] = []
    until = feed(keeper, evs, config, answered)
    held = np.abs(keeper._held).copy()         # what the EVs hold now (no answer since)
    # commands stop: the frames go on, the bridge answers them with the expiring set-points
    stamp = max([e[2] for e in evs] + [0])
    seq = max([e[1] for e in evs] + [0])
    last = held
    for i in range(1, data.draw(st.integers(1, 40), label="frames without a command") + 1):
        seq += 1
        stamp += data.draw(st.sampled_from([PERIOD_NS, PERIOD_NS, 5 * PERIOD_NS]), label="dt")
        res = keeper.on_frame(seq, stamp)
        if i > config.stale_frames:
            assert res is not None, f"frame {i} after the last command not answered"
        if res is None:
            continue
        assert within(config, res.applied)
        assert np.all(np.abs(res.applied) <= last), "an expiring set-point grew"
        last = np.abs(res.applied)
        if until is None or stamp - until.max() >= max(keeper.ramp_ns, 1):   # ns: past the ramp
            assert not res.applied.any(), "set-point still applied after validity and ramp"
