"""Running the frames of a shot: four schedulers of the same three stages.

* ``serial``: read, compute, write, frame after frame (the reference).
* ``pipeline`` (seed A.1, double buffering): a reader thread decodes frame
  n+1 and a writer thread encodes frame n-1 while this thread composites
  frame n.  The EXR libraries and the kernels release the GIL, so the three
  overlap.  Two input buffers and two output buffers swap roles (a
  semaphore each), so at most two frames' inputs and two frames' outputs
  are alive at once, whatever the shot's length, plus the static inputs.
* ``processes``: ``--parallel N`` worker processes on this machine, each
  running whole frames.
* ``dask``: ``--scheduler ADDRESS`` sends each frame as a task to a Dask
  distributed cluster whose workers share the filesystem.

Every scheduler gives each frame's :class:`~rgbaz.shot.task.Outcome` to one
callback in this process (in frame order for serial and pipeline, as they
finish otherwise).  A frame's failure never stops the others.  Outputs are
written atomically; processes and Dask workers write into a staging folder
of this run beside the output (removed at the end) and rename into place,
so a worker killed in the middle leaves nothing half-written under an
output name, and its frame is re-run elsewhere.
"""
from __future__ import annotations

import os
import queue
import shutil
import threading
import time
import uuid
from dataclasses import replace

from ..errors import RgbazError, UsageError, WorkError
from .commands import StaticCache, stages
from .task import DONE, FAILED, FrameTask, Messages, Outcome

SCHEDULERS = ("serial", "pipeline", "processes", "dask")
#: input and output buffers of the pipeline (A.1: two buffers swap roles)
BUFFERS = 2

_caches: dict = {}


def cache_for(shot_id) -> StaticCache:
    """The static-input cache of one shot in this process (a Dask worker may serve several shots)."""
    c = _caches.get(shot_id)
    if c is None:
        while len(_caches) >= 2:
            _caches.pop(next(iter(_caches))).clear()
        c = _caches[shot_id] = StaticCache()
    return c


def describe_error(e: BaseException) -> tuple[str, int]:
    """(one-line message, exit code) of a frame's failure, as the CLI would print it."""
    if isinstance(e, RgbazError):
        return str(e).replace("\n", " "), e.exit_code
    if isinstance(e, MemoryError):
        return "out of memory", 1
    if isinstance(e, OSError):
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        return f"{where}{e.strerror or e}", 1
    return f"internal error: {type(e).__name__}: {e}".replace("\n", " "), 1


def _outcome(task: FrameTask, msgs: Messages, timings: dict, error: BaseException | None) -> Outcome:
    o = Outcome(task.frame, task.index, task.total, DONE, task.all_inputs(), task.output,
                seconds=sum(timings.values()), warnings=list(msgs.warnings), logs=list(msgs.logs),
                stdout=list(msgs.stdout), timings=dict(timings))
    if error is not None:
        o.status = FAILED
        o.error, o.exit_code = describe_error(error)
    return o


def _staged(task: FrameTask, staging: str | None) -> tuple[FrameTask, str | None]:
    """The task writing into this run's staging folder beside its output (renamed into place after)."""
    if not staging or task.output in (None, "-"):
        return task, None
    if task.options.get("write_options", {}).get("no_clobber") and os.path.exists(task.output):
        raise UsageError("exists and --no-clobber was given", task.output)
    folder = os.path.join(os.path.dirname(os.path.abspath(task.output)), staging)
    os.makedirs(folder, exist_ok=True)
    return replace(task, output=os.path.join(folder, os.path.basename(task.output))), task.output


def run_task(task: FrameTask, cache: StaticCache | None = None, staging: str | None = None) -> Outcome:
    """All three stages of one frame; a failure becomes the frame's outcome, never an exception."""
    read, compute, write = stages(task.command)
    cache = cache if cache is not None else cache_for(task.options.get("shot_id"))
    msgs = Messages()
    timings = {}
    try:
        t = time.perf_counter()
        payload = read(task, cache)
        timings["read"] = time.perf_counter() - t
        t = time.perf_counter()
        result = compute(task, payload, msgs)
        del payload
        timings["compute"] = time.perf_counter() - t
        t = time.perf_counter()
        staged, final = _staged(task, staging)
        write(staged, result, msgs)
        if final is not None:
            os.replace(staged.output, final)
        timings["write"] = time.perf_counter() - t
    except Exception as e:  # noqa: BLE001 - a frame's failure is reported with its frame
        return _outcome(task, msgs, timings, e)
    return _outcome(task, msgs, timings, None)


# --------------------------------------------------------------------------- in this process

def run_serial(items, on_outcome, cache: StaticCache):
    for item in items:
        on_outcome(item if isinstance(item, Outcome) else run_task(item, cache))


class _Failed:
    """A stage's error, carried to the writer thread in frame order.  Its traceback is dropped: it
    holds the failed stage's locals, i.e. a frame's buffers, which must be freed now."""

    def __init__(self, error):
        self.error = error.with_traceback(None)


def run_pipeline(items, on_outcome, cache: StaticCache, buffers: int = BUFFERS):
    """Double-buffered: read ahead on one thread, write behind on another (seed A.1)."""
    ready: queue.Queue = queue.Queue()
    finished: queue.Queue = queue.Queue()
    in_slots = threading.Semaphore(buffers)
    out_slots = threading.Semaphore(buffers - 1)  # + the one this thread is computing = ``buffers``
    stop = threading.Event()
    crash: list = []

    def reader():
        try:
            for item in items:
                if isinstance(item, Outcome):
                    ready.put((item, None, 0.0))
                    continue
                in_slots.acquire()
                if stop.is_set():
                    break
                t = time.perf_counter()
                try:
                    payload = stages(item.command)[0](item, cache)
                except Exception as e:  # noqa: BLE001 - becomes the frame's failure
                    payload = _Failed(e)
                ready.put((item, payload, time.perf_counter() - t))
                del payload
        except BaseException as e:  # pragma: no cover - a bug in the scheduler itself
            crash.append(e)
        finally:
            ready.put(None)

    def writer():
        try:
            while True:
                job = finished.get()
                if job is None:
                    return
                item, result, msgs, timings = job
                del job
                if isinstance(item, Outcome):
                    on_outcome(item)
                    continue
                error = result.error if isinstance(result, _Failed) else None
                if error is None:
                    t = time.perf_counter()
                    try:
                        stages(item.command)[2](item, result, msgs)
                    except Exception as e:  # noqa: BLE001
                        error = e
                    timings["write"] = time.perf_counter() - t
                del result
                out_slots.release()
                on_outcome(_outcome(item, msgs, timings, error))
        except BaseException as e:  # pragma: no cover
            crash.append(e)
            stop.set()

    threads = [threading.Thread(target=reader, name="rgbaz-read", daemon=True),
               threading.Thread(target=writer, name="rgbaz-write", daemon=True)]
    for th in threads:
        th.start()
    try:
        while True:
            job = ready.get()
            if job is None:
                break
            item, payload, t_read = job
            del job
            if isinstance(item, Outcome):
                finished.put((item, None, None, None))
                continue
            msgs = Messages()
            timings = {"read": t_read}
            if isinstance(payload, _Failed):
                result = payload
            else:
                t = time.perf_counter()
                try:
                    result = stages(item.command)[1](item, payload, msgs)
                except Exception as e:  # noqa: BLE001
                    result = _Failed(e)
                timings["compute"] = time.perf_counter() - t
            del payload
            in_slots.release()
            out_slots.acquire()
            finished.put((item, result, msgs, timings))
            del result
            if crash:
                break
    finally:
        stop.set()
        in_slots.release()  # a reader waiting for a buffer sees the stop
        finished.put(None)
        threads[1].join()
    if crash:  # pragma: no cover
        raise crash[0]


# --------------------------------------------------------------------------- worker processes

def _worker_init(threads: int):
    os.environ["NUMBA_NUM_THREADS"] = str(threads)
    from ..threads import configure_threads
    configure_threads(threads)


def _pool_task(task: FrameTask, staging: str) -> Outcome:
    return run_task(task, None, staging)


def run_processes(items, on_outcome, workers: int, threads: int, staging: str):
    """``--parallel N``: whole frames in N worker processes (started fresh, not forked: the parent's
    I/O thread pools do not survive a fork)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    per_worker = max(1, threads // workers)
    tasks = [i for i in items if isinstance(i, FrameTask)]
    for i in items:
        if isinstance(i, Outcome):
            on_outcome(i)
    if not tasks:
        return
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=ctx, initializer=_worker_init,
                             initargs=(per_worker,)) as pool:
        futures = {pool.submit(_pool_task, t, staging): t for t in tasks}
        for fut in as_completed(futures):
            task = futures[fut]
            try:
                on_outcome(fut.result())
            except BrokenProcessPool:
                on_outcome(_outcome(task, Messages(), {}, WorkError("a worker process died while running it")))
            except Exception as e:  # noqa: BLE001
                on_outcome(_outcome(task, Messages(), {}, e))


# --------------------------------------------------------------------------- Dask

def dask_task(task: FrameTask, staging: str) -> Outcome:
    """What a Dask worker runs for one frame (importable by name on the workers)."""
    return run_task(task, None, staging)


def run_dask(items, on_outcome, address, staging: str, timeout: float = 10.0):
    """``--scheduler ADDRESS``: each frame is a task on an existing Dask cluster.  ``address`` may
    also be a ``distributed.Client`` (tests, scripts)."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise UsageError("--scheduler needs Dask's distributed package: pip install 'rgbaz[dask]'") from None
    for i in items:
        if isinstance(i, Outcome):
            on_outcome(i)
    tasks = [i for i in items if isinstance(i, FrameTask)]
    if not tasks:
        return
    own = not isinstance(address, Client)
    try:
        client = Client(address, timeout=timeout) if own else address
    except (OSError, TimeoutError) as e:
        raise WorkError(f"cannot reach the Dask scheduler: {e}", str(address)) from None
    try:
        run = uuid.uuid4().hex[:8]
        futures = {client.submit(dask_task, t, staging, key=f"rgbaz-{t.command}-{t.frame}-{run}", pure=False): t
                   for t in tasks}
        for fut in as_completed(list(futures)):
            task = futures[fut]
            try:
                on_outcome(fut.result())
            except Exception as e:  # noqa: BLE001 - a worker lost too often, a task that could not run
                msg = f"{type(e).__name__}: {e}" if not isinstance(e, RgbazError) else str(e)
                on_outcome(_outcome(task, Messages(), {}, WorkError(f"on the Dask cluster: {msg}")))
    finally:
        if own:
            client.close()


# --------------------------------------------------------------------------- one entry point

def staging_name() -> str:
    return f".rgbaz-staging-{os.getpid()}-{uuid.uuid4().hex[:8]}"


def remove_staging(items, staging: str):
    """Remove this run's staging folders (and whatever a killed worker left half-written in them)."""
    folders = {os.path.join(os.path.dirname(os.path.abspath(i.output)), staging)
               for i in items if isinstance(i, FrameTask) and i.output not in (None, "-")}
    for f in folders:
        shutil.rmtree(f, ignore_errors=True)


def run_items(items, on_outcome, *, scheduler: str = "pipeline", workers: int = 1, threads: int = 0,
              address=None, cache: StaticCache | None = None):
    """Run the frames ``items`` (tasks and already-known outcomes) with one of :data:`SCHEDULERS`."""
    if scheduler not in SCHEDULERS:
        raise UsageError(f"unknown scheduler '{scheduler}'")
    cache = cache if cache is not None else StaticCache()
    if scheduler == "serial":
        return run_serial(items, on_outcome, cache)
    if scheduler == "pipeline":
        return run_pipeline(items, on_outcome, cache)
    staging = staging_name()
    try:
        if scheduler == "processes":
            from ..threads import configured_threads
            run_processes(items, on_outcome, workers, threads or configured_threads(), staging)
        else:
            run_dask(items, on_outcome, address, staging)
    finally:
        remove_staging(items, staging)
