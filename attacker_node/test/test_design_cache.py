"""The feedback attacks' design cache: computed once per key, the same object back, and
every failure of the cache falls back to computing."""

from __future__ import annotations

import numpy as np
import pytest

from attacker_node import design_cache as dc
from offline_synthesis.cache import CACHE_ENV


class _Model:
    def __init__(self, tag: str):
        self.tag = tag

    def digest(self) -> str:
        return self.tag


@pytest.fixture
def counting(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_ENV, str(tmp_path))
    calls = []

    def design(model, gain=1.0):
        calls.append((model.tag, gain))
        return {"K": np.arange(3.0) * gain, "model": model.tag}
    return design, calls


def test_a_design_is_computed_once_per_key(counting, tmp_path):
    design, calls = counting
    a = dc.cached_design(design, _Model("m1"), gain=2.0)
    b = dc.cached_design(design, _Model("m1"), gain=2.0)
    assert len(calls) == 1 and np.array_equal(a["K"], b["K"]) and b["model"] == "m1"
    assert len(list((tmp_path / "attack-designs").glob("*.pkl"))) == 1
    dc.cached_design(design, _Model("m1"), gain=3.0)      # another parameter
    dc.cached_design(design, _Model("m2"), gain=2.0)      # another model
    assert calls == [("m1", 2.0), ("m1", 3.0), ("m2", 2.0)]
    assert not list((tmp_path / "attack-designs").glob("*.tmp"))


def test_a_damaged_or_unwritable_cache_falls_back_to_computing(counting, tmp_path, monkeypatch):
    design, calls = counting
    dc.cached_design(design, _Model("m1"))
    (path,) = (tmp_path / "attack-designs").glob("*.pkl")
    path.write_bytes(b"not a pickle")
    assert dc.cached_design(design, _Model("m1"))["model"] == "m1" and len(calls) == 2
    assert dc.cached_design(design, _Model("m1"))["model"] == "m1" and len(calls) == 2  # rewritten
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv(CACHE_ENV, str(blocker))          # a file where the folder should be
    assert dc.cached_design(design, _Model("m3"))["model"] == "m3" and len(calls) == 3


def test_the_frequency_feedback_design_comes_back_bit_for_bit(tmp_path, monkeypatch):
    from importlib import resources

    from attacker_node.core import FrequencyFeedbackStrategy, attacker_model
    from attacker_node.dynamic import design_frequency_feedback_attack
    from offline_synthesis.linear import LinearModel

    linear_model = LinearModel.load(resources.files("offline_synthesis") / "case" / "ieee39_linear.npz")

    monkeypatch.setenv(CACHE_ENV, str(tmp_path))
    buses = [3, 4, 24, 29]
    fresh = design_frequency_feedback_attack(attacker_model(linear_model, buses), lambda_att=0.3,
                                             sensors=None, modes="inter-area", frame_period_s=0.01)
    first = FrequencyFeedbackStrategy(buses, linear_model, lambda_att=0.3)    # computes, keeps
    again = FrequencyFeedbackStrategy(buses, linear_model, lambda_att=0.3)    # reads it back
    assert len(list((tmp_path / "attack-designs").glob("*.pkl"))) == 1
    for s in (first, again):
        assert np.array_equal(s.K, fresh.K)
        assert np.array_equal(s.design.targeted, fresh.targeted)
