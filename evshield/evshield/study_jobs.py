"""Rows of a study as independent jobs: in this process, in a process pool, or on Dask.

A row's job is :func:`run_row`: it takes the row's scenario values, its run
folder, the baseline's recorded series (or ``None``) and a ROS domain, runs
the graph once (:func:`evshield.session.run_once`) and writes the row's
``metrics.json`` and ``frequencies.png`` (:func:`evshield.cmd_run.write_results`).
It is a plain picklable function of picklable arguments, so the same job runs

* in the study's own process (``--jobs 1``, the per-run progress line shown),
* in a ``concurrent.futures`` process pool (``--jobs N``, N > 1), writing
  straight into the row's run folder, or
* as a task on a Dask distributed cluster (``--dask ADDRESS``): the worker
  runs the graph in a scratch folder and sends the whole run folder back as
  bytes (metrics, PNG, run.json, params, logs, bag), which the client writes
  into the row's run folder.  The report writer and the cache then see the
  same folder whichever way the row ran.  The scenario's files must be
  readable on the workers under the same paths (``package://`` paths always
  are; relative paths resolve against the client's report folder).

Every running row has a ROS domain of its own: the client leases domains
``domain_base + 0 .. slots - 1`` to the rows it dispatches and takes a domain
back when its row ends, so no two rows ever share a domain, whichever worker
runs them (and the graph's discovery stays localhost-only: the launcher sets
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` in every node's environment).

Stopping: in a pool worker, SIGINT (Ctrl-C reaches the whole terminal
process group) raises ``KeyboardInterrupt`` inside the running row, whose
launcher then stops the row's nodes; outside a row it is ignored, so the
pool survives.  The client also asks every worker to stop its rows
(:meth:`Backend.stop`): a pool's shared event, or on Dask a worker-local flag
set through ``Client.run``; the run's ``on_tick`` hook sees it and ends the
run as Ctrl-C would.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Any

#: Highest ROS domain the scenario accepts (``ros.domain_id``).
MAX_DOMAIN = 101
#: How long the client waits for running rows to stop after Ctrl-C, s.
STOP_WAIT_S = 60.0


class FanoutError(RuntimeError):
    """Bad ``--jobs`` / ``--dask`` / ``--domain-base``, or the cluster is unusable."""


@dataclasses.dataclass(frozen=True)
class RowJob:
    """One row to run.

    Attributes
    ----------
    key : str                   the row's key (run folder name, progress label)
    values : dict               the row's scenario (nested); its ``ros.domain_id`` is replaced
                                by the domain the row is given
    base_dir : str              folder relative paths of the scenario resolve against
    run_dir : str               the row's run folder on the client
    baseline : RunSeries | None the no-mitigation twin's recorded series (reduction, figure)
    progress : bool             the run's own sim-time progress line
    ship : bool                 run in a scratch folder and return the folder's files
    study_id : str              which study the row belongs to (stop requests)
    """

    key: str
    values: dict
    base_dir: str
    run_dir: str
    baseline: Any = None
    progress: bool = False
    ship: bool = False
    study_id: str = ""


@dataclasses.dataclass
class RowResult:
    """What a row's job sends back.

    Attributes
    ----------
    key : str
    metrics : dict or None      ``metrics.json`` of the run (None when it failed)
    error : str                 first line of why it failed ('' when it did not)
    interrupted : bool          stopped by Ctrl-C / a stop request
    domain_id : int             the ROS domain it ran in
    wall_s : float              wall time of the job, s
    files : dict or None        ship: {path relative to the run folder: bytes}
    """

    key: str
    metrics: dict | None
    error: str = ""
    interrupted: bool = False
    domain_id: int = -1
    wall_s: float = 0.0
    files: dict[str, bytes] | None = None


# --------------------------------------------------------------------------- worker side

_STOPPED: set[str] = set()          # study ids whose rows must stop (this process)
_POOL_STOP = None                   # a process pool's shared stop event
_IN_ROW = threading.Event()         # a row is running in this process (pool workers)


def _stop_requested(study_id: str) -> bool:
    return study_id in _STOPPED or (_POOL_STOP is not None and _POOL_STOP.is_set())


def _pool_sigint(signum, frame):
    """SIGINT in a pool worker: interrupt the running row; between rows, nothing."""
    if _IN_ROW.is_set():
        raise KeyboardInterrupt


def _pool_sigterm(signum, frame):
    """SIGTERM in a pool worker: stop the running row's nodes as Ctrl-C would, else exit."""
    if _IN_ROW.is_set():
        raise KeyboardInterrupt
    os._exit(128 + signum)


def _pool_init(stop_event) -> None:
    """Initializer of a pool worker process."""
    global _POOL_STOP
    _POOL_STOP = stop_event
    signal.signal(signal.SIGINT, _pool_sigint)
    signal.signal(signal.SIGTERM, _pool_sigterm)
    # one BLAS thread per row: the rows run side by side
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def stop_rows_here(study_id: str, dask_worker=None) -> int:
    """Ask this process's rows of ``study_id`` to stop (``Client.run`` calls it on each worker)."""
    _STOPPED.add(study_id)
    return os.getpid()


def run_row(job: RowJob, domain_id: int) -> RowResult:
    """Run one row's graph in ROS domain ``domain_id``; write its metrics and figure.

    Never raises for a failed run: the result carries the error.  With
    ``job.ship`` the run happens in a scratch folder whose files come back in
    :attr:`RowResult.files` (``metrics.json``'s ``run_dir`` names the client's
    folder), and the scratch folder is removed.
    """
    from . import scenario as scn
    from .cmd_run import write_results
    from .session import run_once
    from .studies import _merge

    t0 = time.monotonic()
    result = RowResult(job.key, None, domain_id=domain_id)
    scratch = Path(tempfile.mkdtemp(prefix=f"evshield-{job.key}-")) if job.ship else None
    run_dir = scratch / job.key if scratch else Path(job.run_dir)

    def on_tick(graph, group):
        if _stop_requested(job.study_id):
            raise KeyboardInterrupt

    _IN_ROW.set()
    try:
        sc = scn.from_dict(_merge(job.values, {"ros": {"domain_id": int(domain_id)}}),
                           base_dir=Path(job.base_dir))
        if run_dir.exists():            # a stale or failed attempt: start the row afresh
            shutil.rmtree(run_dir)
        run_dir.mkdir(parents=True)
        out = run_once(sc, run_dir, label=job.key, progress=job.progress, on_tick=on_tick)
        if not out.ok:
            result.interrupted = out.error == "interrupted"
            raise RuntimeError(out.error)
        write_results(sc, run_dir, out, baseline_series=job.baseline)
        metrics = json.loads((run_dir / "metrics.json").read_text())
        if scratch is not None:         # the folder will live at the client's run_dir
            metrics["run_dir"] = job.run_dir
            (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2, default=str)
                                                  + "\n", encoding="utf-8")
        result.metrics = metrics
    except KeyboardInterrupt:
        result.interrupted, result.error = True, "interrupted"
    except (ValueError, RuntimeError, OSError) as exc:
        result.error = error_summary(str(exc)) or type(exc).__name__
    finally:
        _IN_ROW.clear()
        if scratch is not None:
            if run_dir.exists():
                result.files = {str(p.relative_to(run_dir)): p.read_bytes()
                                for p in sorted(run_dir.rglob("*")) if p.is_file()}
            shutil.rmtree(scratch, ignore_errors=True)
        result.wall_s = time.monotonic() - t0
    return result


def error_summary(text: str) -> str:
    """One line for a failed row: the failure's first line and, when it quotes a node's log,
    that node's own one-line reason (its first ``error:`` line), e.g. ``node attacker ...
    exited with status 2; last log lines from ...: (attacker: error: ... design failed: ...)``.
    """
    lines = text.strip().splitlines()
    if not lines:
        return ""
    why = next((ln.strip().lstrip("| ") for ln in lines[1:] if "error:" in ln), "")  # log: '  | …'
    return lines[0] + (f" ({why})" if why else "")


def unpack(result: RowResult, run_dir: Path) -> None:
    """Write a shipped row's files into its run folder on the client (replacing it)."""
    if result.files is None:
        return
    if run_dir.exists():
        shutil.rmtree(run_dir)
    for rel, data in result.files.items():
        path = run_dir / rel
        if run_dir.resolve() not in path.resolve().parents:
            raise FanoutError(f"row {result.key}: file {rel!r} lies outside its run folder")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    run_dir.mkdir(parents=True, exist_ok=True)


# --------------------------------------------------------------------------- client side

class _Done:
    """A finished future of the inline backend."""

    def __init__(self, value):
        self._value = value

    def done(self) -> bool:
        return True

    def result(self):
        return self._value


class Backend:
    """Where rows run.  ``slots`` rows at a time, each in a domain of its own."""

    slots = 1
    ship = False
    inline = True
    name = "this process"

    def submit(self, job: RowJob, domain_id: int):
        return _Done(run_row(job, domain_id))

    def stop(self, study_id: str) -> None:
        """Ask the running rows to stop (Ctrl-C)."""

    def close(self) -> None:
        pass


class PoolBackend(Backend):
    """``--jobs N``: a pool of N worker processes (spawned: no ROS state is forked)."""

    inline = False

    def __init__(self, jobs: int):
        import concurrent.futures as cf
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        self.slots = jobs
        self.name = f"{jobs} local worker processes"
        self._stop = ctx.Event()
        self._pool = cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx,
                                            initializer=_pool_init, initargs=(self._stop,))

    def submit(self, job, domain_id):
        return self._pool.submit(run_row, job, domain_id)

    def stop(self, study_id):
        self._stop.set()

    def close(self):
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskBackend(Backend):
    """``--dask ADDRESS``: rows are tasks on an existing Dask distributed cluster."""

    inline = False
    ship = True

    def __init__(self, address: str, jobs: int | None = None, timeout_s: float = 10.0):
        try:
            import distributed
        except ImportError:
            raise FanoutError("--dask needs the dask and distributed packages "
                              "(pip install -r requirements.txt)") from None
        try:
            self.client = distributed.Client(address, timeout=f"{timeout_s}s",
                                             set_as_default=False)
        except Exception as exc:  # noqa: BLE001 - any failure to connect is one message
            text = (str(exc).splitlines() or [type(exc).__name__])[0]
            raise FanoutError(f"cannot reach the Dask scheduler at {address}: {text}") from None
        workers = self.client.scheduler_info().get("workers", {})
        threads = sum(int(w.get("nthreads", 1)) for w in workers.values())
        if threads == 0:
            self.client.close()
            raise FanoutError(f"the Dask cluster at {address} has no workers")
        self.slots = jobs or threads
        self.name = (f"Dask at {address} ({len(workers)} workers, {threads} threads; "
                     f"{self.slots} rows at a time)")

    def submit(self, job, domain_id):
        return self.client.submit(run_row, job, domain_id, pure=False,
                                  key=f"evshield-row-{job.key}-{uuid.uuid4().hex[:8]}")

    def stop(self, study_id):
        try:
            self.client.run(stop_rows_here, study_id)
        except Exception:  # noqa: BLE001 - best effort while stopping
            pass

    def close(self):
        self.client.close()


@dataclasses.dataclass(frozen=True)
class Fanout:
    """How a study's rows run (``--jobs``, ``--dask``, ``--domain-base``).

    ``jobs`` None means 1 locally, and as many rows as the cluster has threads on Dask;
    ``domain_base`` None means the base scenario's ``ros.domain_id``.
    """

    jobs: int | None = None
    dask: str | None = None
    domain_base: int | None = None

    @property
    def parallel(self) -> bool:
        return self.dask is not None or (self.jobs or 1) > 1

    def check(self) -> None:
        """Fail early (one message) on an unusable --dask address or --domain-base."""
        if self.domain_base is not None and not 0 <= self.domain_base <= MAX_DOMAIN:
            raise FanoutError(f"--domain-base must be in 0..{MAX_DOMAIN}, got {self.domain_base}")
        if self.dask is not None:
            DaskBackend(self.dask, self.jobs).close()
        elif self.jobs:
            self.domains(self.jobs, 0 if self.domain_base is None else self.domain_base)

    def backend(self) -> Backend:
        if self.dask is not None:
            return DaskBackend(self.dask, self.jobs)
        if (self.jobs or 1) > 1:
            return PoolBackend(self.jobs)
        return Backend()

    def serial_base(self, base: dict) -> dict:
        """``base`` for a run made before the rows (reconnaissance): in ``domain_base``."""
        if self.domain_base is None:
            return base
        from .studies import _merge
        return _merge(base, {"ros": {"domain_id": self.domain_base}})

    def domains(self, slots: int, scenario_domain: int) -> list[int]:
        """The ``slots`` ROS domains the rows run in."""
        base = scenario_domain if self.domain_base is None else self.domain_base
        if base < 0 or base + slots - 1 > MAX_DOMAIN:
            raise FanoutError(f"{slots} rows at a time need ROS domains {base}..{base + slots - 1}"
                              f", which must lie within 0..{MAX_DOMAIN} (--domain-base)")
        return list(range(base, base + slots))


def parse_jobs(text: str | None) -> int | None:
    """``--jobs`` as given on the command line: a positive integer (or absent)."""
    if text is None:
        return None
    try:
        n = int(text)
    except ValueError:
        raise FanoutError(f"--jobs must be a positive integer, got {text!r}") from None
    if n < 1:
        raise FanoutError(f"--jobs must be a positive integer, got {n}")
    return n


class StudyProgress:
    """One progress line over all rows: done / total, running, elapsed, ETA (stderr).

    On a terminal the line is redrawn in place (notes go above it); otherwise a
    line is written whenever a row ends.
    """

    def __init__(self, total: int, stream=None, width: int = 24):
        self.total, self.width = total, width
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.t0 = time.monotonic()
        self.done = self.ran = self.running = 0
        self.t_first: float | None = None     # first dispatch (ETA from the rows that ran)
        self._last = 0.0

    def line(self) -> str:
        el = time.monotonic() - self.t0
        filled = int(self.width * self.done / self.total) if self.total else self.width
        bar = "#" * filled + "." * (self.width - filled)
        left = self.total - self.done
        if left == 0:
            eta = "done"
        elif self.ran and self.t_first is not None:
            per = (time.monotonic() - self.t_first) / self.ran
            eta = f"ETA {per * left / 60:.1f} min"
        else:
            eta = "ETA -"
        return (f"[study] [{bar}] {self.done}/{self.total} rows, {self.running} running, "
                f"{el / 60:.1f} min, {eta}")

    def _write(self, text: str, newline: bool) -> None:
        self.stream.write(("\r\x1b[K" if self.tty else "") + text + ("\n" if newline else ""))
        self.stream.flush()

    def note(self, text: str) -> None:
        self._write(text, True)
        if self.tty:
            self._write(self.line(), False)

    def started(self) -> None:
        self.running += 1
        if self.t_first is None:
            self.t_first = time.monotonic()
        self.draw(force=True)

    def finished(self, ran: bool) -> None:
        self.done += 1
        if ran:
            self.running -= 1
            self.ran += 1
        self._write(self.line(), not self.tty)

    def draw(self, force: bool = False) -> None:
        """Redraw the terminal line (at most once a second unless ``force``)."""
        if self.tty and (force or time.monotonic() - self._last >= 1.0):
            self._last = time.monotonic()
            self._write(self.line(), False)

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def new_study_id() -> str:
    return uuid.uuid4().hex


__all__ = ["RowJob", "RowResult", "run_row", "unpack", "Backend", "PoolBackend", "DaskBackend",
           "Fanout", "FanoutError", "StudyProgress", "parse_jobs", "stop_rows_here"]
