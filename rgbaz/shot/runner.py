"""Running the frames of a shot: four schedulers of the same three stages.

* ``serial``: read, compute, write, frame after frame (the reference).
* ``pipeline`` (double buffering, docs/shots.md): a reader thread decodes frame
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
finish otherwise).  A frame's failure never stops the others.  Every
scheduler writes a frame through the same stage, i.e. the same atomic
writer (:mod:`rgbaz.io.atomic`: links written through, devices and FIFOs
streamed, ``--no-clobber`` by a hard link), in whatever process runs the
frame, so outputs and exit status do not depend on the scheduler.  A worker
killed in the middle leaves only its temporary file (removed by this run,
or by a later one once stale), and its frame is re-run.

A failure of the machinery itself (the reporter cannot write the JSON log,
a thread's bug, a signal) ends the run at once, from whichever thread it
happens on: queued frames are dropped, worker processes are terminated, and
the exception reaches the caller, which prints the summary.
"""
from __future__ import annotations

import os
import queue
import signal
import sys
import threading
import time
import uuid
from dataclasses import replace

from ..core.errors import RgbazError, UsageError, WorkError, describe
from .commands import StaticCache, prepare, stages
from .task import DONE, FAILED, FrameTask, Messages, Outcome

SCHEDULERS = ("serial", "pipeline", "processes", "dask")
#: input and output buffers of the pipeline (double buffering: two buffers swap roles)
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


def format_traceback(e: BaseException) -> str | None:
    """The traceback of ``e`` as text (what ``--debug`` prints for a failed frame), None without one."""
    if e.__traceback__ is None:
        return None
    import traceback

    return "".join(traceback.format_exception(type(e), e, e.__traceback__)).rstrip("\n")


def _outcome(task: FrameTask, msgs: Messages, timings: dict, error: BaseException | None,
             trace: str | None = None) -> Outcome:
    o = Outcome(task.frame, task.index, task.total, DONE, task.all_inputs(), task.output,
                seconds=sum(timings.values()), warnings=list(msgs.warnings), logs=list(msgs.logs),
                stdout=list(msgs.stdout), timings=dict(timings))
    if error is not None:
        o.status = FAILED
        o.error, o.exit_code = describe(error)  # what the CLI would print
        o.traceback = trace or format_traceback(error)
    return o


def run_task(task: FrameTask, cache: StaticCache | None = None) -> Outcome:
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
        write(task, result, msgs)
        timings["write"] = time.perf_counter() - t
    except Exception as e:  # noqa: BLE001 - a frame's failure is reported with its frame
        return _outcome(task, msgs, timings, e)
    return _outcome(task, msgs, timings, None)


# --------------------------------------------------------------------------- in this process

def run_serial(items, on_outcome, cache: StaticCache):
    for item in items:
        on_outcome(item if isinstance(item, Outcome) else run_task(item, cache))


class _Failed:
    """A stage's error, carried to the writer thread in frame order.  Its traceback is kept as text
    (``--debug`` prints it) and dropped: it holds the failed stage's locals, i.e. a frame's buffers,
    which must be freed now."""

    def __init__(self, error):
        self.trace = format_traceback(error)
        self.error = error.with_traceback(None)


def run_pipeline(items, on_outcome, cache: StaticCache, buffers: int = BUFFERS):
    """Double-buffered: read ahead on one thread, write behind on another (docs/shots.md)."""
    items = list(items)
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
                trace = result.trace if isinstance(result, _Failed) else None
                if error is None:
                    t = time.perf_counter()
                    try:
                        stages(item.command)[2](item, result, msgs)
                    except Exception as e:  # noqa: BLE001
                        error = e
                    timings["write"] = time.perf_counter() - t
                del result
                out_slots.release()
                on_outcome(_outcome(item, msgs, timings, error, trace))
        except BaseException as e:  # noqa: BLE001 - the reporter stopped the run, or a bug: end the run
            crash.append(e)
            stop.set()

    # what the threads would import (and whose thread pools they would set) on first use, imported
    # here first: a module that one thread is still importing is half-made for the others
    prepare({i.command for i in items if isinstance(i, FrameTask)})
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
            if not _acquire_unless(out_slots, crash):
                break  # the writer ended (a failed JSON log, a bug): it will release no buffer
            finished.put((item, result, msgs, timings))
            del result
            if crash:
                break
    finally:
        stop.set()
        in_slots.release()  # a reader waiting for a buffer sees the stop
        finished.put(None)
        threads[1].join()
    if crash:
        raise crash[0]


#: how often a thread waiting for the pipeline's buffers looks whether another thread ended it (seconds)
_POLL = 0.05


def _acquire_unless(slots: threading.Semaphore, crash: list) -> bool:
    """Take a buffer; False (without one) once another thread has failed and none will come back."""
    while not slots.acquire(timeout=_POLL):
        if crash:
            return False
    return True


# --------------------------------------------------------------------------- worker processes

#: a frame whose worker process dies this many times while running it fails (others are re-run)
MAX_STRIKES = 3
#: how long terminated workers get to end before they are killed (seconds)
_TERMINATE_SECONDS = 5.0
#: (pid, frame index) of each frame a worker starts, for telling which frame was in a worker that died
_started = None
_streams = None  # a worker's separate_streams() block, open for its life


def _worker_init(threads: int, parent: int, started):
    global _started, _streams
    _started = started
    # a worker is rgbaz's own process: its streams get descriptors of their own for its life, so that
    # capturing what a decode's libraries print stays sound beside the parent-watch thread (rgbaz.core.stdio)
    from ..core.stdio import separate_streams
    _streams = separate_streams()
    _streams.__enter__()
    _die_with_parent(parent)
    # SIGINT/SIGHUP from a terminal reach the whole process group: the parent decides, and terminates us
    for name in ("SIGINT", "SIGHUP"):
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_terminate)
    os.environ["NUMBA_NUM_THREADS"] = str(threads)
    from ..core.messages import print_warnings
    from ..core.threads import configure_threads
    configure_threads(threads)
    print_warnings()  # the library's callback-less warnings in the command's one-line format, as in the parent


def _on_terminate(signum, frame):
    """A worker told to stop (the parent's SIGTERM) removes its temporary files, then dies of the
    signal as before (the parent tells a terminated worker from a killed one by its exit status).
    The parent also removes the files of every worker it started once they are gone: this handler
    is the first line, for a worker that its parent can no longer clean up after."""
    from ..io.tempfiles import remove_live_temps

    remove_live_temps()
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    os.kill(os.getpid(), signal.SIGTERM)


def _die_with_parent(parent: int) -> None:
    """A worker whose parent is gone (SIGKILL) ends too: at once on Linux (the kernel's parent-death
    signal), within a second elsewhere (a thread watching the parent's PID)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            pr_set_pdeathsig = 1
            ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the signal was asked for
        os._exit(1)

    def watch():
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="rgbaz-parent-watch", daemon=True).start()


def remote_task(task: FrameTask) -> Outcome:
    """What a worker runs for one frame, a --parallel worker process or a Dask worker alike (importable
    by name on the workers); a --parallel worker first says which frame it took (a worker that dies
    names its frame)."""
    if _started is not None:
        _started.put((os.getpid(), task.index))
    return run_task(task, None)


def run_processes(items, on_outcome, workers: int, threads: int):
    """``--parallel N``: whole frames in N worker processes (started fresh, not forked: the parent's
    I/O thread pools do not survive a fork).  A worker that dies (killed, out of memory) takes only
    the frame it was running with it: the pool is started again for the frames not done, and a
    frame fails after its worker died :data:`MAX_STRIKES` times while running it."""
    import multiprocessing

    per_worker = max(1, threads // workers)
    tasks = [i for i in items if isinstance(i, FrameTask)]
    for i in items:
        if isinstance(i, Outcome):
            on_outcome(i)
    if not tasks:
        return
    ctx = multiprocessing.get_context("spawn")
    pending = {t.index: t for t in tasks}
    strikes: dict[int, int] = {}
    ended: set[int] = set()
    try:
        while pending:
            died = _pool_round(ctx, list(pending.values()), pending, on_outcome, min(workers, len(pending)),
                               per_worker, ended)
            for index in sorted(died):
                strikes[index] = strikes.get(index, 0) + 1
                if strikes[index] >= MAX_STRIKES:
                    task = pending.pop(index)
                    on_outcome(_outcome(task, Messages(), {}, WorkError(
                        f"a worker process died while running it, {MAX_STRIKES} times (out of memory?)")))
    finally:
        _clean_after(tasks, ended)


def _pool_round(ctx, tasks, pending: dict, on_outcome, workers: int, per_worker: int, ended: set) -> set:
    """Run ``tasks`` in a fresh pool; each outcome goes to ``on_outcome`` and leaves ``pending``.
    Returns the indexes of the frames that were running in a worker that died (empty: none died)."""
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    started = ctx.SimpleQueue()
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init,
                               initargs=(per_worker, os.getpid(), started))
    procs: dict = {}
    last: dict[int, int] = {}  # worker pid -> the frame it started last
    broken = False
    try:
        futures = {pool.submit(remote_task, t): t for t in tasks}
        procs.update(getattr(pool, "_processes", None) or {})
        for fut in as_completed(futures):
            _drain(started, last)
            task = futures[fut]
            try:
                o = fut.result()
            except BrokenProcessPool:
                broken = True
                continue
            except Exception as e:  # noqa: BLE001 - e.g. a task that could not be pickled
                o = _outcome(task, Messages(), {}, e)
            pending.pop(task.index, None)
            on_outcome(o)
    except BaseException:  # a signal, a stopped reporter: stop the workers now, not after the queue
        _stop_pool(pool, procs)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        _drain(started, last)
        started.close()
        # every worker this round started or that announced a frame: clean_stale skips the live ones
        ended.update(procs)
        ended.update(last)
    if not broken:
        return set()
    killed = {pid for pid, p in procs.items() if p.exitcode not in (None, 0, -signal.SIGTERM)}
    running = {i for i in last.values() if i in pending}
    died = {last[pid] for pid in killed if last.get(pid) in pending}
    # a worker that was terminated (SIGTERM) or died before starting a frame: everything in flight, else all
    return died or running or set(pending)


def _drain(started, last: dict) -> None:
    try:
        while not started.empty():
            pid, index = started.get()
            last[pid] = index
    except (OSError, EOFError, ValueError):  # a worker killed while writing to it
        pass


def _stop_pool(pool, procs: dict) -> None:
    """Drop the queued frames and end the workers (terminate, then kill the ones that linger)."""
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs.values():
        if p.exitcode is None:
            p.terminate()
    deadline = time.monotonic() + _TERMINATE_SECONDS
    for p in procs.values():
        p.join(max(0.05, deadline - time.monotonic()))
        if p.exitcode is None:
            p.kill()
            p.join(1.0)


def _clean_after(tasks, pids: set) -> None:
    """Remove the temporary files of this run's workers that ended without removing them (killed)."""
    if not pids:
        return
    from ..io.tempfiles import clean_stale

    folders = set()
    for t in tasks:
        for path in (t.output, *_paths_of(t.files)):
            if path and path != "-":
                folders.add(os.path.dirname(os.path.abspath(path)))
    for folder in folders:
        clean_stale(folder, pids=pids)


def _paths_of(files: dict):
    for v in files.values():
        if isinstance(v, (tuple, list)):
            yield from (str(x) for x in v)
        elif v is not None:
            yield str(v)


# --------------------------------------------------------------------------- Dask

#: the URL schemes of Dask's comms whose location is host:port
_HOST_PORT = ("tcp", "tls", "ws", "wss", "ucx")


def check_scheduler_address(address) -> None:
    """``--scheduler ADDRESS`` that cannot be an address is a usage error, before any work."""
    if not isinstance(address, str):
        return  # a distributed.Client
    text = address.strip()
    if not text:
        raise UsageError("--scheduler needs an address, e.g. tcp://host:8786 (got an empty one)")
    scheme, _, rest = text.rpartition("://")
    scheme = scheme or "tcp"
    if scheme == "inproc":
        return
    if scheme not in _HOST_PORT:
        raise UsageError(f"--scheduler {address}: unknown protocol '{scheme}' (tcp://host:port)")
    host, _, port = rest.rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise UsageError(f"--scheduler {address}: not HOST:PORT (e.g. tcp://host:8786)")


def _absolute(task: FrameTask, cwd: str) -> FrameTask:
    """The task with every path absolute: a Dask worker's working folder is not this process's."""
    def fix(spec):
        if not isinstance(spec, str):  # a matte's Attachment: its file
            return replace(spec, value=fix(spec.value)) if hasattr(spec, "value") else spec
        if spec in ("", "-") or spec.startswith("-:"):
            return spec
        return spec if os.path.isabs(spec) else os.path.join(cwd, spec)

    files = {k: (tuple(fix(x) for x in v) if isinstance(v, (tuple, list)) else fix(v))
             for k, v in task.files.items()}
    return replace(task, inputs=tuple(fix(s) for s in task.inputs), output=fix(task.output), files=files,
                   static=frozenset(fix(s) for s in task.static),
                   black={fix(k): fix(v) for k, v in task.black.items()})


def _connect_deadline(timeout: float) -> float:
    """Seconds to wait for a scheduler: ``timeout``, or Dask's own connect timeout when shorter."""
    try:
        import dask
        from dask.utils import parse_timedelta

        configured = parse_timedelta(dask.config.get("distributed.comm.timeouts.connect"), "s")
        return min(timeout, float(configured)) if configured else timeout
    except Exception:  # noqa: BLE001 - no setting: the default
        return timeout


def _probe(address: str, deadline: float) -> None:
    """Connect to ``address`` and complete Dask's handshake within ``deadline`` seconds, or fail with one
    line.  distributed waits for a handshake without a limit (a port that accepts and stays silent hangs
    it) and sizes its buffer by the first bytes it reads (an HTTP server's reply asks for exabytes)."""
    import asyncio

    from distributed.comm import connect

    async def go():
        comm = await asyncio.wait_for(connect(address, timeout=deadline), deadline)
        await comm.close()

    try:
        asyncio.run(go())
    except TimeoutError:
        raise WorkError(f"cannot reach the Dask scheduler: no answer within {deadline:g} s", address) from None
    except OSError as e:
        raise WorkError(f"cannot reach the Dask scheduler: {e.strerror or e}", address) from None
    except Exception as e:  # noqa: BLE001 - MemoryError, a bad frame: whatever answered is not Dask
        raise WorkError("cannot reach the Dask scheduler: something answers there, but not as a Dask "
                        f"scheduler ({type(e).__name__})", address) from None


def run_dask(items, on_outcome, address, timeout: float = 10.0):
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
    if own:
        check_scheduler_address(address)
        deadline = _connect_deadline(timeout)
        _probe(address, deadline)
        try:
            client = Client(address, timeout=deadline)
        except (OSError, TimeoutError) as e:
            raise WorkError(f"cannot reach the Dask scheduler: {e}", str(address)) from None
    else:
        client = address
    futures = {}
    pids = _worker_pids(client)  # a worker killed mid-frame leaves its temporary file: ours to remove at the end
    try:
        run = uuid.uuid4().hex[:8]
        cwd = os.getcwd()
        futures = {client.submit(remote_task, _absolute(t, cwd), key=f"rgbaz-{t.command}-{t.frame}-{run}",
                                 pure=False): t for t in tasks}
        for fut in as_completed(list(futures)):
            task = futures[fut]
            try:
                o = fut.result()
            except Exception as e:  # noqa: BLE001 - a worker lost too often, a task that could not run
                msg = f"{type(e).__name__}: {e}" if not isinstance(e, RgbazError) else str(e)
                o = _outcome(task, Messages(), {}, WorkError(f"on the Dask cluster: {msg}"))
            # the log and the messages name the files as they were given, not as the workers saw them
            o.inputs, o.output = task.all_inputs(), task.output
            on_outcome(o)
    except BaseException:
        client.cancel(list(futures))
        raise
    finally:
        # the files of workers of this host that died during the run (clean_stale checks host and PID)
        _clean_after(tasks, pids)
        if own:
            client.close()


def _worker_pids(client) -> set:
    """The process IDs of the cluster's workers now (empty when the cluster cannot say)."""
    try:
        return set(client.run(os.getpid).values())
    except Exception:  # noqa: BLE001 - a cluster that cannot run it: later runs clean up once stale
        return set()


# --------------------------------------------------------------------------- one entry point

def run_items(items, on_outcome, *, scheduler: str = "pipeline", workers: int = 1, address=None,
              cache: StaticCache | None = None):
    """Run the frames ``items`` (tasks and already-known outcomes) with one of :data:`SCHEDULERS`."""
    if scheduler not in SCHEDULERS:
        raise UsageError(f"unknown scheduler '{scheduler}'")
    cache = cache if cache is not None else StaticCache()
    if scheduler == "serial":
        return run_serial(items, on_outcome, cache)
    if scheduler == "pipeline":
        return run_pipeline(items, on_outcome, cache)
    if scheduler == "processes":
        from ..core.threads import configured_threads
        return run_processes(items, on_outcome, workers, configured_threads())  # --threads, set at the edge
    return run_dask(items, on_outcome, address)
