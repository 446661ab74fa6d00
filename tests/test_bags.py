"""The reference recordings in ``bags/``: stored as Foxglove and rosbag2 read them, replayed,
re-evaluated, and reproduced by a rerun of the default scenario (the regression test)."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest
import yaml
from itest_support import REPO, Bag, explain, replay_and_listen, subprocess_env

from evshield.recorder_core import bag_custom_data, storage_info
from evshield_base import contract

BAGS = REPO / "bags"
REFERENCE = sorted(p for p in BAGS.iterdir() if (p / "bag" / "metadata.yaml").exists()) if BAGS.is_dir() else []
GAIN = REPO / "offline_synthesis" / "offline_synthesis" / "gains" / "mixed_robust"
TOLERANCE_HZ = 1e-6


def evshield(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "evshield.cli", *args], env=subprocess_env(),
                          capture_output=True, text=True, timeout=timeout)


def test_the_reference_bags_are_there_and_documented():
    names = {p.name for p in REFERENCE}
    assert {"default", "attack3"} <= names, sorted(names)
    readme = (BAGS / "README.md").read_text()
    for name in names:
        assert f"bags/{name}" in readme, f"bags/README.md does not say how {name} was made"


@pytest.mark.parametrize("bag", REFERENCE, ids=lambda p: p.name)
def test_a_reference_bag_is_zstd_mcap_with_ros2msg_schemas(bag):
    st = storage_info(bag / "bag")
    assert st.profile == "ros2" and st.compression == ["zstd"] and st.chunks > 1
    assert set(st.schema_encodings.values()) == {"ros2msg"}
    assert set(st.message_encodings.values()) == {"cdr"}
    assert contract.PMU.msg_type in st.schema_encodings
    size_mb = sum(f.stat().st_size for f in bag.rglob("*") if f.is_file()) / 1e6
    assert size_mb < 10, f"{bag.name} is {size_mb:.1f} MB"
    info = evshield("bag", "info", str(bag))
    assert info.returncode == 0 and "compression zstd" in info.stdout, info.stdout + info.stderr


@pytest.mark.parametrize("bag", REFERENCE, ids=lambda p: p.name)
def test_evaluate_on_a_reference_bag_reproduces_its_commands(bag, tmp_path):
    """The bags were recorded with the committed robust mixed gain: the cores, fed the recorded
    frames, give the recorded commands (a changed gain file or core shows up here)."""
    out = tmp_path / "eval.json"
    ev = evshield("replay", str(bag), "--evaluate", str(GAIN), "--json", str(out))
    assert ev.returncode == 0, ev.stderr
    res = json.loads(out.read_text())
    n_frames = len(Bag(bag / "bag").pmu()[0])
    assert res["frames"] == n_frames and res["missing"] == 0
    worst = max(max(b["p_max_mw"], b["q_max_mvar"]) for b in res["per_bus"])
    assert worst < 1e-6, f"the cores disagree with {bag.name}'s commands by {worst} MW"


def test_replay_of_a_reference_bag_republishes_every_frame(domain_id):
    bag = BAGS / "attack3"
    seq_ref = Bag(bag / "bag").pmu()[0]
    rep, got = replay_and_listen(bag, domain_id, rate=10.0, expected=len(seq_ref))
    assert rep.returncode == 0, rep.stderr
    seqs = [s for _, s in got]
    assert seqs == list(seq_ref), f"{len(seqs)} of {len(seq_ref)} frames, in order: {seqs[:5]}..."


def test_rerun_of_the_default_scenario_matches_its_reference_bag(tmp_path, domain_id):
    """Regression: the default scenario rerun (its mitigated run) gives the reference bag's
    PMU frames: same frames, every frequency within 1e-6 Hz.  When the model changes on
    purpose, re-record the bag and say why in bags/README.md."""
    run_dir = tmp_path / "run"
    proc = evshield("run", str(REPO / "scenarios" / "default.yaml"), "--no-compare", "--quiet",
                    "--domain-id", str(domain_id), "-o", str(run_dir))
    assert proc.returncode == 0, explain(proc, run_dir)
    seq, t, f = Bag(run_dir / "bag").pmu()
    seq_ref, t_ref, f_ref = Bag(BAGS / "default" / "bag").pmu()
    assert np.array_equal(seq, seq_ref) and np.array_equal(t, t_ref)
    diff = np.abs(f - f_ref).max()
    assert diff <= TOLERANCE_HZ, f"PMU frequencies differ from bags/default by up to {diff:.3g} Hz"
    ref_max = np.abs(f_ref - contract.NOMINAL_FREQ_HZ).max()
    assert abs(np.abs(f - contract.NOMINAL_FREQ_HZ).max() - ref_max) <= TOLERANCE_HZ
    # the bag keeps the grid case it was recorded on, and takes gain files for that case only
    case = bag_custom_data(run_dir / "bag").get("case_hash")
    assert case == json.loads(GAIN.with_suffix(".json").read_text())["case_hash"]
    other = GAIN.with_name("mixed_robust_static_exciters")
    ev = evshield("replay", str(run_dir / "bag"), "--evaluate", str(other))
    assert ev.returncode == 2 and len(ev.stderr.strip().splitlines()) == 1, ev.stderr
    assert f"not the case in use '{case}'" in ev.stderr


def test_the_readme_figures_are_the_bags():
    """bags/README.md states each bag's frame count and max |df|: they are what the bag holds."""
    readme = (BAGS / "README.md").read_text()
    for bag in REFERENCE:
        seq, _, f = Bag(bag / "bag").pmu()
        row = re.search(rf"^\| `bags/{bag.name}/?` \|(.*)$", readme, re.M)
        assert row, f"no table row for bags/{bag.name}"
        cells = [c.strip() for c in row.group(1).split("|")]
        assert str(len(seq)) in cells, cells
        assert f"{np.abs(f - contract.NOMINAL_FREQ_HZ).max():.4f}" in cells, cells
        meta = yaml.safe_load((bag / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        assert meta["storage_identifier"] == "mcap"
