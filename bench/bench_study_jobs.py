"""Wall time of the quick case study with ``--jobs 1`` and ``--jobs 2``, in one invocation.

``evshield study cases --quick`` runs four 15 s rows on the ANDES plant: attacks 1 and 3
without mitigation, then each against the robust mixed controller (measured against the
first two, so they start when their baseline has finished).  With ``--jobs 2`` the two
baselines run side by side, then the two mitigated rows.  Each variant writes into a fresh
report folder (nothing cached) and runs in its own ROS domains (``--domain-base`` D for
``--jobs 1``, D + 1 and D + 2 for ``--jobs 2``); the two REPORT.md files must be the same.
``--only KEY ...`` runs those rows instead of the quick set (15 s each all the same).

    python bench/bench_study_jobs.py [--domain-base 30] [--only cs2_a1 cs2_a3] [--out DIR]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import REPO, env


def study(out: Path, jobs: int, domain_base: int, base: Path, rows: list[str]) -> float:
    """Run the study into ``out``; its wall time, s."""
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "evshield.cli", "study", "cases", *rows,
                           "--quiet", "--base", str(base), "--out", str(out), "--jobs", str(jobs),
                           "--domain-base", str(domain_base)],
                          env=env(), cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                          text=True)
    wall = time.monotonic() - t0
    if proc.returncode != 0:
        sys.exit(f"bench: --jobs {jobs} failed (exit {proc.returncode}): {proc.stderr[-2000:]}")
    return wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--domain-base", type=int, default=30,
                    help="ROS domains D (--jobs 1), D+1 and D+2 (--jobs 2) (default %(default)s)")
    ap.add_argument("--only", nargs="+", default=None, metavar="KEY",
                    help="these rows (15 s runs) instead of the --quick set")
    ap.add_argument("--out", default=None, help="folder of the two reports (default: a temp folder)")
    a = ap.parse_args()
    root = Path(a.out or tempfile.mkdtemp(prefix="evshield-bench-jobs-"))
    root.mkdir(parents=True, exist_ok=True)
    base = REPO / "scenarios" / "cases" / "base.yaml"
    rows = ["--quick"]
    if a.only:      # --only runs the base scenario's duration: make it the quick set's 15 s
        import yaml
        values = yaml.safe_load(base.read_text())
        values["duration_s"] = 15.0
        values["output_dir"] = str(REPO / "runs")
        base = root / "base.yaml"
        base.write_text(yaml.safe_dump(values), encoding="utf-8")
        rows = ["--only", *a.only]
    walls = {jobs: study(root / f"jobs{jobs}", jobs, domain, base, rows)
             for jobs, domain in ((1, a.domain_base), (2, a.domain_base + 1))}
    same = (root / "jobs1" / "REPORT.md").read_text() == (root / "jobs2" / "REPORT.md").read_text()
    what = f"rows {' '.join(a.only)}" if a.only else "evshield study cases --quick (4 rows)"
    print(f"{what}, 15 s each, ANDES plant, lock-step")
    print(f"{'jobs':>4} {'wall s':>8} {'speed-up':>9}")
    for jobs, wall in walls.items():
        print(f"{jobs:>4} {wall:8.1f} {walls[1] / wall:8.2f}x")
    print(f"REPORT.md of --jobs 2 {'identical to' if same else 'DIFFERS from'} --jobs 1 "
          f"(reports in {root})")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
