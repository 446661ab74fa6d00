"""Unit tests of cms_ocpp_bridge.core (no ROS): splitting, OCPP 2.1 payloads, delay, uncertainty."""

import copy

import numpy as np
import pytest

from cms_ocpp_bridge.core import (ClusterQuantizer, CmsBridge, CmsConfig, CmsError, OcppRequestBuilder,
                                  build_request, request_payload, validate_payload)

CAP = np.array([100.0, 40.0])


def make(**kw):
    kw.setdefault("clusters_per_bus", np.array([4, 2]))
    return CmsBridge(CmsConfig(capacity_p_mw=CAP, capacity_q_mvar=CAP, **kw))


def test_split_over_clusters_and_signed_setpoints():
    cms = make()
    u = np.array([-20.0, 4.0, 8.0, -2.0])           # P3 discharge 20 MW, Q3 4, P4 8, Q4 -2
    res = cms.process(u)
    assert len(res.payloads) == 6 == cms.n_clusters
    periods = [p["chargingProfile"]["chargingSchedule"][0]["chargingSchedulePeriod"][0] for p in res.payloads]
    np.testing.assert_allclose([p["setpoint"] for p in periods], [-5e6] * 4 + [4e6] * 2)
    np.testing.assert_allclose([p["setpointReactive"] for p in periods], [1e6] * 4 + [-1e6] * 2)
    assert all(p["operationMode"] == "CentralSetpoint" for p in periods)
    assert periods[0]["dischargeLimit"] == -25e6 and periods[0]["limit"] == 25e6
    np.testing.assert_allclose(res.applied, u)       # no uncertainty, identity quantizer
    np.testing.assert_array_equal(res.delay_s, 0.0)


def test_requests_sent_after_the_result_are_the_same():
    """``process(u, send=False)`` gives the applied set-points with no request sent yet;
    ``send_requests`` then sends what ``process(u)`` sends, and the bridge's random draws
    (uncertainty, delays) are the same either way."""
    kw = dict(uncertainty=0.1, delay_mode="gaussian", baseline_p_mw=np.array([3.0, -1.0]), seed=7)
    now, later = make(**kw), make(**kw)
    for u in (np.array([-20.0, 4.0, 8.0, -2.0]), np.array([30.0, -1.0, -8.0, 5.0])):
        a = now.process(u)
        payloads = [dict(p, chargingProfile=copy.deepcopy(p["chargingProfile"])) for p in a.payloads]
        b = later.process(u, send=False)
        assert b.payloads == [] and later.counters.requests == now.counters.requests - len(payloads)
        np.testing.assert_array_equal(b.applied, a.applied)
        np.testing.assert_array_equal(b.delay_s, a.delay_s)
        later.send_requests(b)
        assert b.payloads == payloads and later.counters.requests == now.counters.requests


def test_payloads_validate_against_the_ocpp21_schema():
    cms = make()
    for payload in cms.process(np.array([-20.0, 4.0, 8.0, -2.0])).payloads:
        validate_payload(payload)
    payload = request_payload(build_request(0, 7, -1234.5, 10.0, 5e4))
    validate_payload(payload)
    assert payload["chargingProfile"]["chargingProfilePurpose"] == "TxDefaultProfile"
    assert payload["chargingProfile"]["chargingSchedule"][0]["chargingRateUnit"] == "W"
    bad = dict(payload, evseId="zero")
    with pytest.raises(CmsError, match="invalid"):
        validate_payload(bad)
    missing = {"evseId": 0, "chargingProfile": {"id": 1}}
    with pytest.raises(CmsError):
        validate_payload(missing)


def test_dataclass_mode_gives_the_same_payloads():
    u = np.array([-20.0, 4.0, 8.0, -2.0])
    a = [dict(p) for p in make(ocpp_mode="template").process(u).payloads]
    b = make(ocpp_mode="dataclass", validate_every=1).process(u).payloads
    assert a == b


def test_gaussian_delay_is_truncated_seeded_and_per_bus():
    kw = dict(delay_mode="gaussian", delay_mean_s=0.005, delay_std_s=0.006, delay_max_s=0.01, seed=3)
    d1 = np.array([make(**kw).process(np.zeros(4)).delay_s for _ in range(1)])
    cms = make(**kw)
    ds = np.array([cms.process(np.zeros(4)).delay_s for _ in range(500)])
    assert ds.min() >= 0 and ds.max() <= 0.01
    np.testing.assert_array_equal(ds[:, 0], ds[:, 1])            # P and Q of a bus together
    assert np.std(ds[:, 0]) > 0.001
    np.testing.assert_array_equal(d1[0], ds[0])                  # same seed, same draws
    per_ch = make(delay_per="channel", **kw).process(np.zeros(4)).delay_s
    assert per_ch[0] != per_ch[1]


def test_fixed_delay():
    np.testing.assert_array_equal(make(delay_s=0.004).process(np.zeros(4)).delay_s, 0.004)


def test_uncertainty_bounds_and_resource_cap():
    cms = make(uncertainty=0.05, seed=1)
    u = np.array([10.0, 10.0, 10.0, 10.0])
    ratios = np.array([cms.process(u).applied / u for _ in range(200)])
    assert ratios.min() >= 0.95 and ratios.max() <= 1.05 and ratios.std() > 0.01
    capped = make(resource_cap_mw=10.0).process(np.array([30.0, 6.0, -10.0, 0.0])).applied
    np.testing.assert_allclose(capped, [7.5, 1.5, -2.5, 0.0])


def test_quantizer_hook_is_used():
    class Whole:
        def quantize(self, p_w, q_var, limit_w, limit_var):
            return np.round(p_w / 1e6) * 1e6, q_var
    cms = CmsBridge(CmsConfig(capacity_p_mw=CAP, capacity_q_mvar=CAP, clusters_per_bus=np.array([1, 1])),
                    quantizer=Whole())
    np.testing.assert_allclose(cms.process(np.array([1.4, 0.0, 2.6, 0.0])).applied, [1.0, 0, 3.0, 0])


def test_rejects_bad_commands_and_config():
    cms = make()
    with pytest.raises(CmsError):
        cms.process(np.array([np.nan, 0, 0, 0]))
    with pytest.raises(CmsError):
        cms.process(np.zeros(3))
    assert cms.counters.rejected == 2
    with pytest.raises(CmsError, match="clusters_per_bus"):
        make(clusters_per_bus=np.array([0, 1]))
    with pytest.raises(CmsError, match="delay_mode"):
        make(delay_mode="poisson")
    with pytest.raises(CmsError, match="uncertainty"):
        make(uncertainty=1.5)
    with pytest.raises(CmsError, match="ocpp_mode"):
        OcppRequestBuilder(np.ones(2), mode="fast")


def test_cluster_quantizer_sends_whole_clusters_of_ten_evs():
    # 10 EVs x 24 kW = 240 kW per cluster; bus 3 has 4 request clusters, bus 4 has 2
    cms = CmsBridge(CmsConfig(capacity_p_mw=CAP, capacity_q_mvar=CAP,
                              clusters_per_bus=np.array([4, 2])), ClusterQuantizer(10, 24.0))
    u = np.array([-1.0, 0.3, 0.5, -0.05])
    res = cms.process(u)
    periods = [p["chargingProfile"]["chargingSchedule"][0]["chargingSchedulePeriod"][0]
               for p in res.payloads]
    setpoints = np.array([p["setpoint"] for p in periods])
    np.testing.assert_allclose(setpoints / 240e3, np.round(setpoints / 240e3), atol=1e-9)
    # -1 MW over 4 clusters = -250 kW each -> one cluster (-240 kW) each; 0.5 MW over 2 -> 240 kW each
    np.testing.assert_allclose(res.applied[0::2], [-0.96, 0.48])
    assert np.all(np.abs(res.applied - u) <= 0.12 * np.array([4, 4, 2, 2]) + 1e-9)
    with pytest.raises(CmsError, match="evs_per_cluster"):
        ClusterQuantizer(0, 24.0)
    with pytest.raises(CmsError, match="rate_kw"):
        ClusterQuantizer(10, -1.0)
