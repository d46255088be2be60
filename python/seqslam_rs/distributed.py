"""SeqSLAM on a Dask cluster: the blocked pipeline's tasks spread over worker processes,
with the same matches as :func:`seqslam_rs.match`, bit for bit.

The reference templates are made once on the client and scattered to the workers (one
copy per worker, or one reference shard per worker when ``shards`` > 1). Each task is a
block of queries with the halo rows its sequences need, searched over one shard; workers
make the query templates themselves from frames they are sent, compute from a dask array,
or read from image files, a video or a ROS bag's image topic, so a long query never sits
whole in the client.
Partial results merge exactly (``docs/algorithm.md``, section 6). Needs the extra
``seqslam_rs[distributed]`` (``dask[distributed]``).
"""

from __future__ import annotations

import contextlib
import inspect
import math
import multiprocessing
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import _core
from .camera import Preprocess
from .matching import _check_topic, _params, by_traverse_shift, lower_of, make_templates, progress_bar
from .memory import resolve_budget
from .params import Params, warn_slow_candidates
from .result import MatchResult

__all__ = ["match"]

#: Tasks per worker the default block size aims at (load balance against halo overhead).
TASKS_PER_WORKER = 4
#: Retries of a task whose worker died (tasks are pure: a retry gives the same bits).
RETRIES = 3


def _import_distributed() -> Any:
    try:
        import distributed
    except ImportError as e:  # pragma: no cover - the test extra installs it
        raise ImportError(
            "seqslam_rs.distributed needs Dask's scheduler: pip install 'seqslam_rs[distributed]'"
        ) from e
    return distributed


#: What to do about a script that starts a local cluster outside a ``__main__`` guard.
GUARD_ADVICE = ('put the call under `if __name__ == "__main__":` (a local cluster\'s '
                "workers are spawned processes, and each re-imports the script that started it)")


def _check_not_rerun_by_a_worker() -> None:
    """RuntimeError when called from the top level of a script that a spawned child process
    is re-importing: multiprocessing names the re-imported script ``__mp_main__``, so such
    a call would start a cluster inside every worker of the one being started."""
    if multiprocessing.current_process().name == "MainProcess":
        return
    frame = inspect.currentframe()
    while frame is not None:
        if frame.f_code.co_name == "<module>" and frame.f_globals.get("__name__") == "__mp_main__":
            raise RuntimeError(f"distributed.match: called while a spawned worker re-imports the "
                               f"script {frame.f_code.co_filename}; {GUARD_ADVICE}")
        frame = frame.f_back


@contextlib.contextmanager
def _client(client: Any, workers: int | None, timeout: float) -> Iterator[Any]:
    """The client to use: the one given, one connected to an address, or a local cluster
    of ``workers`` single-threaded processes (closed afterwards)."""
    distributed = _import_distributed()
    if isinstance(client, distributed.Client):
        yield client
        return
    if client is None:
        n = workers if workers is not None else (os.cpu_count() or 1)
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"workers: expected an integer >= 1, got {workers!r}")
        try:
            cluster = distributed.LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0"
            )
        except RuntimeError as e:
            # The workers' own errors stay in their stderr; the usual cause of a start that
            # fails is a script without the guard (each worker then fails the check above).
            raise RuntimeError(f"workers: the local cluster's worker processes failed to start "
                               f"({e}); in a script, {GUARD_ADVICE}") from e
        with cluster, distributed.Client(cluster) as c:
            yield c
        return
    if not isinstance(client, str):
        raise TypeError(
            f"client: expected a distributed.Client, a scheduler address or None, got {type(client).__name__}"
        )
    c = _connect(distributed, client, timeout)
    try:
        yield c
    finally:
        c.close()


def _connect(distributed: Any, address: str, timeout: float) -> Any:
    """A client of the scheduler at ``address``, or ConnectionError naming it within about
    ``timeout`` seconds, whatever answers there (nothing, a service that is not Dask)."""
    if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not (
            math.isfinite(timeout) and timeout > 0):
        raise ValueError(f"timeout: expected a finite number of seconds > 0, got {timeout!r}")
    import threading

    got: list[Any] = []

    def connect() -> None:
        try:
            got.append(distributed.Client(address, timeout=timeout))
        except BaseException as e:  # noqa: BLE001 - every failure becomes a ConnectionError
            got.append(e)

    # The handshake itself has no bound (a silent service held it past 100 s): it runs in
    # a thread that the caller stops waiting for at the deadline.
    t = threading.Thread(target=connect, daemon=True, name="seqslam-rs-connect")
    t.start()
    t.join(timeout + 1.0)
    if not got:
        raise ConnectionError(f"scheduler: {address} did not answer as a Dask scheduler within "
                              f"{timeout:g} s")
    if isinstance(got[0], BaseException):
        e = got[0]
        raise ConnectionError(
            f"scheduler: cannot connect to {address} within {timeout:g} s ({type(e).__name__}: {e!s:.200})"
        ) from None
    return got[0]


@dataclass(frozen=True)
class _Frames:
    """Query frames ``[M, H, W]`` held by the client, sent block by block."""

    frames: np.ndarray

    def __len__(self) -> int:
        return int(self.frames.shape[0])


@dataclass(frozen=True)
class _DaskFrames:
    """Query frames as a dask array, computed block by block on the workers."""

    frames: Any

    def __len__(self) -> int:
        return int(self.frames.shape[0])


@dataclass(frozen=True)
class _Files:
    """Query frames that workers read themselves from image files."""

    paths: tuple[str, ...]
    preprocess: Preprocess

    def __len__(self) -> int:
        return len(self.paths)


@dataclass(frozen=True, eq=False)
class _Video:
    """Query frames ``start .. start + len(times) - 1`` that workers decode themselves from
    a video: ``times`` float64 are their timestamps (ms, :func:`seqslam_rs.io.video.frame_times`),
    ``seek`` whether those name one frame each, so that a worker may seek to ``start``."""

    path: str
    start: int
    times: np.ndarray
    seek: bool
    preprocess: Preprocess

    def __len__(self) -> int:
        return len(self.times)

    def window(self, w0: int, w1: int) -> _Video:
        """The frames ``w0 .. w1 - 1`` of this range (what one task is sent)."""
        return _Video(self.path, self.start + w0, self.times[w0:w1], self.seek, self.preprocess)


@dataclass(frozen=True, eq=False)
class _Bag:
    """Query frames: the messages ``start .. start + len(times) - 1`` of a ROS bag's image
    topic that workers decode themselves, identified by their receive times (int64 ns) and
    CRC-32s (:func:`seqslam_rs.io.rosbag.message_index`)."""

    path: str
    topic: str
    start: int
    times: np.ndarray
    crcs: np.ndarray
    preprocess: Preprocess

    def __len__(self) -> int:
        return len(self.times)

    def window(self, w0: int, w1: int) -> _Bag:
        """The messages ``w0 .. w1 - 1`` of this range (what one task is sent)."""
        return _Bag(self.path, self.topic, self.start + w0, self.times[w0:w1], self.crcs[w0:w1],
                    self.preprocess)


def _query_source(query: Any, preprocess: Preprocess,
                  topic: str | None = None) -> _Frames | _DaskFrames | _Files | _Video | _Bag:
    from .io import VIDEO_EXTENSIONS, Traverse, is_bag, list_images
    from .io.rosbag import message_index
    from .io.video import frame_times

    if isinstance(query, Traverse):
        return _Frames(query.frames)
    if is_bag(query):
        p = os.path.expanduser(os.fspath(query))
        times, crcs = message_index(p, topic)  # without a topic: the error lists the image topics
        return _Bag(p, str(topic), 0, times, crcs, preprocess)
    if isinstance(query, (str, os.PathLike, list, tuple)):
        p = os.fspath(query) if isinstance(query, (str, os.PathLike)) else None
        if p is not None and os.path.isfile(p) and os.path.splitext(p)[1].lower() in VIDEO_EXTENSIONS:
            try:
                times = frame_times(p)
            except ValueError as e:
                raise ValueError(f"query: {e}") from None
            return _Video(p, 0, times, bool(np.all(np.diff(times) > 0)), preprocess)
        paths, _, _ = list_images(query)
        return _Files(tuple(paths), preprocess)
    if type(query).__module__.startswith("dask"):
        if query.ndim != 3 or query.dtype != np.uint8:
            raise TypeError(
                f"query: expected a 3-D uint8 dask array [M, H, W], got {query.ndim}-D {query.dtype}"
            )
        return _DaskFrames(query)
    a = np.asarray(query)
    if a.ndim != 3 or a.dtype != np.uint8:
        raise TypeError(
            f"query: expected a 3-D uint8 numpy array [M, H, W] of grey frames, got {a.ndim}-D {a.dtype}"
        )
    return _Frames(a)


def _reference_frames(reference: Any, p: Params, progress: bool, topic: str | None) -> np.ndarray:
    from .matching import _frames

    if type(reference).__module__.startswith("dask"):
        reference = reference.compute()
    r = np.asarray(_frames(reference, "reference", p, progress, topic))
    if r.ndim != 3 or r.dtype != np.uint8:
        raise TypeError(
            f"reference: expected a 3-D uint8 array [N, H, W] of grey frames, got {r.ndim}-D {r.dtype}"
        )
    if 0 in r.shape:
        raise ValueError(f"reference: expected a non-empty [N, H, W] array, got shape {list(r.shape)}")
    return r


def _load_files(src: _Files | _Video | _Bag, w0: int, w1: int, shape: tuple[int, int]) -> np.ndarray:
    """Worker: the preprocessed frames ``w0 .. w1`` of a file source (a video or bag source
    is sent as that window already, :meth:`_Video.window`), checked against the reference's
    frame ``shape`` (H, W)."""
    from .io import read_image
    from .io.rosbag import decode_messages
    from .io.video import decode_range

    if isinstance(src, _Video):
        frames = decode_range(src.path, src.preprocess, src.start, src.times, src.seek)
        items = [(f"{src.path} frame {src.start + k}", f) for k, f in enumerate(frames)]
    elif isinstance(src, _Bag):
        frames = decode_messages(src.path, src.topic, src.preprocess, src.start, src.times, src.crcs)
        items = [(f"{src.path} [{src.topic} message {src.start + k}]", f) for k, f in enumerate(frames)]
    else:
        items = []
        for path in src.paths[w0:w1]:
            try:
                items.append((path, src.preprocess(read_image(path))))
            except ValueError as e:
                raise ValueError(e if path in str(e) else f"query: {path}: {e}") from e
    for name, f in items:
        if f.shape != shape:
            raise ValueError(
                f"query: {name} gives a {f.shape[1]}x{f.shape[0]} frame, expected "
                f"{shape[1]}x{shape[0]} (W x H) like the reference"
            )
    return np.stack([f for _, f in items])


@dataclass(frozen=True)
class _InputError:
    """A task's deterministic failure (a bad file, bad input): returned, not raised, so that
    Dask does not retry it (retries are for workers that die); the client raises it."""

    error: BaseException

    def raise_it(self) -> None:
        raise self.error


def _task(*args: Any) -> Any:
    """:func:`_task_body` on a worker, with its input errors returned (see _InputError)."""
    try:
        return _task_body(*args)
    except (ValueError, TypeError, MemoryError, OSError) as e:
        return _InputError(e.with_traceback(None))


def _task_body(
    kind: str,
    ref: np.ndarray,
    r_offset: int,
    n_ref: int,
    query: Any,
    window: tuple[int, int],
    n_query: int,
    params: Params,
    job: tuple[int, int, int, int],
    shift: float | None,
    budget: int,
) -> Any:
    """One task on a worker: the query templates of ``window`` (``q_offset``, end), then
    the job's share of the global minimum (``kind="min"``) or its partials (``"run"``)."""
    w0, w1 = window
    if isinstance(query, (_Files, _Video, _Bag)):
        frames = _load_files(query, w0, w1, query.preprocess.shape)
    else:
        frames = query
    qt = make_templates(frames, params)
    if qt.shape[1] != ref.shape[1]:
        raise ValueError(
            f"query: expected templates of the reference's {ref.shape[1]} values, got {qt.shape[1]}"
        )
    q0, q1, a0, a1 = job
    core = params.compiled
    n_threads = params.n_threads or 1
    windows, task = (r_offset, n_ref, w0, n_query), (q0, q1, a0, a1, budget)
    if kind == "min":
        return _core.normalised_min_job(ref, qt, windows, core, task, params.simd, n_threads)
    return _core.run_job(ref, qt, windows, core, task, shift, params.simd, n_threads)


def _why_cancelled(c: Any) -> str:
    """Why the scheduler cancelled the run, when it can be told: every worker was lost (and
    with them the copies of the map they held)."""
    try:
        workers = c.scheduler_info(n_workers=-1)["workers"]
    except Exception:  # noqa: BLE001 - the scheduler may be gone too
        return ""
    return ": every worker was lost, and the copies of the map they held with them" if not workers else ""


def _shards(n_ref: int, shards: int | None) -> list[tuple[int, int]]:
    k = 1 if shards is None else shards
    if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= n_ref:
        raise ValueError(f"shards: expected an integer in 1..{n_ref} (the references), got {shards!r}")
    bounds = [round(i * n_ref / k) for i in range(k + 1)]
    return list(zip(bounds[:-1], bounds[1:]))


def match(
    reference: Any,
    query: Any,
    preset: str = "paper",
    *,
    params: Params | None = None,
    client: Any = None,
    workers: int | None = None,
    max_memory: int | str | None = None,
    block: int | None = None,
    shards: int | None = None,
    preprocess: Preprocess | None = None,
    progress: bool = False,
    timeout: float = 30.0,
    topic: str | None = None,
    **overrides: Any,
) -> MatchResult:
    """:func:`seqslam_rs.match` on a Dask cluster, with the same result bit for bit.

    With a local cluster (``client=None``), a script must make the call under
    ``if __name__ == "__main__":``: the workers are spawned processes that re-import the
    script, and without the guard each would run it again (the workers then fail to start,
    and a RuntimeError says to add the guard).

    Args:
        reference: uint8 frames ``[N, H, W]`` (numpy or dask), a ``Traverse``, or a folder /
            video / ROS bag path (loaded on the client: the map is made once).
        query: the same, or a folder / glob / video / ROS bag that the workers read block by
            block (a bag's messages are indexed once on the client, by receive time and
            CRC-32, and each task decodes only its own).
        preset, params, overrides: as in :func:`seqslam_rs.match`.
        client: a ``distributed.Client``, a scheduler address (``"tcp://host:8786"``), or
            ``None`` for a local cluster of ``workers`` single-threaded processes (default:
            one per core), closed afterwards.
        workers: size of that local cluster.
        max_memory: working-set budget of one task, bytes or e.g. ``"512MiB"`` (default as in
            :func:`seqslam_rs.match`, from the client's memory).
        block: queries per task (default: about four tasks per worker, at least 64 sequence
            lengths).
        shards: reference shards (default 1: every worker gets the whole map; more for maps
            bigger than a worker: shard ``k`` then lives on one worker). Must be 1 with
            ``params.candidates`` (the candidate search needs the whole map).
        preprocess: how workers turn image files into frames (default: the front end's
            size, :attr:`Params.load_size`, as :func:`seqslam_rs.match` loads files).
        progress: a progress bar over the tasks (and over the files of a reference path),
            and the dashboard link when there is one (default False, as in
            :func:`seqslam_rs.match`).
        timeout: seconds to wait for a scheduler given by address.
        topic: the image topic of the ROS bags among ``reference`` and ``query``, as in
            :func:`seqslam_rs.match`.

    Raises:
        ConnectionError: the scheduler cannot be reached, or the connection is lost mid-run
            (nothing partial is returned).
        RuntimeError: tasks kept failing because their workers died; the local cluster's
            workers failed to start (the message names the missing ``__main__`` guard), or
            the call comes from a spawned worker re-importing a script without the guard.
        ValueError / TypeError: as :func:`seqslam_rs.match`; a file a worker reads that gives
            frames of another size is named.
    """
    _check_not_rerun_by_a_worker()
    distributed = _import_distributed()
    p = _params(params, preset, overrides)
    _check_topic(topic, reference, query)
    ref_frames = _reference_frames(reference, p, progress, topic)
    p = p.at_frame_size(int(ref_frames.shape[1]), int(ref_frames.shape[2]))
    from .io import is_bag
    # One client runs the protocol once per shift, or per part (the lower score wins per query).
    pre, q_topic = preprocess or Preprocess(size=p.load_size), topic if is_bag(query) else None
    if p.shift_rule == "traverse" and p.max_shift > 0:
        with _client(client, workers, timeout) as c:
            return by_traverse_shift(lambda q: match(
                ref_frames, query, params=q, client=c, max_memory=max_memory, block=block,
                shards=shards, preprocess=pre, progress=progress, topic=q_topic), p)
    if p.features == "patch+hog":
        with _client(client, workers, timeout) as c:
            a, b = (match(ref_frames, query, params=part, client=c, max_memory=max_memory, block=block,
                          shards=shards, preprocess=pre, progress=progress, topic=q_topic)
                    for part, _ in p.parts())
        return lower_of(a, b, p)
    n_ref, h, w = (int(x) for x in ref_frames.shape)
    warn_slow_candidates(p, n_ref)
    src = _query_source(query, pre, topic)
    n_query = len(src)
    if isinstance(src, (_Files, _Video, _Bag)) and tuple(src.preprocess.shape) != (h, w):
        ph, pw = src.preprocess.shape
        raise ValueError(
            f"query: frames of {pw}x{ph} (the preprocess size) do not match the reference's {w}x{h}"
        )
    if isinstance(src, (_Frames, _DaskFrames)) and tuple(src.frames.shape[1:]) != (h, w):
        raise ValueError(
            f"query: expected frames of the reference's size {h}x{w} (H x W), "
            f"got {src.frames.shape[1]}x{src.frames.shape[2]}"
        )
    if n_query == 0:
        raise ValueError("query: expected at least one frame, got none")
    budget = resolve_budget(max_memory)
    if block is not None and (isinstance(block, bool) or not isinstance(block, int) or block < 1):
        raise ValueError(f"block: expected an integer >= 1 (queries per task), got {block!r}")
    core, n_threads = p.compiled, p.n_threads or 1
    parts = _shards(n_ref, shards)
    if p.candidates is not None and len(parts) > 1:
        raise ValueError(
            f"shards: expected 1 with candidates={p.candidates} (the candidate search shortlists "
            f"over the whole map), got {shards}"
        )
    # Validates the traverses, and the budget against each shard's own working set,
    # before anything is sent.
    layouts = [
        _core.job_layout(core, n_ref, n_query, (0, n_query, a0, a1, budget), n_threads) for a0, a1 in parts
    ]
    halo = layouts[0]["before"] + layouts[0]["after"] + 2 * layouts[0]["across"]
    ref_t = make_templates(ref_frames, p)
    with _client(client, workers, timeout) as c:
        if progress and getattr(c, "dashboard_link", None):
            print(f"Dask dashboard: {c.dashboard_link}", file=sys.stderr)
        if block is None:
            n_workers = max(1, len(c.scheduler_info(n_workers=-1)["workers"]))
            block = max(64 * (halo + 1), math.ceil(n_query / (TASKS_PER_WORKER * n_workers)))
        blocks = [(b, min(b + block, n_query)) for b in range(0, n_query, block)]
        futures: list[Any] = []
        try:
            return _run(
                distributed, c, p, ref_t, src, n_ref, n_query, parts, layouts, blocks, budget,
                progress, futures,
            )  # fmt: skip
        except distributed.client.FutureCancelledError as e:
            raise ConnectionError(f"scheduler: the run was cancelled{_why_cancelled(c)} ({e}); "
                                  "no result was produced") from e
        except distributed.KilledWorker as e:
            raise RuntimeError(
                f"distributed: a task failed {RETRIES + 1} times because its worker died ({e}); "
                "no result was produced"
            ) from e
        except Exception as e:
            # Whatever surfaces first when the scheduler goes away (a closed comm, a
            # timeout, a vanished worker's key) is a lost connection; a task's own error
            # (a file a worker cannot read, say) is raised as it is.
            if isinstance(e, (distributed.comm.CommClosedError, TimeoutError)) or c.status != "running":
                raise ConnectionError(
                    f"scheduler: lost the connection during the run ({type(e).__name__}: {e}); "
                    "no result was produced"
                ) from e
            raise
        finally:
            # Nothing of this run stays on a cluster that outlives it.
            if c.status == "running" and futures:
                with contextlib.suppress(Exception):
                    c.cancel(futures)


def _run(
    distributed: Any,
    c: Any,
    p: Params,
    ref_t: np.ndarray,
    src: _Frames | _DaskFrames | _Files | _Video | _Bag,
    n_ref: int,
    n_query: int,
    parts: list[tuple[int, int]],
    layouts: list[dict[str, int]],
    blocks: list[tuple[int, int]],
    budget: int,
    progress: bool,
    futures: list[Any],
) -> MatchResult:
    """Scatters the map, submits and gathers the tasks (recorded in ``futures``), merges."""
    # The whole map goes to every worker; shards live on two workers each, so that a
    # worker lost mid-run loses no data (tasks are retried, their inputs must survive).
    single = len(parts) == 1
    refs = [
        c.scatter(ref_t[lay["c0"] : lay["c1"]], broadcast=single, hash=False) for lay in layouts
    ]
    futures.extend(refs)
    if not single:
        c.replicate(refs, n=2)
    # The rows a task fills: its sequences' halo and the windows of q_window beyond it.
    before = layouts[0]["before"] + layouts[0]["across"]
    after = layouts[0]["after"] + layouts[0]["across"]

    def window(q0: int, q1: int, halo: bool) -> tuple[tuple[int, int], Any]:
        w0, w1 = (max(0, q0 - before), min(n_query, q1 + after)) if halo else (q0, q1)
        if isinstance(src, _Frames):
            # Sent with the task, not scattered: a retry after a lost worker still has it.
            return (w0, w1), src.frames[w0:w1]
        if isinstance(src, _DaskFrames):
            f = c.compute(src.frames[w0:w1])
            futures.append(f)
            return (w0, w1), f
        if isinstance(src, (_Video, _Bag)):
            return (w0, w1), src.window(w0, w1)  # the task decodes only its own frames
        return (w0, w1), src

    def submit(kind: str, shift: float | None) -> dict[Any, Any]:
        submitted = {}
        for bi, (q0, q1) in enumerate(blocks):
            win, qin = window(q0, q1, halo=kind == "run")
            for si, ((a0, a1), lay, ref) in enumerate(zip(parts, layouts, refs)):
                f = c.submit(
                    _task, kind, ref, lay["c0"], n_ref, qin, win, n_query, p,
                    (q0, q1, a0, a1), shift, budget, pure=False, retries=RETRIES,
                )  # fmt: skip
                submitted[f] = (bi, si)
        futures.extend(submitted)
        return submitted

    passes = 2 if p.enhance == "openseqslam" else 1
    total = passes * len(blocks) * len(parts)
    with progress_bar(progress, "matching on Dask", unit="task") as tick:
        done = 0

        def gather(submitted: dict[Any, Any]) -> dict[tuple[int, int], Any]:
            nonlocal done
            out = {}
            for f in distributed.as_completed(list(submitted)):
                value = f.result()
                if isinstance(value, _InputError):
                    value.raise_it()
                out[submitted[f]] = value
                done += 1
                if tick:
                    tick(done, total)
            return out

        shift = None
        if passes == 2:
            mins = gather(submit("min", None)).values()
            m = min((float(v) for v in mins), default=math.inf)
            shift = m if math.isfinite(m) else None
        res = gather(submit("run", shift))
    core = p.compiled
    merged = [
        _core.merge_jobs([(a0, a1, res[(bi, si)]) for si, (a0, a1) in enumerate(parts)], core)
        for bi in range(len(blocks))
    ]
    d = {k: np.concatenate([m[k] for m in merged]) for k in merged[0]}
    return MatchResult.from_core(d, p, n_ref)
