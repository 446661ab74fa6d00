"""StationLink / LinkSession: bus commands over stations, station reports back (no network)."""

import numpy as np
import pytest

from cms_ocpp_bridge.core import CmsBridge, CmsConfig, CmsError
from cms_ocpp_bridge.link import (MISSING, REJECTED, REPORTED, LinkRound, LinkSession, StationLink,
                                  station_ids)

MS = 1_000_000


def two_buses(per_bus=2, limit_w=10e6, **kw):
    """Two buses with ``per_bus`` stations each, every station connected."""
    bus = np.repeat([0, 1], per_bus)
    link = StationLink(bus, np.full(bus.size, limit_w), np.full(bus.size, limit_w),
                       np.zeros(bus.size), **kw)
    link.connected[:] = True
    return link


def round_of(link, seq, stamp_ns, p_w, q_var=None, rtt_s=0.004, status=None):
    n = link.n_stations
    st = np.full(n, REPORTED) if status is None else np.asarray(status)
    q = np.zeros(n) if q_var is None else np.asarray(q_var, float)
    got = st != MISSING
    return LinkRound(seq, stamp_ns, st, np.where(got, p_w, np.nan), np.where(got, q, np.nan),
                     np.where(got, rtt_s, np.nan))


def test_station_ids_follow_the_channel_order():
    assert station_ids([3, 4], 2) == ["EVCS-B03-1", "EVCS-B03-2", "EVCS-B04-1", "EVCS-B04-2"]
    assert station_ids([3, 39], [1, 3]) == ["EVCS-B03-1", "EVCS-B39-1", "EVCS-B39-2", "EVCS-B39-3"]


def test_a_bus_command_is_split_over_its_stations():
    link = two_buses()
    send, p, q = link.dispatch(0, 0, np.array([8.0, -2.0]), np.array([1.0, 0.0]))
    assert send.all()
    np.testing.assert_allclose(p, [4e6, 4e6, -1e6, -1e6])
    np.testing.assert_allclose(q, [0.5e6, 0.5e6, 0, 0])


def test_a_disconnected_station_s_share_goes_to_the_others_minus_what_it_still_applies():
    link = two_buses()
    link.collect(round_of(link, 0, 0, [3e6, 3e6, 0, 0]))          # each applies 3 MW
    link.connected[1] = False
    send, p, _ = link.dispatch(1, 10 * MS, np.array([8.0, 0.0]), np.zeros(2))
    assert send.tolist() == [True, False, True, True]
    # station 1 still applies its 3 MW (valid 0.5 s): station 0 takes the remaining 5 MW
    np.testing.assert_allclose(p[0], 5e6)
    assert link.counters.redispatched == 1
    # after its validity and ramp it applies nothing: station 0 takes all 8 MW
    send, p, _ = link.dispatch(2, 2000 * MS, np.array([8.0, 0.0]), np.zeros(2))
    np.testing.assert_allclose(p[0], 8e6)


def test_a_share_beyond_the_available_capacity_is_a_shortfall():
    link = two_buses(limit_w=5e6)
    link.connected[1] = False
    _, p, _ = link.dispatch(0, 0, np.array([8.0, 0.0]), np.zeros(2))
    assert p[0] == 5e6
    assert link.counters.shortfall_frames == 1
    assert link.counters.max_shortfall_mw == pytest.approx(3.0)


def test_collect_sums_the_reports_and_takes_the_slowest_as_the_bus_delay():
    link = two_buses()
    applied, delay, valid = link.collect(round_of(link, 0, 0, [1e6, 2e6, 3e6, 4e6],
                                                  q_var=[0, 1e6, 0, 0],
                                                  rtt_s=np.array([0.002, 0.006, 0.003, 0.001])))
    np.testing.assert_allclose(applied, [3.0, 1.0, 7.0, 0.0])
    np.testing.assert_allclose(delay, [0.006, 0.006, 0.003, 0.003])
    np.testing.assert_allclose(valid, 0.5)


def test_a_missing_report_holds_the_last_one_until_its_validity_then_ramps_to_zero():
    link = two_buses(validity_s=0.5, expiry_ramp_s=0.5)
    link.collect(round_of(link, 0, 0, [2e6, 2e6, 0, 0], rtt_s=0.0))
    missing = [REPORTED, MISSING, REPORTED, REPORTED]
    a, _, _ = link.collect(round_of(link, 1, 100 * MS, [2e6, 0, 0, 0], status=missing, rtt_s=0.0))
    assert a[0] == pytest.approx(4.0)                        # station 1's 2 MW still held
    a, _, _ = link.collect(round_of(link, 2, 750 * MS, [2e6, 0, 0, 0], status=missing, rtt_s=0.0))
    assert a[0] == pytest.approx(3.0)                        # half-way down the ramp
    a, _, valid = link.collect(round_of(link, 3, 1100 * MS, [2e6, 0, 0, 0], status=missing, rtt_s=0.0))
    assert a[0] == pytest.approx(2.0)                        # gone
    assert link.counters.missing_reports == 3


def test_a_bus_without_any_report_says_how_much_validity_is_left():
    link = two_buses()
    link.collect(round_of(link, 0, 0, [1e6, 1e6, 1e6, 1e6], rtt_s=0.0))
    none = [MISSING, MISSING, REPORTED, REPORTED]
    _, _, valid = link.collect(round_of(link, 1, 200 * MS, [0, 0, 1e6, 1e6], status=none, rtt_s=0.0))
    np.testing.assert_allclose(valid[:2], 0.3)
    np.testing.assert_allclose(valid[2:], 0.5)


def test_a_rejecting_station_gets_no_share_for_the_hold_then_again():
    link = two_buses(reject_hold_frames=3)
    st = [REJECTED, REPORTED, REPORTED, REPORTED]
    link.collect(round_of(link, 0, 0, [0, 1e6, 0, 0], status=st))
    assert link.counters.rejected == 1 and link.rejected_by_station.tolist() == [1, 0, 0, 0]
    send, p, _ = link.dispatch(1, 10 * MS, np.array([4.0, 0.0]), np.zeros(2))
    assert not send[0] and p[1] == pytest.approx(4e6)
    send, _, _ = link.dispatch(4, 40 * MS, np.array([4.0, 0.0]), np.zeros(2))
    assert send[0]


def test_link_session_builds_one_payload_per_available_station():
    cfg = CmsConfig(capacity_p_mw=np.array([20.0, 20.0]), capacity_q_mvar=np.array([20.0, 20.0]),
                    clusters_per_bus=np.array([2, 2]), baseline_p_mw=np.array([4.0, 0.0]))
    session = LinkSession(CmsBridge(cfg))
    payloads, order = session.payloads(0, 0, np.array([6.0, 1.0, -2.0, 0.0]),
                                       np.array([True, True, True, False]))
    assert payloads[3] is None
    assert order.tolist() == [0, 1, 2, 3]         # changes 3.5, 3.5, 2 MW; station 3 gets nothing
    period = lambda pl: pl["chargingProfile"]["chargingSchedule"][0]["chargingSchedulePeriod"][0]  # noqa: E731
    # baseline 2 MW per station + 3 MW share; bus 2: station 2 takes all of -2 MW
    assert period(payloads[0])["setpoint"] == pytest.approx(5e6)
    assert period(payloads[0])["setpointReactive"] == pytest.approx(0.5e6)
    assert period(payloads[2])["setpoint"] == pytest.approx(-2e6)
    rnd = round_of(session.link, 0, 0, [5.5e6, 5e6, -2e6, 0.0],
                   status=[REPORTED, REPORTED, REPORTED, MISSING])
    res = session.result(rnd)
    np.testing.assert_allclose(res.applied[0::2], [6.5, -2.0])      # deviations from the baseline


def test_link_session_sends_the_largest_set_point_change_first():
    cfg = CmsConfig(capacity_p_mw=np.full(3, 20.0), capacity_q_mvar=np.full(3, 20.0),
                    clusters_per_bus=np.ones(3, dtype=int))
    session = LinkSession(CmsBridge(cfg))
    up = np.ones(3, dtype=bool)
    _, order = session.payloads(0, 0, np.array([1.0, 0.0, 5.0, 0.0, 3.0, 0.0]), up)
    assert order.tolist() == [1, 2, 0]
    # the change counts, not the size: bus 1 stays at 5 MW, bus 0 moves by 4, bus 2 by 1 MW
    _, order = session.payloads(1, 10 * MS, np.array([5.0, 0.0, 5.0, 0.0, 2.0, 1.0]), up)
    assert order.tolist() == [0, 2, 1]


def test_link_session_refuses_modelled_delay_or_uncertainty():
    cfg = CmsConfig(capacity_p_mw=np.array([20.0]), capacity_q_mvar=np.array([20.0]),
                    clusters_per_bus=np.array([1]), uncertainty=0.1)
    with pytest.raises(CmsError, match="stations"):
        LinkSession(CmsBridge(cfg))
