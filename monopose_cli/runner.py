"""The per-frame runner every per-frame stage uses: resume, cache, parallelise.

:func:`run_per_frame` fills the datasets of an artifact frame by frame:

- results go into a partial file next to ``out`` (``.NAME.partial.h5``) that holds the
  datasets (T, *shape), a ``done`` bool (T,) mask and the artifact's stamp
  (FORMATS.md attributes); after each chunk of frames the parent writes the chunk and
  marks it done (flushed), so a killed run loses at most the chunks in flight;
- a rerun with the same ``config_hash`` and ``inputs_hash`` skips the done frames; a
  different config or inputs starts over (and says so on stderr); ``force`` recomputes;
- when every frame is done the partial file is renamed (os.replace) to ``out``: a final
  artifact always has ``done`` all True, and an ``out`` with matching hashes is reused;
- chunks run in joblib workers that return arrays; only the parent writes. Compute
  functions must take any randomness from :func:`frame_rng` (``SeedSequence(seed)
  .spawn`` per frame), so 1 and 2 jobs give identical results.

Where the chunks run is the *backend*: joblib's default ``loky`` (worker processes on
this machine, ``jobs`` of them), or ``dask`` (the workers of a dask.distributed
cluster, through joblib's dask backend). :func:`use_backend` sets it for a block of
code (the commands' ``--backend`` and ``--scheduler`` options); results are the same
on either, since every frame's randomness comes from :func:`frame_rng`.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import h5py
import numpy as np

from stages.errors import InputError

from .artifacts import stamp


#: The backends :func:`use_backend` knows.
BACKENDS = ("loky", "dask")
#: How long to try to reach a dask scheduler before giving up.
CONNECT_TIMEOUT = "5s"
#: The connected ``distributed.Client`` while :func:`use_backend` runs dask (else None).
_DASK: dict = {"client": None}


def check_backend(name: str, scheduler: str | None) -> None:
    """Check the ``--backend`` / ``--scheduler`` pair (one-line errors naming the option)."""
    if name not in BACKENDS:
        raise InputError(f"--backend: unknown backend '{name}' (expected loky or dask)")
    if name == "dask" and not scheduler:
        raise InputError("--scheduler: give the address of the dask scheduler "
                         "(e.g. tcp://HOST:8786) with --backend dask")
    if name != "dask" and scheduler:
        raise InputError("--scheduler: only used with --backend dask")


@contextlib.contextmanager
def use_backend(name: str = "loky", scheduler: str | None = None):
    """Run the per-frame work of the enclosed code on ``name``'s workers.

    ``"loky"`` (the default) changes nothing: joblib's worker processes on this machine.
    ``"dask"`` connects a ``distributed.Client`` to ``scheduler`` (e.g.
    ``tcp://HOST:8786``, failing after :data:`CONNECT_TIMEOUT`), and :func:`map_tasks`
    (so :func:`run_per_frame` too) sends its tasks to the cluster for the block;
    ``jobs`` is then the cluster's business.
    The workers must be able to import monopose (``pip install -e .`` on each).

    Yields the client (None for loky). Raises :class:`InputError` naming ``--backend``
    or ``--scheduler`` for an unknown backend, a missing or unreachable scheduler.
    """
    check_backend(name, scheduler)
    if name == "loky":
        yield None
        return
    try:
        from distributed import Client
    except ImportError:
        raise InputError("--backend dask: dask.distributed is not installed (pip install "
                         "'monopose[distributed]')") from None
    try:
        client = Client(scheduler, timeout=CONNECT_TIMEOUT, set_as_default=False)
    except Exception as exc:  # OSError (timeout, refused), ValueError (bad address), ...
        why = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise InputError(f"--scheduler: cannot reach the dask scheduler at {scheduler} "
                         f"({why})") from None
    previous = _DASK["client"]
    try:
        _DASK["client"] = client
        yield client
    finally:
        _DASK["client"] = previous
        client.close()


def config_hash(config: dict) -> str:
    """The hash :func:`monopose_cli.artifacts.stamp` writes for ``config``."""
    return hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()[:16]


def frame_rng(seed: int, frame: int) -> np.random.Generator:
    """The random stream of one frame: child ``frame`` of ``SeedSequence(seed).spawn``.

    ``SeedSequence(seed).spawn(n)[i]`` is ``SeedSequence(seed, spawn_key=(i,))``, so this
    does not depend on how many frames there are or which worker runs the frame.
    """
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(frame),)))


def partial_path(out: Path) -> Path:
    """``.NAME.partial.h5`` next to ``out`` (``NAME`` is out's stem)."""
    return out.with_name(f".{out.stem}.partial.h5")


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _matches(path: Path, stage: str, chash: str, inputs_hash: str) -> bool | None:
    """Whether the file at ``path`` is of this stage, config and inputs (None: unreadable)."""
    try:
        with h5py.File(path, "r") as f:
            return (f.attrs.get("stage") == stage and f.attrs.get("config_hash") == chash
                    and f.attrs.get("inputs_hash") == inputs_hash and "done" in f)
    except OSError:
        return None


def up_to_date(path: Path, stage: str, config: dict, inputs_hash: str,
               n_frames: int | None = None) -> bool:
    """Whether ``path`` is a complete artifact of this stage, config and inputs (every
    frame done), so a whole-artifact stage can reuse it."""
    if not Path(path).is_file():
        return False
    try:
        with h5py.File(path, "r") as f:
            done = f["done"][()]
            return (f.attrs.get("stage") == stage and f.attrs.get("inputs_hash") == inputs_hash
                    and f.attrs.get("config_hash") == config_hash(config)
                    and (n_frames is None or len(done) == n_frames) and bool(done.all()))
    except (OSError, KeyError):
        return False


def _complete(path: Path, n_frames: int, datasets: dict) -> bool:
    with h5py.File(path, "r") as f:
        done = f["done"][()]
        return len(done) == n_frames and bool(done.all()) and all(
            k in f and f[k].shape == (n_frames, *shape) for k, (shape, _) in datasets.items())


def _create_partial(path: Path, stage: str, config: dict, inputs_hash: str, n_frames: int,
                    datasets: dict, attrs: dict | None = None,
                    compressed: tuple = ()) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        stamp(f, stage, config, inputs_hash)
        for name, (shape, dtype) in datasets.items():
            f.create_dataset(name, shape=(n_frames, *shape), dtype=np.dtype(dtype),
                             chunks=(1, *shape) if n_frames else None,
                             compression="gzip" if name in compressed and n_frames else None)
            f[name].attrs.update((attrs or {}).get(name, {}))
        f.create_dataset("done", data=np.zeros(n_frames, bool))


def run_per_frame(out: Path, stage: str, config: dict, inputs_hash: str, n_frames: int,
                  compute: Callable[[list[int]], dict[str, np.ndarray]],
                  datasets: dict[str, tuple[tuple, np.dtype]], jobs: int = -1,
                  chunk: int = 8, progress: bool = True, force: bool = False,
                  attrs: dict | None = None, compressed: tuple = ()) -> Path:
    """Compute the per-frame datasets of an artifact, resumably and in parallel.

    Parameters
    ----------
    out : Path
        The artifact to write, e.g. ``RUN/proposals.h5``.
    stage : str
        Its ``stage`` attribute.
    config : dict
        The resolved stage config (JSON-able); its hash decides reuse.
    inputs_hash : str
        Hash of the inputs; decides reuse.
    n_frames : int
    compute : callable
        ``compute(frames: list[int]) -> {name: ndarray of shape (len(frames), *shape)}``
        for every name of ``datasets``. Runs in worker processes (must be picklable by
        cloudpickle; read big inputs inside rather than closing over them).
    datasets : dict of name -> (shape, dtype)
        Per-frame shape (without the leading T) and dtype of each dataset.
    jobs : int
        joblib ``n_jobs`` (-1: all cores, 1: in this process).
    chunk : int
        Frames per task.
    progress : bool
        A tqdm progress bar on stderr.
    force : bool
        Recompute everything.
    attrs : dict of name -> dict, optional
        Attributes of the datasets (e.g. marker names and units).
    compressed : tuple of names
        Datasets stored gzip-compressed (per frame, as every dataset is chunked).

    Returns
    -------
    Path
        ``out``.
    """
    out = Path(out)
    if chunk < 1:
        raise InputError(f"chunk: must be at least 1, got {chunk}")
    chash = config_hash(config)
    if out.exists() and not force:
        if _matches(out, stage, chash, inputs_hash) and _complete(out, n_frames, datasets):
            return out
        _say(f"{out}: made with another config or inputs; recomputing")
    part = partial_path(out)
    fresh = True
    if part.exists() and not force:
        ok = _matches(part, stage, chash, inputs_hash)
        if ok:
            with h5py.File(part, "r") as f:
                fresh = not (len(f["done"]) == n_frames and all(
                    k in f and f[k].shape == (n_frames, *s) for k, (s, _) in datasets.items()))
        if fresh:
            why = "unreadable (killed while writing?)" if ok is None else \
                "of another config or inputs"
            _say(f"{part}: partial results {why}; starting over")
    if fresh:
        _create_partial(part, stage, config, inputs_hash, n_frames, datasets, attrs,
                        compressed)
    with h5py.File(part, "r+") as f:
        todo = np.flatnonzero(~f["done"][()])
        if len(todo) < n_frames and len(todo):
            _say(f"{out}: resuming, {n_frames - len(todo)} of {n_frames} frames already done")
        chunks = chunks_of(todo, chunk)
        _run_chunks(f, chunks, compute, datasets, jobs, progress, stage)
    os.replace(part, out)
    return out


def check_jobs(jobs: int) -> None:
    """``--jobs`` is -1 (all cores) or a positive number of workers."""
    if jobs == 0 or jobs < -1:
        raise InputError(f"--jobs: must be -1 or a positive number, got {jobs}")


def chunks_of(frames, size: int) -> list[list[int]]:
    """``frames`` (a sequence of frame indices) cut into lists of at most ``size``."""
    frames = [int(t) for t in frames]
    return [frames[i:i + size] for i in range(0, len(frames), size)]


def task_groups(n: int, jobs: int) -> list[list[int]]:
    """Items 0 .. n-1 in as many contiguous, near-equal groups as :func:`map_tasks` has
    local workers for ``jobs`` (one item a group on a dask cluster, which ships the
    callable to its workers once anyway). For tasks whose callable is large (a whole
    video's features): joblib pickles the callable with every task, so one task per
    worker sends it once per worker instead of once per item."""
    from joblib import effective_n_jobs
    if _DASK["client"] is not None or n == 0:
        return [[k] for k in range(n)]
    workers = min(max(effective_n_jobs(jobs), 1), n)
    return [g.tolist() for g in np.array_split(np.arange(n), workers)]


@dataclass(frozen=True)
class OneBlasThread:
    """``fn`` run with one BLAS (and OpenMP) thread, in a process not started with one.

    A multithreaded BLAS sums in another order than a single thread does, so the
    numbers would depend on where a task ran: this process's BLAS uses every core,
    joblib's workers cores // jobs threads unless told otherwise. With ``--jobs 1`` the
    tracker's poses differed from ``--jobs 2``'s by 4e-12 (the turn_left0 render); with
    one thread everywhere they are the same, bit for bit, for any ``--jobs``.
    :func:`map_tasks` starts its joblib workers with one thread (``inner_max_num_threads``)
    and wraps the tasks it runs here or on a dask cluster in this (~2.5 ms a call:
    threadpoolctl looks the libraries up each time).
    """

    fn: Callable

    def __call__(self, *args):
        from threadpoolctl import threadpool_limits
        with threadpool_limits(limits=1):
            return self.fn(*args)


def map_tasks(fn, tasks: list[tuple], jobs: int, progress: bool, desc: str,
              sizes: list[int] | None = None):
    """``fn(*args)`` for every ``args`` of ``tasks``, yielded in order as they finish.

    In this process when ``jobs`` is 1 or there is one task, else in joblib's worker
    processes, or on the dask cluster of :func:`use_backend` (``fn``, which holds the
    stage's inputs, is then scattered to the workers once); wherever it runs, with one
    BLAS thread (:class:`OneBlasThread`). A tqdm bar on stderr advances by each task's
    size (frames).
    """
    from joblib import Parallel, delayed, parallel_config
    from tqdm import tqdm
    sizes = [1] * len(tasks) if sizes is None else sizes
    with tqdm(total=sum(sizes), desc=desc, unit="frame", file=sys.stderr,
              disable=not progress, leave=False) as bar:
        if not tasks:
            return
        if _DASK["client"] is not None:          # the cluster's workers are not ours
            results = _dask_results(OneBlasThread(fn), tasks)
        elif jobs == 1 or len(tasks) == 1:
            here = OneBlasThread(fn)
            results = (here(*args) for args in tasks)
        else:                                    # workers started with one BLAS thread
            with parallel_config(backend="loky", inner_max_num_threads=1):
                results = Parallel(n_jobs=jobs, return_as="generator")(
                    delayed(fn)(*args) for args in tasks)
        for size, res in zip(sizes, results):
            yield res
            bar.update(size)


def _run_chunks(f: h5py.File, chunks: list[list[int]], compute, datasets: dict, jobs: int,
                progress: bool, stage: str) -> None:
    """Run ``compute`` over chunks in joblib workers; write each result as it arrives."""
    results = map_tasks(compute, [(c,) for c in chunks], jobs, progress, stage,
                        [len(c) for c in chunks])
    for frames, res in zip(chunks, results):
        _write_chunk(f, frames, res, datasets)


def _run_chunk(fn, *args):
    return fn(*args)


def _dask_results(fn, tasks: list[tuple]):
    """The tasks' results, in order, computed on the dask cluster. ``fn`` (which holds
    the stage's inputs) is scattered to the workers once rather than shipped with
    every task."""
    from joblib import Parallel, delayed, parallel_config
    with parallel_config(backend="dask", client=_DASK["client"], scatter=[fn]):
        parallel = Parallel(return_as="generator")
    return parallel(delayed(_run_chunk)(fn, *args) for args in tasks)


def _write_chunk(f: h5py.File, frames: list[int], res: dict, datasets: dict) -> None:
    idx = np.asarray(frames)
    for name, (shape, dtype) in datasets.items():
        arr = np.asarray(res[name], dtype=np.dtype(dtype))
        if arr.shape != (len(idx), *shape):
            raise ValueError(f"compute returned {name} of shape {arr.shape}, expected "
                             f"{(len(idx), *shape)}")
        # frames of a chunk are increasing: a slice when contiguous, else fancy indexing
        if np.all(np.diff(idx) == 1):
            f[name][idx[0]:idx[-1] + 1] = arr
        else:
            f[name][idx] = arr
    done = f["done"]
    if np.all(np.diff(idx) == 1):
        done[idx[0]:idx[-1] + 1] = True
    else:
        done[idx] = True
    f.flush()
