"""The CMS bridge when commands go missing: held set-points that expire, resends, a restarted defender."""

import numpy as np

from cms_ocpp_bridge.core import CmsBridge, CmsConfig, SetpointKeeper
from evshield_base.faults import expiry_factor

MS = 1_000_000
CAP = np.array([100.0, 40.0])


def keeper(**kw):
    cfg = CmsConfig(capacity_p_mw=CAP, capacity_q_mvar=CAP, clusters_per_bus=np.array([1, 1]),
                    validity_s=0.05, expiry_ramp_s=0.05, stale_frames=3, **kw)
    return SetpointKeeper(CmsBridge(cfg))


def test_commands_are_answered_once_and_old_ones_refused():
    k = keeper()
    u = np.array([10.0, 1.0, -5.0, 0.0])
    assert k.on_frame(0, 0) is None                        # its command should come
    res = k.on_command(0, 0, u)
    np.testing.assert_allclose(res.applied, u)
    np.testing.assert_allclose(res.validity_s, 0.05)
    assert k.on_command(0, 0, u) is None and k.on_frame(0, 0, again=True) is None
    k.on_frame(1, 10 * MS)
    k.on_command(1, 10 * MS, u)
    assert k.on_command(0, 0, 2 * u) is None
    assert k.bridge.counters.old_commands == 2


def test_lost_command_resend_gets_the_held_set_points_without_refreshing_them():
    k = keeper()
    u = np.array([10.0, 1.0, -5.0, 0.0])
    k.on_frame(0, 0)
    k.on_command(0, 0, u)
    assert k.on_frame(1, 10 * MS) is None
    res = k.on_frame(1, 10 * MS, again=True)              # the plant sent frame 1 again
    np.testing.assert_allclose(res.applied, u)
    np.testing.assert_allclose(res.validity_s, 0.04)      # what is left of the validity
    assert k.on_command(1, 10 * MS, u) is None             # late: frame 1 is answered
    assert k.bridge.counters.late_commands == 1


def test_dead_defender_set_points_expire_to_zero_and_a_restarted_one_is_taken_again():
    k = keeper()
    u = np.array([10.0, 1.0, -5.0, 2.0])
    k.on_frame(0, 0)
    k.on_command(0, 0, u)
    mags = []
    for s in range(1, 20):
        res = k.on_frame(s, s * 10 * MS)
        if s <= 3:
            assert res is None                             # waits stale_frames for the command
            res = k.on_frame(s, s * 10 * MS, again=True)
        mags.append(np.abs(res.applied).max())
        f = expiry_factor(s * 10 * MS, np.full(4, 50 * MS), 50 * MS)
        np.testing.assert_allclose(res.applied, u * f)
    assert mags[3] == 10.0 and mags[-1] == 0.0 and np.all(np.diff(mags) <= 0)
    assert k.bridge.counters.stale_answers == 19 and k.bridge.counters.expired_answers > 0
    # the defender is back: its next command is used, and the next frame waits for one again
    assert k.on_frame(20, 200 * MS) is not None            # still stale when frame 20 comes
    res = k.on_command(21, 210 * MS, u)
    np.testing.assert_allclose(res.applied, u)
    assert k.on_frame(22, 220 * MS) is None
