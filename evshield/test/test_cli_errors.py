"""Bad input to the evshield commands: one clear line on stderr, exit 2, never a traceback."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def evshield(*args, cwd=None):
    env = dict(os.environ)
    paths = [str(REPO / p) for p in ("evshield", "evshield_base", "offline_synthesis", "attacker_node",
                                     "observer_node", "defender_node")]
    env["PYTHONPATH"] = os.pathsep.join(paths + [env.get("PYTHONPATH", "")])
    return subprocess.run([sys.executable, "-m", "evshield.cli", *args], capture_output=True,
                          text=True, env=env, cwd=cwd, timeout=120)


CASES = [
    ("missing.yaml", None, "run: error: scenario file missing.yaml does not exist"),
    ("s.yaml", "duration_s: [", "not valid YAML at line"),
    ("s.yaml", "atack: {}", "unknown key 'atack' (did you mean 'attack'?)"),
    ("s.yaml", "ros: {domain_id: 999}", "ros.domain_id: must be in 0..101, got 999"),
    ("s.yaml", "plant: {model: nowhere.npz}", "plant.model:"),
    ("s.yaml", "attack: {type: dynamic}\nnodes: {attacker: {lambda_att: 50.0}}",
     "attack: frequency-feedback attack design failed"),
    ("s.yaml", "faults: {inject: [{kind: loss, percent: 500}]}",
     "faults.inject[0].percent: 500 is outside [0.0, 100.0]"),
    ("s.yaml", "faults: {inject: [{kind: sync_loss, generators: [G99], from_s: 1}]}",
     "no generator 'G99'"),
    ("s.yaml", "ros: {plant_cpu: 4095}", "ros.plant_cpu: CPU 4095 is not one this process may run on"),
]


@pytest.mark.parametrize("name,text,message", CASES,
                         ids=["missing", "yaml", "key", "domain", "model", "unreachable-attack",
                              "fault-key", "fault-generator", "plant-cpu"])
def test_run_bad_scenario(tmp_path, name, text, message):
    if text is not None:
        (tmp_path / name).write_text(text)
    p = evshield("run", name, cwd=tmp_path)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], p.stderr
    assert "Traceback" not in p.stderr
    assert not (tmp_path / "runs").exists()                 # nothing written


def test_bag_recover_and_info_on_nonsense(tmp_path):
    p = evshield("bag", "recover", str(tmp_path / "nope"))
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "does not exist" in p.stderr
    (tmp_path / "empty").mkdir()
    p = evshield("bag", "info", str(tmp_path / "empty"))
    assert p.returncode == 2 and "Traceback" not in p.stderr


def test_replay_or_info_of_a_folder_that_is_not_a_bag(tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "notes.txt").write_text("hello")
    for args in (("replay", str(tmp_path / "empty")), ("replay", str(tmp_path / "notes.txt")),
                 ("bag", "info", str(tmp_path / "empty"))):
        p = evshield(*args)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and "is not a bag" in lines[0], p.stderr


def test_replay_bad_rate_and_missing_gain_file(tmp_path):
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    p = evshield("replay", str(tmp_path / "bag"), "--evaluate", str(tmp_path / "none"))
    assert p.returncode == 2 and "gain file" in p.stderr and "Traceback" not in p.stderr
    p = evshield("replay", str(tmp_path / "bag"), "--rate", "0")
    assert p.returncode == 2 and "--rate must be > 0" in p.stderr


def test_schema_and_check(tmp_path):
    p = evshield("run", "--schema")
    assert p.returncode == 0 and "`attack.magnitude_mw`" in p.stdout


def test_bag_info_hints_at_recover_and_recover_fixes_it(tmp_path):
    import shutil

    from test_recorder_core import FakeClock, write_frames

    from evshield.recorder_core import BagWriter
    clock = FakeClock()
    w = BagWriter(tmp_path / "bag", clock=clock)
    write_frames(w, clock, 200)
    shutil.copytree(tmp_path / "bag", tmp_path / "killed")   # what a SIGKILL leaves
    w.close()
    p = evshield("bag", "info", str(tmp_path / "killed"))
    assert p.returncode == 2 and "evshield bag recover" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    p = evshield("bag", "recover", str(tmp_path / "killed"))
    assert p.returncode == 0 and "recovered" in p.stdout, p.stderr
    p = evshield("bag", "info", str(tmp_path / "killed"))
    assert p.returncode == 0 and "/evshield/pmu" in p.stdout


SYNTHESIZE_CASES = [
    pytest.param(["--controller", "mixed", "--robust", "--tune", "--weights", "-1"],
                 "--weights must be positive, got -1", id="tune-weight-negative"),
    pytest.param(["--controller", "mixed", "--tune", "--weights", "0.1,nan"],
                 "--weights must be positive, got nan", id="tune-weight-nan"),
    pytest.param(["--controller", "mixed", "--tune", "--weights", ","],
                 "--weights: no values given", id="tune-weights-empty"),
    pytest.param(["--controller", "mixed", "--weights", "0.1"], "--weights needs --tune",
                 id="weights-without-tune"),
    pytest.param(["--controller", "mixed", "--q-d", "3000,3e6"], "--q-d: a list needs --tune",
                 id="q-d-list-without-tune"),
    pytest.param(["--controller", "mixed", "--tune", "--q-d", "3000,-1"],
                 "--q-d must be positive, got -1", id="q-d-negative"),
    pytest.param(["--controller", "mixed", "--r-rel", "0"], "--r-rel must be positive, got 0",
                 id="r-rel-zero"),
    pytest.param(["--controller", "mixed", "--lam", "-1"], "--lam must be >= 0, got -1",
                 id="lam-negative"),
    pytest.param(["--controller", "mixed", "--robust", "--eps", "1.5"],
                 "--eps must be below 1, got 1.5", id="eps-above-one"),
    pytest.param(["--design", "sampled", "--controller", "hinf"],
                 "--design sampled/both: 'h2' and 'mixed' only", id="sampled-hinf"),
    pytest.param(["--design", "both", "--controller", "hinf", "--tune"],
                 "--design sampled/both: 'h2' and 'mixed' only", id="both-hinf"),
    pytest.param(["--design", "both", "--controller", "mixed"], "--design both needs --tune",
                 id="both-without-tune"),
    pytest.param(["--controller", "h2", "--frame-period-s", "0"],
                 "--frame-period-s must be in (0, 1) s, got 0.0", id="frame-period-zero"),
    pytest.param(["--controller", "h2", "--order", "0"], "--order must be positive, got 0",
                 id="order-zero"),
]


@pytest.mark.parametrize("args,message", SYNTHESIZE_CASES)
def test_synthesize_bad_options_fail_before_andes(tmp_path, args, message):
    p = evshield("synthesize", *args, "--out", str(tmp_path / "X"), cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert lines[0].startswith("evshield synthesize: error: ") and message in lines[0], p.stderr
    assert "loading the ANDES case" not in p.stderr  # refused before the slow linearization
    assert "Traceback" not in p.stderr
    assert list(tmp_path.iterdir()) == []  # nothing written


@pytest.mark.parametrize("args, message", [
    (("cases", "--case", "ercot"),
     "--case: unknown grid 'ercot'; grids are new_england, static_exciters, npcc, wecc"),
    (("delays", "--case", "new_england"), "--case is for 'study cases'"),
    (("delays", "--domain-id", "46"), "--domain-id is for 'study faults'; 'study delays' takes "
     "--domain-base"),
], ids=["unknown-grid", "not-cases", "domain-id-not-faults"])
def test_study_bad_case(tmp_path, args, message):
    p = evshield("study", *args, "--out", str(tmp_path / "r"), cwd=tmp_path)
    assert p.returncode == 2 and message in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1



def _bad_grid(tmp_path, change):
    """The NPCC case file with one change, written beside a scenario that runs it."""
    import yaml

    from offline_synthesis.case_spec import load_case_spec
    src = load_case_spec("npcc").source
    data = yaml.safe_load(src.read_text())
    data["andes_case"], data["dyr"] = "andes:npcc/npcc.raw", "andes:npcc/npcc_full.dyr"
    data["linear_model"] = str(src.parent / "npcc_linear.npz")
    change(data, tmp_path)
    (tmp_path / "grid.yaml").write_text(yaml.safe_dump(data))
    return tmp_path / "grid.yaml"


def _foobar_dyr(d, tmp_path):
    from offline_synthesis.case_spec import load_case_spec
    dyr = tmp_path / "bad.dyr"
    dyr.write_text(load_case_spec("npcc").dyr.read_text() + "     21 'FOOBAR' 1  1.0 2.0 /\n")
    d["dyr"] = str(dyr)


@pytest.mark.parametrize("change, message", [
    (lambda d, t: d.update(attack_buses=[78, 9999]), "attack_buses: bus 9999 is not a load bus"),
    (lambda d, t: d["loads_mw"].update({9999: 5.0}), "no bus 9999 in npcc.raw"),
    (_foobar_dyr, "bad.dyr: ANDES does not support model FOOBAR"),
], ids=["unknown-bus", "load-without-bus", "unknown-model"])
def test_a_bad_case_file_is_one_line_and_exit_2(tmp_path, change, message):
    grid = _bad_grid(tmp_path, change)
    for args in (("model", "--case", str(grid)),
                 ("synthesize", "--controller", "mixed", "--case", str(grid), "--out", "g")):
        p = evshield(*args, cwd=tmp_path)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
        assert message in lines[-1] and not any(ln.startswith("  File") for ln in lines), p.stderr
