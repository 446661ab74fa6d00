"""Unit tests of attacker_node.core (no ROS)."""

import numpy as np
import pytest

from attacker_node.core import AttackError, NoAttack, StaticAttack, make_strategy

MS = 1_000_000
T = 10 * MS


def test_static_step_split_equally_and_on_time():
    a = StaticAttack((3, 4, 24, 29), total_mw=800.0, start_s=0.05)
    before = a.answer(4, 40 * MS, T, None)
    np.testing.assert_array_equal(before.p_mw, 0.0)
    on = a.answer(5, 50 * MS, T, None)
    np.testing.assert_array_equal(on.p_mw, 200.0)
    np.testing.assert_array_equal(on.delay_s, 0.0)


def test_step_between_frames_carries_its_effect_delay():
    a = StaticAttack((3, 4), total_mw=100.0, start_s=0.0537, weights=[3, 1])
    ans = a.answer(5, 50 * MS, T, None)
    np.testing.assert_allclose(ans.p_mw, [75.0, 25.0])
    np.testing.assert_allclose(ans.delay_s, 0.0037)
    np.testing.assert_allclose(a.answer(6, 60 * MS, T, None).delay_s, 0.0)


def test_stop_time():
    a = StaticAttack((3,), total_mw=10.0, start_s=0.0, stop_s=0.02)
    assert a.answer(1, 10 * MS, T, None).p_mw[0] == 10.0
    assert a.answer(2, 20 * MS, T, None).p_mw[0] == 0.0


def test_none_and_factory():
    assert isinstance(make_strategy("none", (3, 4)), NoAttack)
    np.testing.assert_array_equal(make_strategy("none", (3, 4)).answer(0, 0, T, None).p_mw, 0.0)
    with pytest.raises(AttackError, match="strategy"):
        make_strategy("nonsense")


@pytest.mark.parametrize("kw, match", [
    (dict(total_mw=np.nan, start_s=1.0), "total_mw"),
    (dict(total_mw=1.0, start_s=-1.0), "start_s"),
    (dict(total_mw=1.0, start_s=1.0, weights=[1, -1]), "weights"),
    (dict(total_mw=1.0, start_s=1.0, stop_s=0.5), "stop_s"),
], ids=["nan", "start", "weights", "stop"])
def test_bad_config(kw, match):
    with pytest.raises(AttackError, match=match):
        StaticAttack((3, 4), **kw)
