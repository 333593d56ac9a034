"""A study: named jobs run on dask.distributed, each job's row streamed to OUT/runs.jsonl as it
finishes (`caic sweep`).

A `Job` names its function by import path ("caic.experiments.sweeps:gain_job") and its keyword
arguments (plain JSON), the scenario it runs and the rig file it reads. Its line in runs.jsonl
records all of that, the rig file's sensor-noise seed and the SHA-256 of its inputs (the function,
the arguments and the rig file's document, with the files it extends), so that:

- a study stopped halfway keeps every finished line, and run again with `resume` it runs only the
  jobs whose inputs hash has no line yet;
- any line replays alone, bit for bit (`replay`): the same function on the same inputs in this
  process gives the same row;
- the table and figures of a study are built from the file alone (`rows`).

A job returns {"row": {...}} and, when other jobs take its run's trace (the model-error sweep's
baseline), {"trace": array}; the trace travels to them through Dask (a future passed as an
argument), and to OUT/traces/ only for a job marked `keep`. Time series never come back whole.

The cluster is a LocalCluster of worker processes, one per core (or `workers`), started and
stopped here, or an existing one at `scheduler` (tcp://HOST:PORT, started with Dask's own
`dask scheduler` and `dask worker`), whose workers must see the same rig files at the same paths
(a worker whose file differs fails its job, its hash named). Dask is the `cluster` extra.
"""
from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import importlib
import json
import math
import os
import pathlib
import re
import signal
import time

import numpy as np

from caic.schema import load_toml

RUNS = "runs.jsonl"
TRACES = "traces"
INSTALL = "pip install -e '.[cluster]'"


@dataclasses.dataclass(frozen=True)
class Job:
    """One run of a study: `fn(**kwargs)` in a worker. `needs` maps a keyword of fn to the key of
    a job of the same study whose trace it takes (passed when that job runs in the same study;
    without it, fn computes the trace itself: a resumed or replayed job stands alone)."""

    key: str                      # readable and unique in the study: "tension L=3%"
    fn: str                       # "module:function"
    kwargs: dict                  # JSON: what the line records
    scenario: dict                # the full scenario the job runs (JSON)
    config: str                   # the rig file it reads
    needs: dict = dataclasses.field(default_factory=dict)
    keep: bool = False            # write the job's trace to OUT/traces/


class StudyError(RuntimeError):
    """A job that failed in its worker: the job (its key and scenario) and what it raised."""


def plain(value):
    """JSON's value of a row: tuples as lists, numpy scalars as numbers, NaN and infinities as
    null (runs.jsonl is strict JSON)."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return plain(dataclasses.asdict(value))
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def config_sha256(path: str) -> str:
    """The rig file's hash: its document with every file it `extends` merged in (caic.schema),
    as canonical JSON, so that a change to the file it extends changes its runs' hashes too."""
    doc = load_toml(path)
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":"), default=str).encode()).hexdigest()


def inputs_sha256(fn: str, kwargs: dict, config_sha256: str) -> str:
    """The hash a line is known by: the function, its arguments (canonical JSON) and the rig file's bytes."""
    text = json.dumps({"fn": fn, "kwargs": plain(kwargs), "config_sha256": config_sha256},
                      sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def rig_seed(config: str):
    """The rig file's [sensors] seed (the sensor noise's NumPy seed; from the file it extends
    when it names none itself), None when none names one."""
    return load_toml(config).get("sensors", {}).get("seed")


def call(fn: str, kwargs: dict, config: str, expected_sha256: str, deps: dict | None = None) -> dict:
    """Run one job here (in a worker, or in this process for a replay): fn(**kwargs), with each
    dependency's trace under its keyword. RuntimeError when the rig file here is not the one the
    study hashed."""
    have = inputs_sha256(fn, kwargs, config_sha256(config))
    if have != expected_sha256:
        raise RuntimeError(f"the inputs here hash to {have[:12]}, the study's to {expected_sha256[:12]}: "
                           f"{config} differs on this worker")
    module, _, name = fn.partition(":")
    func = getattr(importlib.import_module(module), name)
    extra = {k: d.get("trace") for k, d in (deps or {}).items()}
    return func(**kwargs, **extra)


def line_of(job: Job, digest: str, config_sha256: str, seed) -> dict:
    """What runs.jsonl records of a job, before its row or error."""
    return {"key": job.key, "inputs_sha256": digest, "fn": job.fn, "kwargs": plain(job.kwargs),
            "config": job.config, "config_sha256": config_sha256, "seed": seed,
            "scenario": plain(job.scenario)}


def read_lines(path: pathlib.Path) -> list:
    """Every whole line of runs.jsonl (a line cut by a kill, the last one, is left out)."""
    if not path.exists():
        return []
    out = []
    for text in path.read_text().splitlines():
        try:
            out.append(json.loads(text))
        except json.JSONDecodeError:
            continue
    return out


def _drop_cut_line(path: pathlib.Path) -> None:
    """Cut the file after its last newline: a line a kill left half written goes, so that the
    next line appended starts a line of its own."""
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as fh:
            fh.truncate(data.rfind(b"\n") + 1)


def finished(path: pathlib.Path) -> dict:
    """inputs_sha256 -> the line, for each job with a row (a failed job has none: it runs again)."""
    return {ln["inputs_sha256"]: ln for ln in read_lines(path) if ln.get("row") is not None}


def rows(out: pathlib.Path, jobs) -> list:
    """The rows of the jobs, in the jobs' order, from OUT/runs.jsonl alone (a job without a row
    in it is left out)."""
    done = finished(out / RUNS)
    found = []
    for job in jobs:
        digest = inputs_sha256(job.fn, job.kwargs, config_sha256(job.config))
        if digest in done:
            found.append(done[digest]["row"])
    return found


def replay(line: dict) -> dict:
    """The row of one line of runs.jsonl, run again alone in this process from what the line
    records (equal to the line's row, bit for bit, when nothing it hashes has changed)."""
    return plain(call(line["fn"], line["kwargs"], line["config"], line["inputs_sha256"])["row"])


# What a LocalCluster's scheduler, nannies and workers poll while the jobs run, slowed: the event
# loop's tick (20 ms by default: only its blocked-loop warning reads it), the system monitor
# (0.5 s: the dashboard's plots), the nannies' memory check (0.1 s; a job past its memory is still
# caught within 1 s) and work stealing (its 0.1 s rebalancing: one thread a worker and jobs of like
# size queue on the scheduler anyway). Measured here, a LocalCluster of 2 idle workers for 20 s:
# 0.095-0.12 CPU s per wall s with Dask's defaults, 0.015 with these; the study's CPU beyond its
# jobs' is that times the wall time, which a loaded machine stretches (bench/bench_study.py measures a study)
IDLE_CONFIG = {"distributed.admin.tick.interval": "1s", "distributed.admin.system-monitor.interval": "5s",
               "distributed.worker.memory.monitor-interval": "1s", "distributed.scheduler.work-stealing": False}


def check_scheduler(scheduler: str | None) -> None:
    """ValueError naming the argument for a scheduler address that is not tcp://HOST:PORT (or
    tls://), before anything of a study is touched."""
    if scheduler and not re.fullmatch(r"(tcp|tls)://[^\s:/]+:\d+", scheduler):
        raise ValueError(f"scheduler: expected tcp://HOST:PORT, got {scheduler!r}")


@contextlib.contextmanager
def client(scheduler: str | None = None, workers: int = 0):
    """A dask.distributed Client: on the cluster at `scheduler`, or on a LocalCluster of
    `workers` processes (0: one per core, one thread each) that is closed on the way out."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ValueError(f"a study runs on Dask, which is not installed here: {INSTALL}") from None
    if scheduler:
        check_scheduler(scheduler)
        try:
            c = Client(scheduler, timeout=10)
        except OSError as exc:
            raise ValueError(f"scheduler: no Dask scheduler answers at {scheduler} ({exc})") from None
        with c:
            yield c
        return
    n = workers or os.cpu_count() or 1
    # the dashboard on a free port (two studies at once never collide); it serves only with bokeh
    # Dask's statistical profiler off in these workers: it samples the running job's stack every
    # 10 ms; measured here (4 gain runs of 20 s on 2 workers), a worker's CPU beyond its job
    # thread's was 19-22% of the job's with it, 9-11% without; a cluster at --scheduler keeps
    # its own configuration. IDLE_CONFIG: the polls of an idle cluster
    import dask
    with _ignoring_sigint(), dask.config.set({"distributed.worker.profile.enabled": False, **IDLE_CONFIG}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0")
    with cluster, Client(cluster) as c:
        yield c


@contextlib.contextmanager
def _ignoring_sigint():
    """SIGINT ignored while the worker processes start, so that they inherit it ignored: Ctrl-C at
    a terminal reaches the whole process group, and the workers leave stopping to this process
    (which closes the cluster) instead of each dying with a traceback."""
    try:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:   # not the main thread: nothing to inherit
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _trace_path(out: pathlib.Path, key: str) -> pathlib.Path:
    return out / TRACES / (re.sub(r"[^A-Za-z0-9.=_-]+", "_", key) + ".npy")


def run(jobs, out: pathlib.Path, *, scheduler: str | None = None, workers: int = 0,
        resume: bool = False, progress=None, report=None, on=None) -> dict:
    """Run the jobs not yet in OUT/runs.jsonl (all of them, the file started anew, without
    resume), a line appended and flushed as each finishes. progress(done, total, elapsed_s) after
    each; report(line) for each failed job (the study goes on). `on`: a Client already open (a
    study that runs batch after batch, caic.experiments.tune), else one is opened and closed here.
    Returns {"ran", "skipped", "failed": [line, ...]}. A KeyboardInterrupt stops the cluster and
    leaves every finished line."""
    jobs = list(jobs)
    keys = [j.key for j in jobs]
    if len(set(keys)) != len(keys):
        raise ValueError(f"a study's job keys must be unique: {sorted({k for k in keys if keys.count(k) > 1})}")
    out.mkdir(parents=True, exist_ok=True)
    path = out / RUNS
    hashes, seeds = {}, {}
    for cfg in {j.config for j in jobs}:
        hashes[cfg], seeds[cfg] = config_sha256(cfg), rig_seed(cfg)
    planned = [(j, inputs_sha256(j.fn, j.kwargs, hashes[j.config])) for j in jobs]
    done = finished(path) if resume else {}
    if resume and path.exists():
        _drop_cut_line(path)
    todo = [(j, d) for j, d in planned if d not in done]
    failed = []
    t0 = time.perf_counter()
    if progress:
        progress(0, len(todo), 0.0)
    mode = "a" if resume else "w"
    if not todo:
        if not resume:
            path.write_text("")
        return {"ran": 0, "skipped": len(planned), "failed": failed}
    from distributed import as_completed
    # the cluster first: a scheduler that does not answer leaves runs.jsonl as it was
    with (contextlib.nullcontext(on) if on is not None else client(scheduler, workers)) as c, open(path, mode) as fh:
        futures, by_key = {}, {}
        for job, digest in todo:   # in order: a job's dependencies are submitted before it
            deps = {k: by_key[key] for k, key in job.needs.items() if key in by_key}
            f = c.submit(call, job.fn, job.kwargs, job.config, digest, deps,
                         key=f"{job.key}-{digest[:16]}", pure=False)
            futures[f], by_key[job.key] = (job, digest), f
        for n, f in enumerate(as_completed(futures), 1):
            job, digest = futures[f]
            line = line_of(job, digest, hashes[job.config], seeds[job.config])
            try:   # a job that raised, or was lost with its worker (Dask's KilledWorker)
                result = f.result()
            except Exception as exc:   # noqa: BLE001 (the study goes on; the line says what)
                line["error"] = f"{type(exc).__name__}: {exc}"
                failed.append(line)
                if report:
                    report(line)
            else:
                line["row"] = plain(result["row"])
                if job.keep and result.get("trace") is not None:
                    _trace_path(out, job.key).parent.mkdir(exist_ok=True)
                    np.save(_trace_path(out, job.key), np.asarray(result["trace"]))
            fh.write(json.dumps(line, allow_nan=False, separators=(",", ":")) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
            if progress:
                progress(n, len(todo), time.perf_counter() - t0)
    return {"ran": len(todo), "skipped": len(planned) - len(todo), "failed": failed}
