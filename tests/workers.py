"""Commands and library reads run in worker processes, for the tests that feed rgbaz damaged files
(tests/test_fuzz.py, tests/test_damaged.py): a damaged file may crash or hang a decoder, so jobs run in
a worker (``main()`` in-process, stdout and stderr captured at the file-descriptor level, so what a C++
library prints is seen); a worker that crashes or stops answering is restarted after the job it was on,
which is reported as ``crash``.

A job is a dict with an ``id`` and either ``args`` (a command line, run through ``rgbaz.cli.main``;
result: ``rc``, ``stdout``, ``stderr``) or ``read`` (a path for ``rgbaz.io.read``; result: ``ok``,
``exit_code``, ``message``), plus ``seconds`` and the worker's peak ``rss_mb``.
"""
from __future__ import annotations

import json
import os
import select
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

WORKER = r'''
import json, os, resource, sys, tempfile, time
proto = os.fdopen(os.dup(1), "w")
from rgbaz.cli.main import main

sinks = [tempfile.TemporaryFile(), tempfile.TemporaryFile()]

def captured(fn):
    """fn() with file descriptors 1 and 2 on scratch files: (its result or exit code, stdout, stderr)."""
    for f in sinks:
        f.seek(0)
        f.truncate()
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    os.dup2(sinks[0].fileno(), 1)
    os.dup2(sinks[1].fileno(), 2)
    try:
        result = fn()
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        except Exception:
            pass
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        os.close(saved[0])
        os.close(saved[1])
    texts = []
    for f in sinks:
        f.seek(0)
        texts.append(f.read(1 << 14).decode("utf-8", "replace"))
    return result, texts[0], texts[1]

def run(args):
    def call():
        try:
            main(list(args))
        except SystemExit as e:
            return e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        except BaseException as e:
            return f"escaped {type(e).__name__}: {e}"
        return 0
    return captured(call)

def read(path):
    import traceback
    from rgbaz.core.errors import RgbazError
    from rgbaz.io import read as read_layer
    try:
        layer = read_layer(path)
        return {"ok": True, "what": type(layer).__name__}
    except RgbazError as e:
        return {"ok": False, "exit_code": e.exit_code, "message": str(e)}
    except Exception as e:
        return {"ok": False, "exit_code": None, "message": "".join(traceback.format_exception(e))[-400:]}

for line in sys.stdin:
    job = json.loads(line)
    t0 = time.time()
    if "read" in job:
        rec, out, err = captured(lambda: read(job["read"]))
        rec |= {"stdout": out, "stderr": err}
    else:
        code, out, err = run(job["args"])
        rec = {"rc": code, "stdout": out, "stderr": err}
    proto.write(json.dumps({"id": job["id"], **rec, "seconds": time.time() - t0,
                            "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}) + "\n")
    proto.flush()
'''


def run_jobs(jobs: list[dict], hang_seconds: float) -> list[dict]:
    """Run ``jobs`` in one worker, restarting it after a crash or hang (that job is reported)."""
    results: list[dict] = []
    todo = list(jobs)
    env = dict(os.environ)
    env.pop("RGBAZ_DEBUG", None)
    while todo:
        proc = subprocess.Popen([sys.executable, "-c", WORKER], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=subprocess.DEVNULL, text=True, env=env)
        while todo:
            # one job at a time: writing them all at once fills both pipes (jobs in, results out) and
            # deadlocks once they hold more than a pipe buffer
            try:
                proc.stdin.write(json.dumps(todo[0]) + "\n")
                proc.stdin.flush()
            except BrokenPipeError:  # the worker died after its last answer: its exit code says why
                ready, line = True, None
            else:
                ready, _, _ = select.select([proc.stdout], [], [], hang_seconds)
                line = proc.stdout.readline() if ready else None
            if not line:
                proc.kill()
                proc.wait()
                results.append({**todo.pop(0), "crash": "hang" if not ready else f"exit {proc.returncode}"})
                break
            rec = json.loads(line)
            job = todo.pop(0)
            assert rec["id"] == job["id"]
            results.append({**job, **rec})
        else:
            proc.stdin.close()
            proc.stdout.close()
            proc.wait()
    return results



def run_in_two(jobs: list[dict], hang_seconds: float) -> list[dict]:
    """:func:`run_jobs` in two workers side by side (this machine's cores), every other job each."""
    with ThreadPoolExecutor(2) as pool:
        return [r for batch in pool.map(lambda half: run_jobs(half, hang_seconds), [jobs[0::2], jobs[1::2]])
                for r in batch]
