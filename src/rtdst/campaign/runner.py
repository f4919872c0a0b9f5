"""Run a campaign on dask.distributed, one task per case, resumable.

Each case writes into ``out_dir/<id>/``: ``simulation.nc``, ``test.nc`` (when tested),
``rigid.nc`` (when simulated on a rigid base) and, last and atomically, ``case.json``::

    {"id", "record", "pga_g", "overrides", "test", "rigid", "fingerprint",
     "status": "done" | "failed", "error"?, "error_type"?, "traceback"?,
     "seconds", "cpu_seconds",
     "peaks": {"simulation": {building: {response: value}}, "test"?: …, "rigid"?: …},
     "comparison"?: {building: {response: metrics}},
     "criteria"?: the RTHS benchmark's J1–J9 (rtdst.results.criteria)}

(peaks in m, m/s², N; comparison as :func:`rtdst.results.compare`; ``seconds`` wall time
and ``cpu_seconds`` the CPU time of the case's thread — less than ``seconds`` when the machine
is shared; non-finite numbers are ``null``).

A case is done only when its ``case.json`` says so, its fingerprint matches the case's
configuration and all its files are complete result files (their completeness marker,
design §9.1); resuming skips done cases and reruns the others, first deleting what the
earlier run left, temporary files of a killed write included.
``out_dir/campaign.json`` summarises every case. With a remote scheduler, ``out_dir`` and the
reduction cache (``$RTDST_CACHE_DIR``) must be on a file system the workers share, at the same
path.
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import xarray as xr

import rtdst.workflow as workflow
from rtdst.campaign.spec import Campaign, Case
from rtdst.interrupts import check_stop
from rtdst.results import (
    attr_flag,
    compare,
    criteria_block,
    is_complete,
    peaks,
    remove_temporaries,
    save,
)
from rtdst.results.files import write_text
from rtdst.version import __version__

CASE_FILE = "case.json"
SUMMARY_FILE = "campaign.json"
SIMULATION_FILE = "simulation.nc"
TEST_FILE = "test.nc"
RIGID_FILE = "rigid.nc"

WORKER_BYTES = 0.5e9
"""Memory of one local worker process running a case (bytes): 0.24 GB resident with rtdst,
numpy, numba and dask.distributed imported (measured), plus a case's model, histories and
compiled kernels."""

SCHEDULER_TIMEOUT = "10s"
"""How long to try to reach a ``--scheduler`` before giving up."""

_NETCDF_LOCK = threading.Lock()
"""HDF5 (under netCDF4) is not thread-safe: one file written at a time per worker process."""

Progress = Callable[[int, int, int, int], None] | None
"""``progress(done, running, failed, total)``, called at the start and after every change;
``done`` includes the cases found done, ``running`` counts the cases on the workers."""


@dataclass
class CampaignResult:
    """What a campaign run left in ``out_dir``: the ``case.json`` records in campaign order.

    ``ran`` are the cases run by this call, ``skipped`` those found done; ``timings`` (s):
    ``reduction`` (soil reductions in the client), ``cluster`` (start-up), ``total``.
    """

    out_dir: Path
    cases: list[dict[str, Any]]
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def done(self) -> list[str]:
        return [c["id"] for c in self.cases if c["status"] == "done"]

    @property
    def failed(self) -> list[str]:
        return [c["id"] for c in self.cases if c["status"] == "failed"]

    @property
    def summary_path(self) -> Path:
        return self.out_dir / SUMMARY_FILE

    def case_dir(self, case_id: str) -> Path:
        return self.out_dir / case_id


def expected_files(case: Case) -> list[str]:
    """The result files a done case has besides ``case.json``."""
    return ([SIMULATION_FILE] + ([TEST_FILE] if case.test else [])
            + ([RIGID_FILE] if case.rigid else []))


def stored_record(case: Case, case_dir: Path) -> dict[str, Any] | None:
    """The stored ``case.json`` of ``case`` if the case is done there, else ``None``."""
    try:
        record = json.loads((case_dir / CASE_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if (not isinstance(record, dict) or record.get("status") != "done"
            or record.get("fingerprint") != case.fingerprint):
        return None
    if not all(is_complete(case_dir / name) for name in expected_files(case)):
        return None
    return record


def run_case(case: Case, case_dir: str) -> dict[str, Any]:
    """Run one case into ``case_dir`` (on a worker) and return its ``case.json`` record.

    Any exception makes the case ``failed`` with its message; the files written before it
    stay (e.g. the simulation when the test fails). A test that stopped early (NaN, limit,
    lost lab) is kept with its comparison over the span it covers, and fails the case.
    """
    directory = Path(case_dir)
    _clear(directory)
    start, cpu = time.perf_counter(), time.thread_time()
    record = _describe(case)
    record["peaks"] = {}
    try:
        _execute(case, directory, record)
    except Exception as error:
        record.update(status="failed", error=str(error) or type(error).__name__,
                      error_type=type(error).__name__, traceback=traceback.format_exc())
    else:
        record["status"] = "done"
    record["seconds"] = time.perf_counter() - start
    record["cpu_seconds"] = time.thread_time() - cpu
    _write_json(directory / CASE_FILE, record)
    return record


def _execute(case: Case, directory: Path, record: dict[str, Any]) -> None:
    """Simulation, rigid-base simulation, then test; peaks land in ``record`` as they come."""
    model = workflow.build(case.config)
    excitation = workflow.excitation_for(model)  # the record read once, for both runs
    simulation = workflow.simulate(model, excitation)
    _save(simulation, directory / SIMULATION_FILE)
    record["peaks"]["simulation"] = peaks(simulation)
    if case.rigid_config is not None:
        rigid = workflow.simulate(workflow.build(case.rigid_config))
        _save(rigid, directory / RIGID_FILE)
        record["peaks"]["rigid"] = peaks(rigid)
    if case.test:
        test = workflow.run_test(model, excitation, realtime=False)
        _save(test, directory / TEST_FILE)
        record["peaks"]["test"] = peaks(test)
        record["comparison"] = compare(test, simulation)
        record["criteria"] = criteria_block(test, simulation)
        if not attr_flag(test, "completed", default=True):
            raise RuntimeError(f"the test stopped early: {test.attrs.get('stopped_because')}")


def usable_cores() -> int:
    """CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def check_workers(workers: int, processes: bool = True, cores: int | None = None,
                  available: int | None = None) -> None:
    """Refuse more local workers than the machine has cores (worker processes) or memory
    for, with a :class:`~rtdst.config.sizes.SizeError` saying how many fit."""
    from rtdst.config.sizes import SizeError, available_bytes

    cores = usable_cores() if cores is None else cores
    if processes and workers > cores:
        raise SizeError(f"--workers {workers}: this machine has {cores} CPU core(s) for "
                        f"rtdst; use --workers {cores} or fewer (or --scheduler for a cluster)")
    free = available_bytes() if available is None else available
    fit = int(0.8 * free // WORKER_BYTES)
    if workers > max(1, fit):
        raise SizeError(f"--workers {workers}: {workers} workers need about "
                        f"{workers * WORKER_BYTES / 1e9:.3g} GB but {free / 1e9:.3g} GB of "
                        f"memory are available; use --workers {max(1, fit)} or fewer")


def run_campaign(campaign: Campaign, out_dir: str | Path, *, scheduler: str | None = None,
                 workers: int | None = None, progress: Progress = None,
                 processes: bool = True) -> CampaignResult:
    """Run the cases of ``campaign`` that are not done in ``out_dir``, in parallel.

    Without ``scheduler`` a local cluster of ``workers`` (default 2) single-threaded worker
    processes is started (``processes=False``: threads in this process, for tests); with it,
    the cases go to that dask scheduler (e.g. ``"tcp://host:8786"``) and ``workers`` is not
    used. ``workers`` beyond the machine's cores or memory is refused before anything runs
    (:func:`check_workers`). The soil reductions the cases need are computed here first, once
    per distinct soil, into the shared cache. A failing case is recorded and does not stop
    the others.
    """
    if scheduler is None and workers is not None:
        check_workers(workers, processes)
    start = time.perf_counter()
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    total = len(campaign.cases)
    records: dict[str, dict[str, Any]] = {}
    for case in campaign.cases:
        stored = stored_record(case, out / case.id)
        if stored is not None:
            records[case.id] = stored
    skipped = list(records)
    todo = [case for case in campaign.cases if case.id not in records]
    timings: dict[str, float] = {}

    def tell(running: int = 0) -> None:
        if progress is not None:
            failed = sum(r["status"] == "failed" for r in records.values())
            progress(len(records) - failed, running, failed, total)

    try:
        tell()
        t0 = time.perf_counter()
        queue = deque(_prepare_reductions(todo, out, records))
        timings["reduction"] = time.perf_counter() - t0
        tell()
        if queue:
            t0 = time.perf_counter()
            with _client(scheduler, workers, processes, len(queue)) as client:
                timings["cluster"] = time.perf_counter() - t0
                _run_on(client, queue, out, records, tell)
    finally:
        timings["total"] = time.perf_counter() - start
        result = CampaignResult(
            out, [records.get(case.id) or {**_describe(case), "status": "pending"}
                  for case in campaign.cases],
            [case.id for case in todo if case.id in records], skipped, timings)
        _write_summary(campaign, result)
    return result


def _prepare_reductions(todo: list[Case], out: Path,
                        records: dict[str, dict[str, Any]]) -> list[Case]:
    """Fill the reduction cache once per distinct soil; cases whose reduction fails are
    recorded as failed. Returns the cases left to run."""
    from rtdst.branch.cache import cache_key, cached_reduction
    from rtdst.config.sizes import check_soil_size

    failures: dict[str, Exception] = {}
    ready: set[str] = set()
    left = []
    for case in todo:
        check_stop()  # between reductions (each has its own safe points)
        key = cache_key(case.config) if case.config.soil.kind != "rigid" else None
        if key is not None and key not in ready and key not in failures:
            try:
                check_soil_size(case.config)
                cached_reduction(case.config)
            except Exception as error:
                failures[key] = error
            else:
                ready.add(key)
        if key in failures:
            error = failures[key]
            records[case.id] = _failure(case, out, f"soil reduction failed: {error}", error)
        else:
            left.append(case)
    return left


@contextmanager
def _client(scheduler: str | None, workers: int | None, processes: bool,
            n_cases: int) -> Iterator[Any]:
    """A dask client: to ``scheduler``, or to a local cluster closed with it."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=SCHEDULER_TIMEOUT)
        except (OSError, ValueError, TypeError) as error:
            raise ConnectionError(f"cannot reach the dask scheduler {scheduler!r} within "
                                  f"{SCHEDULER_TIMEOUT}: {error}") from None
        with client:
            yield client
        return
    n = max(1, min(workers or 2, n_cases))
    with (LocalCluster(n_workers=n, threads_per_worker=1, processes=processes,
                       dashboard_address=None) as cluster,
          Client(cluster) as client):
        yield client


def _run_on(client: Any, queue: deque[Case], out: Path, records: dict[str, dict[str, Any]],
            tell: Callable[[int], None]) -> None:
    """Keep every worker thread busy with one case until the queue is empty."""
    from distributed import as_completed

    running: dict[Any, tuple[Case, float]] = {}
    completed = as_completed()

    def submit() -> None:
        slots = max(1, sum(client.nthreads().values()))
        while queue and len(running) < slots:
            case = queue.popleft()
            future = client.submit(run_case, case, str(out / case.id), pure=False,
                                   key=f"rtdst-case-{case.id}-{os.urandom(4).hex()}")
            running[future] = (case, time.perf_counter())
            completed.add(future)

    submit()
    tell(len(running))
    while running:
        check_stop()  # a safe point every 0.1 s: a stop leaves the cases not done pending
        if not completed.has_ready():
            time.sleep(0.1)
            continue
        for future in completed.next_batch(block=False):
            case, started = running.pop(future)
            try:
                records[case.id] = future.result()
            except Exception as error:  # the worker was lost, the task cancelled, …
                records[case.id] = _failure(
                    case, out, f"the case did not complete on the cluster: "
                    f"{type(error).__name__}: {error}", error, time.perf_counter() - started)
        submit()
        tell(len(running))


def _describe(case: Case) -> dict[str, Any]:
    return {"id": case.id, "record": case.record, "pga_g": case.pga_g,
            "overrides": case.overrides, "test": case.test, "rigid": case.rigid,
            "fingerprint": case.fingerprint}


def _failure(case: Case, out: Path, message: str, error: BaseException,
             seconds: float = 0.0) -> dict[str, Any]:
    """Record (and write) a case that failed outside :func:`run_case`."""
    record = {**_describe(case), "status": "failed", "error": message,
              "error_type": type(error).__name__, "seconds": seconds, "peaks": {}}
    _clear(out / case.id)
    _write_json(out / case.id / CASE_FILE, record)
    return record


def _clear(directory: Path) -> None:
    """Make ``directory`` and remove what an earlier run of the case left in it (temporary
    files of a killed write included)."""
    directory.mkdir(parents=True, exist_ok=True)
    for name in (CASE_FILE, SIMULATION_FILE, TEST_FILE, RIGID_FILE):
        (directory / name).unlink(missing_ok=True)
    remove_temporaries(directory)


def _write_summary(campaign: Campaign, result: CampaignResult) -> None:
    summary = {
        "title": campaign.title,
        "source": campaign.source,
        "system": campaign.system,
        "defaults": campaign.defaults,
        "rtdst_version": __version__,
        "total": len(result.cases),
        "done": len(result.done),
        "failed": len(result.failed),
        "ran": result.ran,
        "skipped": result.skipped,
        "timings": result.timings,
        "cases": result.cases,
    }
    _write_json(result.summary_path, summary)


def _save(ds: xr.Dataset, path: Path) -> None:
    """:func:`rtdst.results.save` (atomic, marked complete), one file at a time."""
    with _NETCDF_LOCK:
        save(ds, path)


def _write_json(path: Path, data: dict[str, Any]) -> None:
    """Strict JSON (non-finite numbers as ``null``), written atomically."""
    write_text(path, json.dumps(_finite(data), indent=2, allow_nan=False, default=str) + "\n")


def _finite(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
