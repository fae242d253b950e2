"""Where a sweep's runs go: this machine's process pool, or a Dask cluster (pure; no ROS).

    results = run_jobs(fn, jobs, workers=2)                        # local: a process pool
    results = run_jobs(fn, jobs, executor="dask")                   # a LocalCluster here
    results = run_jobs(fn, jobs, executor="dask", scheduler="tcp://head:8786")

``fn`` is a module-level function of one picklable job, and the results come back in the
order of ``jobs`` whatever ran where: a run is a function of its job alone (its seed is in
the job), so the same jobs give the same results on either executor. ``local`` is
``concurrent.futures.ProcessPoolExecutor`` (``workers`` <= 1: in this process). ``dask``
submits the jobs in chunks to ``dask.distributed``: without ``scheduler`` to a
``LocalCluster`` of ``workers`` processes of one thread each, started and stopped here;
with it to that running cluster, whose workers must have this project installed (the same
``.venv``, docs/benchmarks.md). A progress bar with an ETA (tqdm, on stderr when it is a
terminal) shows on a sweep that takes more than ``PROGRESS_DELAY`` s.

Every chunk runs with the model's RK4 step compiled (``model="auto"``: numba where it is
installed, ``pendubot_model.integrate.use_backend``), which changes no bit of a run and
makes the default robustness sweep about 1.25 x faster (docs/benchmarks.md, "Throughput");
``NUMBA_DISABLE_JIT=1`` in the environment runs it in Python. In this process
(``workers`` <= 1) the backend goes back after the sweep.

The pool's workers run their BLAS single-threaded (``BLAS_THREADS``, as dask's workers do
by default): a run's linear algebra is on 4 x 4 matrices, which a BLAS runs on one thread
anyway, and a BLAS's idle threads spinning beside the other workers' cost a third of a
sweep's CPU on a 2-core machine. Set in the environment the workers start with, so where
the calling process has loaded numpy already (it is then forked with its BLAS as loaded)
it has no effect; a variable the caller set is left as it is.
"""
from __future__ import annotations

import contextlib
import os
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable, List, Optional, Sequence

EXECUTORS = ("local", "dask")
PROGRESS_DELAY = 3.0  # s before the bar shows (a short sweep prints nothing)
BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def _single_threaded_blas():
    """The BLAS thread variables at 1 where unset (module docstring), restored after."""
    unset = [k for k in BLAS_THREADS if k not in os.environ]
    for k in unset:
        os.environ[k] = "1"
    try:
        yield
    finally:
        for k in unset:
            os.environ.pop(k, None)


MODELS = ("auto", "python", "numba")  # pendubot_model.integrate.CHOICES


def _check_model(model: str) -> None:
    if model not in MODELS:
        raise ValueError(f"model: one of {', '.join(MODELS)}; got {model!r}")


def model_backend(model: str = "auto") -> str:
    """The model backend ``model`` stands for on this machine: ``auto`` is numba where it
    imports, else python."""
    _check_model(model)
    from pendubot_model.integrate import resolve_backend

    return resolve_backend(model)


def _chunk(fn: Callable, jobs: Sequence, model: str = "python") -> list:
    """The chunk's runs, the model's step in ``model`` (a worker without numba runs
    ``auto`` in Python: the same results)."""
    from pendubot_model import integrate

    integrate.use_backend(model_backend(model))
    return [fn(j) for j in jobs]


def _chunks(jobs: Sequence, size: int) -> List[Sequence]:
    return [jobs[i:i + size] for i in range(0, len(jobs), size)]


def _bar(total: int, desc: str, progress: bool):
    if not progress:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    # disable=None: no bar where stderr is not a terminal (a log file, CI)
    return tqdm(total=total, desc=desc, unit="run", file=sys.stderr, delay=PROGRESS_DELAY,
                smoothing=0.1, dynamic_ncols=True, disable=None)


def run_jobs(fn: Callable, jobs: Sequence, workers: int = 2, executor: str = "local",
             scheduler: Optional[str] = None, chunksize: int = 4, progress: bool = True,
             desc: str = "sweep", model: str = "auto") -> list:
    """``[fn(j) for j in jobs]``, computed on ``executor`` with the model's step in
    ``model`` (MODELS; module docstring)."""
    _check_model(model)  # a bad name fails here, not in a worker (numba not imported here)
    if executor not in EXECUTORS:
        raise ValueError(f"executor: one of {', '.join(EXECUTORS)}; got {executor!r}")
    if scheduler and executor != "dask":
        raise ValueError("--scheduler needs --executor dask")
    jobs = list(jobs)
    chunks = _chunks(jobs, max(1, int(chunksize)))
    out: List[Optional[list]] = [None] * len(chunks)
    bar = _bar(len(jobs), desc, progress)
    try:
        if executor == "local" and workers <= 1:
            from pendubot_model.integrate import backend, using_backend
            with using_backend(backend()):  # _chunk sets it; the caller's goes back after
                for i, c in enumerate(chunks):
                    out[i] = _chunk(fn, c, model)
                    if bar is not None:
                        bar.update(len(c))
        elif executor == "local":
            with _single_threaded_blas(), ProcessPoolExecutor(max_workers=workers) as ex:
                futs = {ex.submit(_chunk, fn, c, model): i for i, c in enumerate(chunks)}
                for f in as_completed(futs):
                    out[futs[f]] = f.result()
                    if bar is not None:
                        bar.update(len(chunks[futs[f]]))
        else:
            _run_dask(fn, chunks, out, workers, scheduler, bar, model)
    finally:
        if bar is not None:
            bar.close()
    return [r for c in out for r in c]


def _run_dask(fn, chunks, out, workers: int, scheduler: Optional[str], bar,
              model: str = "auto") -> None:
    try:
        from dask.distributed import Client, LocalCluster, as_completed as dask_completed
    except ImportError as exc:  # pragma: no cover - dask is in requirements.txt
        raise RuntimeError(f"--executor dask needs dask.distributed ({exc})") from exc
    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        cluster = LocalCluster(n_workers=max(1, int(workers)), threads_per_worker=1,
                               processes=True, dashboard_address=None)
        client = Client(cluster)
    try:
        # pure=False: every chunk is its own task even where two chunks' jobs are equal
        futs = [client.submit(_chunk, fn, c, model, pure=False) for c in chunks]
        index = {f.key: i for i, f in enumerate(futs)}
        for f in dask_completed(futs):
            i = index[f.key]
            out[i] = f.result()
            if bar is not None:
                bar.update(len(chunks[i]))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
