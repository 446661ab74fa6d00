"""Gain files: round trip, every refusal, and the pipeline that makes them."""

import dataclasses
import hashlib
import json

import numpy as np
import pytest

from offline_synthesis.errors import GainFileError, SynthesisError
from offline_synthesis.gainfile import GainFile, load_gain_file, save_gain_file
from offline_synthesis.lmi import SynthesisOptions
from offline_synthesis.observer import discrete_observer
from offline_synthesis.pipeline import design_controller

from synthetic_systems import synthetic_model

R, N, M, P, Q = 4, 7, 6, 3, 2


@pytest.fixture
def gain():
    rng = np.random.default_rng(0)
    a = lambda *s: rng.normal(size=s)  # noqa: E731
    return GainFile(
        K=a(M, R), L=a(R, P), Ar=a(R, R), Br=a(R, M), Bdr=a(R, Q), Cr=a(P, R), T=a(R, N),
        Ti=a(N, R), Ad_obs=a(R, R), Bd_obs=a(R, M), Ld_obs=a(R, P), frame_period_s=0.01,
        controller="mixed", robust=True, order=R, eps=0.2, lam=0.1, M=0.0, r_weight=1e-4,
        case_hash="case-A", model_digest="d" * 64, solver="SCS", status="optimal",
        gamma2=1.0, rho=2.0, alpha=0.5, verification={"passed": True}, margins=None,
        input_names=tuple(f"u{i}" for i in range(M)), output_names=("f1", "f2", "f3"),
        disturbance_names=("w1", "w2"))


def test_round_trip(tmp_path, gain):
    npz, js = save_gain_file(tmp_path / "g", gain)
    assert npz.name == "g.npz" and js.name == "g.json"
    meta = json.loads(js.read_text())
    assert meta["npz_sha256"] == hashlib.sha256(npz.read_bytes()).hexdigest()
    assert meta["format_version"] == 1 and meta["created_utc"].endswith("+00:00")
    for path in (tmp_path / "g", npz, js):
        back = load_gain_file(path, expected_case_hash="case-A")
        for f in dataclasses.fields(GainFile):
            if f.name in ("created_utc",):
                continue
            v, w = getattr(back, f.name), getattr(gain, f.name)
            if isinstance(v, np.ndarray):
                np.testing.assert_array_equal(v, w)
            else:
                assert v == w, f.name


def _rewrite_npz(tmp_path, **arrays):
    """Replace arrays in g.npz and fix the sidecar's sha, so only the content is wrong."""
    npz, js = tmp_path / "g.npz", tmp_path / "g.json"
    with np.load(npz) as z:
        data = {k: z[k] for k in z.files}
    data.update(arrays)
    for k in [k for k, v in arrays.items() if v is None]:
        del data[k]
    np.savez(npz, **data)
    meta = json.loads(js.read_text())
    meta["npz_sha256"] = hashlib.sha256(npz.read_bytes()).hexdigest()
    js.write_text(json.dumps(meta))


@pytest.mark.parametrize("damage, match", [
    (lambda d: (d / "g.npz").write_bytes((d / "g.npz").read_bytes()[:-7] + b"garbage"),
     "corrupted or was replaced"),
    (lambda d: (d / "g.npz").unlink(), "arrays .* not found"),
    (lambda d: (d / "g.json").unlink(), "sidecar .* not found"),
    (lambda d: (d / "g.json").write_text("{not json"), "unreadable"),
    (lambda d: (d / "g.json").write_text(json.dumps({"format_version": 99})), "format_version 99"),
    (lambda d: _rewrite_npz(d, K=np.zeros((M, R + 1))), r"K has shape \(6, 5\), expected \(6, 4\)"),
    (lambda d: _rewrite_npz(d, L=None), "arrays missing: L"),
    (lambda d: _rewrite_npz(d, Ti=np.full((N, R), np.nan)), "Ti is not finite"),
], ids=["bytes-changed", "npz-missing", "json-missing", "json-garbage", "version",
        "wrong-shape", "array-missing", "nan"])
def test_refusals(tmp_path, gain, damage, match):
    save_gain_file(tmp_path / "g", gain)
    damage(tmp_path)
    with pytest.raises(GainFileError, match=match) as info:
        load_gain_file(tmp_path / "g")
    assert "\n" not in str(info.value)


def test_unreadable_npz_with_matching_sha(tmp_path, gain):
    save_gain_file(tmp_path / "g", gain)
    (tmp_path / "g.npz").write_bytes(b"not a zip file")
    meta = json.loads((tmp_path / "g.json").read_text())
    meta["npz_sha256"] = hashlib.sha256(b"not a zip file").hexdigest()
    (tmp_path / "g.json").write_text(json.dumps(meta))
    with pytest.raises(GainFileError, match="unreadable"):
        load_gain_file(tmp_path / "g")


def test_case_hash_mismatch(tmp_path, gain):
    save_gain_file(tmp_path / "g", gain)
    with pytest.raises(GainFileError, match="made for case 'case-A', not the case in use 'case-B'"):
        load_gain_file(tmp_path / "g", expected_case_hash="case-B")
    assert load_gain_file(tmp_path / "g").case_hash == "case-A"  # no check without a hash


def test_save_refuses_wrong_shapes(tmp_path, gain):
    bad = dataclasses.replace(gain, L=np.zeros((R, P + 1)))
    with pytest.raises(GainFileError, match="array L has shape"):
        save_gain_file(tmp_path / "g", bad)
    assert not (tmp_path / "g.json").exists()


def test_pipeline_end_to_end(tmp_path):
    full = synthetic_model(n=14, m=6, q=2, p=3, seed=4)
    messages = []
    gf = design_controller(full, "mixed", robust=True, order=10, case_hash="syn-14",
                           progress=messages.append, n_draws=200)
    stages = [msg.split(":")[0] for msg in messages]
    for stage in ("reduce", "observer", "synthesize", "verify", "margins"):
        assert stage in stages
    assert gf.verification["passed"] and gf.verification["mc_fraction_stable"] == [1.0, 1.0]
    assert gf.margins is not None and len(gf.margins["skews"]) == 5
    # disturbance observer by default: x_hat = [z_hat (10); d_hat], K = [K_lmi, K_d]
    assert gf.model_digest == full.digest() and gf.K.shape == (6, 11) and gf.n_disturbance == 1
    np.testing.assert_array_equal(gf.K[:, 10], [-1 / 3, 0, -1 / 3, 0, -1 / 3, 0])
    assert gf.Ar.shape == (10, 10) and gf.Ad_obs.shape == (11, 11) and gf.C_obs.shape == (3, 11)
    save_gain_file(tmp_path / "mixed_robust", gf)
    back = load_gain_file(tmp_path / "mixed_robust", expected_case_hash="syn-14")
    np.testing.assert_array_equal(back.K, gf.K)
    np.testing.assert_array_equal(back.C_obs, gf.C_obs)
    assert back.n_disturbance == 1 and back.extra["observer"]["q_d"] == 3000.0
    assert back.verification == json.loads(json.dumps(gf.verification))
    om = back.observer_model()
    assert om.n_states == 11 and om.state_names[-1] == "d0"
    np.testing.assert_array_equal(om.A[:10, 10], np.asarray(back.extra["observer"]["E"])[:, 0])
    # the stored observer on frames is the one of the observer model
    obs = discrete_observer(om.A, om.B, om.C, back.L, back.frame_period_s)
    np.testing.assert_allclose(obs.Ad, back.Ad_obs, rtol=0, atol=1e-12)
    np.testing.assert_allclose(obs.Ld, back.Ld_obs, rtol=0, atol=1e-12)


def test_pipeline_same_lmi_gain_with_and_without_disturbance_observer():
    full = synthetic_model(n=14, m=6, q=2, p=3, seed=4)
    kw = dict(order=10, n_draws=20, margins=False)
    plain = design_controller(full, "h2", False, disturbance_observer=False, **kw)
    dist = design_controller(full, "h2", False, **kw)
    assert plain.n_disturbance == 0 and plain.K.shape == (6, 10)
    np.testing.assert_allclose(dist.K[:, :10], plain.K, rtol=1e-6, atol=1e-9 * np.abs(plain.K).max())
    assert plain.observer_model().n_states == 10 and plain.C_obs.shape == (3, 10)
    # design-model figures are those of K_lmi; the loop figures those of the loop that runs
    assert dist.verification["h2_norm"] == pytest.approx(plain.verification["h2_norm"], rel=1e-4)
    assert dist.verification["discrete_loop_radius"] < 1 and dist.verification["passed"]


def test_pipeline_rejects_bad_q_d():
    full = synthetic_model(n=14, m=6, q=2, p=3, seed=4)
    with pytest.raises(ValueError, match="q_d must be positive"):
        design_controller(full, "h2", False, order=10, q_d=-1.0)


@pytest.fixture
def dist_gain(gain):
    """The fixture with one disturbance state: observer arrays (R+1)-state, E in the sidecar."""
    rng = np.random.default_rng(1)
    a = lambda *s: rng.normal(size=s)  # noqa: E731
    o = R + 1
    return dataclasses.replace(gain, K=a(M, o), L=a(o, P), Ad_obs=a(o, o), Bd_obs=a(o, M),
                               Ld_obs=a(o, P), n_disturbance=1, C_obs=None,
                               extra={"observer": {"E": a(R, 1).tolist(), "q_d": 3000.0}})


def test_disturbance_gain_round_trip(tmp_path, dist_gain):
    np.testing.assert_array_equal(dist_gain.C_obs, np.hstack([dist_gain.Cr, np.zeros((P, 1))]))
    assert dist_gain.shapes()["K"] == (M, R + 1) and dist_gain.shapes()["Ar"] == (R, R)
    save_gain_file(tmp_path / "g", dist_gain)
    meta = json.loads((tmp_path / "g.json").read_text())
    assert meta["n_disturbance"] == 1 and "C_obs" not in meta
    back = load_gain_file(tmp_path / "g")
    assert back.n_disturbance == 1 and back.n_observer_states == R + 1
    for name in ("K", "L", "Ad_obs", "Bd_obs", "Ld_obs", "C_obs", "Ar", "Cr"):
        np.testing.assert_array_equal(getattr(back, name), getattr(dist_gain, name))
    om = back.observer_model()
    assert om.n_states == R + 1 and om.Bd.shape == (R + 1, Q)
    np.testing.assert_array_equal(om.A[R], 0.0)
    np.testing.assert_array_equal(om.C, back.C_obs)


def test_disturbance_gain_without_E_refused_by_observer_model(tmp_path, dist_gain):
    save_gain_file(tmp_path / "g", dataclasses.replace(dist_gain, extra={}))
    with pytest.raises(GainFileError, match=r"n_disturbance 1 but .*E"):
        load_gain_file(tmp_path / "g").observer_model()


def test_disturbance_gain_with_plain_shapes_refused(tmp_path, dist_gain):
    save_gain_file(tmp_path / "g", dist_gain)
    _rewrite_npz(tmp_path, K=np.zeros((M, R)))
    with pytest.raises(GainFileError, match=r"K has shape \(6, 4\), expected \(6, 5\)"):
        load_gain_file(tmp_path / "g")


def test_old_file_without_C_obs_and_n_disturbance_loads(tmp_path, gain):
    """A file written before the disturbance observer: no C_obs array, no n_disturbance."""
    save_gain_file(tmp_path / "g", gain)
    _rewrite_npz(tmp_path, C_obs=None)
    meta = json.loads((tmp_path / "g.json").read_text())
    del meta["n_disturbance"]
    (tmp_path / "g.json").write_text(json.dumps(meta))
    back = load_gain_file(tmp_path / "g")
    assert back.n_disturbance == 0 and back.n_observer_states == R
    np.testing.assert_array_equal(back.C_obs, gain.Cr)
    np.testing.assert_array_equal(back.K, gain.K)
    assert back.observer_model().n_states == R


def test_pipeline_raises_when_infeasible():
    full = synthetic_model(n=14, m=6, q=2, p=3, seed=4)
    with pytest.raises(SynthesisError):
        # 0.99 relative input-gain uncertainty with a 50 1/s decay demand
        design_controller(full, "h2", robust=True, order=10,
                          options=SynthesisOptions(eps=0.99, lam=50.0, retry=False))
