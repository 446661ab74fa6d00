"""`evshield study --jobs N` / `--dask ADDRESS`: rows fanned out give the same report.

Short rows of the case study (5 s, attack at 1 s) on the linear plant, lock-step, so every
run is deterministic and the report's numbers must match exactly whichever way the rows ran:
one at a time in the command's process (the reference), two at a time in a local process
pool, and as tasks on a ``distributed.LocalCluster`` bound to 127.0.0.1.  The client's
bookkeeping (baselines first, shared runs, the cache) is also checked alone, with a fake job.
"""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from itest_support import DOMAINS, LINEAR_MODEL, REPO, irregular_counters, subprocess_env

#: cs2_a1 and cs2_a3 are independent (they run side by side); cs4_mixed_a1 is measured
#: against cs2_a1, so it waits for it and gets its recorded series.
ROWS = ("cs2_a1", "cs2_a3", "cs4_mixed_a1")


def domains(n: int) -> int:
    """First of ``n`` consecutive ROS domains of this test alone."""
    return DOMAINS.take(n)


def study_base(folder: Path) -> Path:
    """The case studies' base scenario on the linear plant, 5 s with the attack at 1 s."""
    base = yaml.safe_load((REPO / "scenarios" / "cases" / "base.yaml").read_text())
    base["duration_s"] = 5.0
    base["output_dir"] = str(folder / "runs")
    base["ros"].update(domain_id=0, startup_timeout_s=120.0)   # rows get --domain-base's
    base["plant"] = {"type": "linear", "model": str(LINEAR_MODEL), "frame_period_s": 0.01}
    base["attack"]["start_s"] = 1.0
    path = folder / "base.yaml"
    path.write_text(yaml.safe_dump(base), encoding="utf-8")
    return path


def study(base: Path, out: Path, *extra: str, rows=ROWS, timeout: float = 600.0,
          quiet: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "evshield.cli", "study", "cases", "--only", *rows,
                           *(["--quiet"] if quiet else []), "--base", str(base), "--out", str(out),
                           *extra],
                          capture_output=True, text=True, timeout=timeout, cwd=REPO,
                          env=subprocess_env())


def table_rows(report: str) -> list[str]:
    return [ln for ln in report.splitlines() if re.match(r"\| (CS\d|beyond|events) \|", ln)]


def assert_regular(out: Path, rows) -> None:
    """Every row's run took each frame on with all its inputs: the report can be compared."""
    odd = {k: c for k in rows if (c := irregular_counters(out / k))}
    assert not odd, f"lock-step runs that went on without an input: {odd}"


@pytest.fixture(scope="module")
def reference(tmp_path_factory, real_gains):
    """The rows one at a time (``--jobs 1``), the way the study always ran them."""
    tmp = tmp_path_factory.mktemp("jobs1")
    base = study_base(tmp)
    proc = study(base, tmp / "report", "--jobs", "1", "--domain-base", str(domains(1)))
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = (tmp / "report" / "REPORT.md").read_text()
    assert len(table_rows(report)) == len(ROWS), report
    assert_regular(tmp / "report", ROWS)
    return base, tmp / "report", report


def test_jobs_2_gives_the_same_report_as_jobs_1(reference, tmp_path):
    base, _, report = reference
    first = domains(2)
    out = tmp_path / "report"
    proc = study(base, out, "--jobs", "2", "--domain-base", str(first), quiet=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    fanned = (out / "REPORT.md").read_text()
    assert_regular(out, ROWS)
    assert table_rows(fanned) == table_rows(report)
    assert fanned == report                      # checks and figures too
    # each row in its own domain of the pool, one progress line over all rows, no per-run lines
    used = {k: json.loads((out / k / "run.json").read_text())["domain_id"] for k in ROWS}
    assert used["cs2_a1"] == first and used["cs2_a3"] == first + 1, used
    assert used["cs4_mixed_a1"] in (first, first + 1)
    err = proc.stderr
    assert err.index("cs2_a3: attack 3") < err.index("cs2_a1: done"), err   # side by side
    assert err.index("cs2_a1: done") < err.index("cs4_mixed_a1: attack 1"), err  # after its baseline
    assert f"{len(ROWS)}/{len(ROWS)} rows" in err and " sim " not in err, err
    m = json.loads((out / "cs4_mixed_a1" / "metrics.json").read_text())
    assert m["reduction_pct"]["max"] > 50.0      # measured against cs2_a1's recorded series
    # the cache does not care how the rows ran: again, one at a time, nothing runs
    again = study(base, out, "--jobs", "1", "--domain-base", str(first))
    assert again.returncode == 0, again.stderr[-3000:]
    assert again.stderr.count(": cached") == len(ROWS), again.stderr
    assert (out / "REPORT.md").read_text() == report


def test_rows_on_a_dask_local_cluster(reference, tmp_path):
    distributed = pytest.importorskip("distributed")
    base, ref_dir, report = reference
    first = domains(2)
    rows = ("cs2_a1", "cs4_mixed_a1")
    ref_rows = [r for r in table_rows(report) if "(cs2_a3/" not in r]
    out = tmp_path / "report"
    env = subprocess_env()                       # the workers run the graphs: same packages
    old = dict(os.environ)
    os.environ.update({k: env[k] for k in ("PYTHONPATH", "AMENT_PREFIX_PATH")})
    try:
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      host="127.0.0.1", dashboard_address=None) as cluster:
            address = cluster.scheduler_address
            assert address.startswith("tcp://127.0.0.1:")
            proc = study(base, out, "--dask", address, "--domain-base", str(first), rows=rows)
    finally:
        os.environ.clear()
        os.environ.update(old)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "on Dask at tcp://127.0.0.1:" in proc.stderr
    got = (out / "REPORT.md").read_text()
    assert_regular(out, rows)
    assert table_rows(got) == ref_rows
    # the worker sent the whole run folder back: the report writer and the cache see a local run
    for key in rows:
        assert (out / key / "frequencies.png").stat().st_size > 10_000
        assert (out / key / "bag" / "metadata.yaml").exists()
        m = json.loads((out / key / "metrics.json").read_text())
        assert m["run_dir"] == str(out.resolve() / key)
        ref = json.loads((ref_dir / key / "metrics.json").read_text())
        assert m["overall"] == ref["overall"] and m.get("reduction_pct") == ref.get("reduction_pct")
        assert json.loads((out / key / "run.json").read_text())["domain_id"] in (first, first + 1)
        assert (out / key / "scenario.json").read_text() == \
            (ref_dir / key / "scenario.json").read_text()          # the same cache stamp
    again = study(base, out, "--jobs", "1", "--domain-base", str(first), rows=rows)
    assert again.returncode == 0 and again.stderr.count(": cached") == 2, again.stderr[-3000:]


@pytest.mark.parametrize("extra, message", [
    (("--jobs", "0"), "--jobs must be a positive integer, got 0"),
    (("--jobs", "two"), "--jobs must be a positive integer, got 'two'"),
    (("--jobs", "3", "--domain-base", "100"), "need ROS domains 100..102"),
    (("--domain-base", "-1"), "--domain-base must be in 0..101"),
    (("--dask", "tcp://127.0.0.1:9"), "cannot reach the Dask scheduler at tcp://127.0.0.1:9"),
], ids=["jobs-0", "jobs-word", "domains-past-101", "domain-negative", "dask-unreachable"])
def test_bad_fanout_is_one_line_and_exit_2(tmp_path, extra, message):
    proc = study(REPO / "scenarios" / "cases" / "base.yaml", tmp_path / "report", *extra,
                 timeout=120.0)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and message in proc.stderr, proc.stderr
    assert not (tmp_path / "report").exists()                  # nothing ran, nothing written


def test_dask_not_installed_is_a_fanout_error(monkeypatch):
    from evshield.study_jobs import Fanout, FanoutError

    monkeypatch.setitem(sys.modules, "distributed", None)     # import distributed fails
    with pytest.raises(FanoutError, match="--dask needs the dask and distributed packages"):
        Fanout(dask="tcp://127.0.0.1:8786").check()


def test_the_client_books_baselines_shared_runs_and_the_cache(tmp_path, monkeypatch):
    """The scheduler alone (no graph): a fake job stands in for the run."""
    from evshield import metrics as mt
    from evshield import studies as st
    from evshield import study_jobs as sj

    calls = []

    class Later:                                 # a job that ends when the client polls twice
        def __init__(self, value):
            self.value, self.polls = value, 0

        def done(self):
            self.polls += 1
            return self.polls > 2

        def result(self):
            return self.value

    class TwoSlots(sj.Backend):
        slots, inline, name = 2, False, "fake"

        def submit(self, job, domain_id):
            calls.append((job.key, domain_id, job.baseline))
            run_dir = Path(job.run_dir)
            run_dir.mkdir(parents=True, exist_ok=True)
            m = {"overall": {"max_abs_dev_hz": 0.1, "mean_abs_dev_hz": 0.05}, "run_dir": job.run_dir}
            (run_dir / "metrics.json").write_text(json.dumps(m))
            return Later(sj.RowResult(job.key, m, domain_id=domain_id))

    monkeypatch.setattr(sj.Fanout, "backend", lambda self: TwoSlots())
    monkeypatch.setattr(mt, "load_series", lambda bag: f"series of {Path(bag).parent.name}")
    base = yaml.safe_load(study_base(tmp_path).read_text())
    a1, a3 = st._merge(st._attack(1), st._ctl(None)), st._merge(st._attack(3), st._ctl(None))
    cases = [st.Case("mit", "X", "mitigated", st._merge(st._attack(1), st._ctl("mixed")), "a1"),
             st.Case("a1", "X", "attack 1", a1), st.Case("a3", "X", "attack 3", a3),
             st.Case("a1_again", "X", "attack 1 again", a1)]
    fan = sj.Fanout(jobs=2, domain_base=33)
    res = st.run_cases(cases, tmp_path / "out", base, {}, progress=False, fanout=fan)
    assert [r.case.key for r in res] == ["mit", "a1", "a3", "a1_again"]
    assert all(r.metrics is not None for r in res)
    # the two baselines side by side in domains 33 and 34, the mitigated row after its baseline
    # with the baseline's series; the twin of a1 shares its run
    assert [(k, d) for k, d, _ in calls] == [("a1", 33), ("a3", 34), ("mit", 33)]
    assert calls[2][2] == "series of a1" and calls[0][2] is None
    assert res[3].run_dir == res[1].run_dir
    # every row that ran is stamped for the cache: a second study runs nothing
    calls.clear()
    res2 = st.run_cases(cases, tmp_path / "out", base, {}, progress=False, fanout=fan)
    assert calls == [] and [r.metrics for r in res2] == [r.metrics for r in res]


def test_a_failed_row_says_why_in_one_line():
    """A node that exits with its own one-line reason: the row's error carries it."""
    from evshield.study_jobs import error_summary

    text = ("node attacker (pid 7) exited with status 2; last log lines from /r/logs/attacker.log:\n"
            "    | [INFO] [1.0] [attacker]: attack dynamic on buses [3, 4, 18, 39]\n"
            "    | attacker: error: frequency-feedback attack design failed: untargeted mode "
            "0.4784+0.0000j is not stable\n")
    line = error_summary(text)
    assert line.startswith("node attacker (pid 7) exited with status 2")
    assert line.endswith("(attacker: error: frequency-feedback attack design failed: untargeted "
                         "mode 0.4784+0.0000j is not stable)") and "\n" not in line
    assert error_summary("graph not ready\n") == "graph not ready" and error_summary("") == ""
