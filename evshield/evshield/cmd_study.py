"""``evshield study cases|delays|all|faults``: studies through the ROS graph, with a report."""

from __future__ import annotations

import datetime as dt
import sys
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("study", help="run a study through the ROS graph and write its report")
    p.add_argument("which", choices=("cases", "delays", "all", "faults"),
                   help="cases: case studies 1-4 and events; delays: Table 4 (attack 3 with "
                        "communication delays); all: every table and figure of the paper "
                        "(Tables 2-4, Figs. 3, 23, 26, uncertainty, clustering, threshold, "
                        "operating points, EV range and cost) and both of the above; faults: "
                        "the fault matrix injected into the running graph (evshield.study_faults)")
    p.add_argument("--quick", action="store_true",
                   help="a subset of short runs (cases, delays: 15 s, attacks 1 and 3 / the mixed "
                        "controller at 0 and 10 ms; all: 10 s, one row of every family, 1 day "
                        "of normal fluctuations)")
    p.add_argument("--out", default=None,
                   help="report folder (default reports/<date>-<which>; all: reports/<date>)")
    p.add_argument("--switching-hz", type=float, default=None,
                   help="skip the reconnaissance run and switch at this frequency, Hz")
    p.add_argument("--only", nargs="*", default=None, metavar="KEY", help="run only these rows")
    p.add_argument("--case", default=None, metavar="GRID",
                   help="cases: the rows of one grid only: new_england (the ANDES ieee39_full "
                        "case), static_exciters (issue 13's case; rows se_*), npcc or wecc "
                        "(issue 12; rows npcc_*, wecc_*); default the first two; with --quick, "
                        "that grid's counterpart of the quick subset")
    p.add_argument("--base", default="scenarios/cases/base.yaml",
                   help="the common scenario the rows override (default: %(default)s)")
    p.add_argument("--quiet", action="store_true", help="no per-run progress line")
    p.add_argument("--work", default=None,
                   help="faults: folder of the rows' runs and bags (default runs/faults-<date>)")
    p.add_argument("--reuse", action="store_true",
                   help="faults: judge rows whose finished run is already in --work again "
                        "instead of running them")
    p.add_argument("--domain-id", type=int, default=None,
                   help="faults: ROS_DOMAIN_ID of the runs (default 44; cases, delays and "
                        "all take --domain-base)")
    p.add_argument("--jobs", default=None, metavar="N",
                   help="cases, delays, all: run N rows at a time, each in its own ROS domain "
                        "(--domain-base + 0..N-1) and run folder, with one progress line over "
                        "all rows (default 1; with --dask: the cluster's threads)")
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="cases, delays, all: send the rows to this Dask distributed scheduler "
                        "(e.g. tcp://127.0.0.1:8786); each worker runs its rows' graphs locally "
                        "with localhost-only discovery and sends the run folder back")
    p.add_argument("--domain-base", type=int, default=None, metavar="D",
                   help="cases, delays, all: first ROS domain of the rows (default: the base "
                        "scenario's ros.domain_id)")
    p.set_defaults(func=main)


def main(args) -> int:
    import signal

    from . import studies as st
    from .study_jobs import Fanout, FanoutError, parse_jobs

    jobs = parse_jobs(args.jobs)
    if args.which == "faults" and (jobs is not None or args.dask or args.domain_base is not None):
        raise FanoutError("--jobs, --dask and --domain-base are for cases, delays and all; the "
                          "fault matrix runs its rows one at a time (--domain-id)")
    if args.which != "faults" and args.domain_id is not None:
        raise ValueError(f"--domain-id is for 'study faults'; 'study {args.which}' takes "
                         f"--domain-base (the first ROS domain of its rows)")
    fanout = Fanout(jobs, args.dask, args.domain_base)
    fanout.check()
    if args.case is not None and args.which != "cases":
        raise ValueError("--case is for 'study cases'")
    if args.case is not None and args.case not in st.GRIDS:
        raise ValueError(f"--case: unknown grid {args.case!r}; grids are {', '.join(st.GRIDS)}")
    today = dt.date.today().isoformat()
    default = f"reports/{today}" if args.which == "all" else f"reports/{today}-{args.which}"
    out_dir = Path(args.out or default).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    if args.which == "faults":
        from .study_faults import run_study

        if args.domain_id is None:
            args.domain_id = 44
        if not 0 <= args.domain_id <= 101:
            raise ValueError(f"--domain-id must be in 0..101, got {args.domain_id}")
        work = Path(args.work or f"runs/faults-{today}{'-quick' if args.quick else ''}").resolve()
        report, ok = run_study(out_dir, work, args.quick, args.only, args.domain_id,
                               progress=not args.quiet, reuse=args.reuse)
        print(report)
        print(f"[study] report: {out_dir / 'REPORT.md'}", file=sys.stderr)
        return 0 if ok else 1

    def terminate(signum, frame):
        raise KeyboardInterrupt   # SIGTERM: stop the running rows' nodes, like Ctrl-C
    signal.signal(signal.SIGTERM, terminate)
    base = st.base_scenario(Path(args.base))
    if args.which == "all":
        from .study_all import run_all

        report, ok = run_all(out_dir, base, args.quick, not args.quiet, args.switching_hz, args.only,
                             fanout=fanout)
        (out_dir / "REPORT.md").write_text(report, encoding="utf-8")
        print(f"[study] report: {out_dir / 'REPORT.md'}", file=sys.stderr)
        return 0 if ok else 1
    cases = select_rows(args.which, args.case, args.quick, args.only)
    hz = st.switching_frequencies(cases, base, out_dir, not args.quiet, args.switching_hz,
                                  recon_base=fanout.serial_base(base))
    results = st.run_cases(cases, out_dir, base, hz, progress=not args.quiet,
                           duration_s=15.0 if args.quick else None, fanout=fanout)
    if args.which == "cases":
        title = "EV-Shield case studies"
        report = st.report_markdown(results, 0.0, title + (" (quick subset)" if args.quick else ""),
                                    st.checks(results), summary=st.grids_table(results, hz))
    else:
        title = "EV-Shield communication-delay study (paper Table 4, section 5.3)"
        report = st.report_markdown(results, 0.0, title + (" (quick subset)" if args.quick else ""),
                                    [], summary=st.delay_table_markdown(results),
                                    differences=st.DIFFERENCES[:4])
    (out_dir / "REPORT.md").write_text(report, encoding="utf-8")
    print(report)
    print(f"[study] report: {out_dir / 'REPORT.md'}", file=sys.stderr)
    return 0 if all(r.metrics is not None for r in results) else 1


def select_rows(which: str, case: str | None, quick: bool, only: list[str] | None) -> list:
    """The rows of ``study cases|delays`` to run, baselines included: ``--quick`` (cases: the
    New England subset, or its counterpart on the grid ``case`` names), ``--only``, or all
    (of ``case``'s grid when given)."""
    from . import studies as st

    if which == "cases":
        grids = (case,) if case else st.DEFAULT_GRIDS
        cases = st.case_list(grids)
        subset = [st.GRIDS[g].key_prefix + k for g in (grids if case else ("new_england",))
                  for k in st.QUICK]
    else:
        cases, subset = st.delay_case_list(), list(st.QUICK_DELAYS)
    keys = set(subset) if quick else set(only or [c.key for c in cases])
    unknown = keys - {c.key for c in cases}
    if unknown:
        raise ValueError(f"unknown rows {sorted(unknown)}; rows are "
                         + ", ".join(c.key for c in cases))
    # keep the baselines the chosen rows are measured against
    keys |= {c.baseline for c in cases if c.key in keys and c.baseline}
    return [c for c in cases if c.key in keys]
