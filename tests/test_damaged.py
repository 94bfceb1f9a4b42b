"""Every file in ../shared/exr-images/Damaged/ must fail cleanly: exit 2 and one error line.

A damaged file may crash or hang a decoder, so the files are read in worker
subprocesses (two, in parallel): each worker runs ``rgbaz info FILE``,
``rgbaz diff FILE FILE`` (through the CLI's ``main``, in process) and the
library call ``rgbaz.io.read(FILE)`` for one file after another and
reports one JSON line per file.  A worker that dies or stops answering is
restarted on the files after the one it was reading, and that file is
reported as a crash or hang.

A file that really is readable may succeed instead of failing; it must then
agree with the OpenEXR bindings on its parts and windows.
"""
from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from conftest import exr_images

#: a read that takes longer than this is a hang
HANG_SECONDS = 60.0

WORKER = r'''
import contextlib, io, json, sys, time, traceback
from rgbaz.cli.main import main
from rgbaz.errors import RgbazError

def cli(*args):
    out, err = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main(list(args))
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    return {"rc": code, "stderr": err.getvalue(), "stdout_len": len(out.getvalue())}

def library(path):
    from rgbaz.io import read
    try:
        layer = read(path)
        return {"ok": True, "what": type(layer).__name__}
    except RgbazError as e:
        return {"ok": False, "exit_code": e.exit_code, "message": str(e)}
    except Exception as e:
        return {"ok": False, "exit_code": None, "message": "".join(traceback.format_exception(e))[-400:]}

for line in sys.stdin:
    path = line.rstrip("\n")
    start = time.time()
    rec = {"file": path, "info": cli("info", path), "diff": cli("diff", path, path), "read": library(path)}
    rec["seconds"] = time.time() - start
    sys.stdout.write(json.dumps(rec) + "\n")
    sys.stdout.flush()
'''


def _run_batch(files: list[str]) -> list[dict]:
    """Run the worker over ``files``, restarting it after a crash or hang."""
    results: list[dict] = []
    todo = list(files)
    env = dict(os.environ)
    env.pop("RGBAZ_DEBUG", None)
    while todo:
        proc = subprocess.Popen([sys.executable, "-c", WORKER], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=subprocess.DEVNULL, text=True, env=env)
        proc.stdin.write("".join(f + "\n" for f in todo))
        proc.stdin.close()
        while todo:
            ready, _, _ = select.select([proc.stdout], [], [], HANG_SECONDS)
            line = proc.stdout.readline() if ready else None
            if not line:
                hung = not ready
                proc.kill()
                proc.wait()
                results.append({"file": todo[0], "crash": "hang" if hung else f"exit {proc.returncode}"})
                todo.pop(0)
                break
            rec = json.loads(line)
            assert rec["file"] == todo[0]
            results.append(rec)
            todo.pop(0)
        else:
            proc.stdout.close()
            proc.wait()
    return results


def _clean_failure(res: dict, path: str) -> str | None:
    """None when a CLI result is an exit 2 with one well-formed error line, else what is wrong."""
    lines = res["stderr"].strip().splitlines()
    if res["rc"] != 2:
        return f"exit {res['rc']}: {res['stderr'].strip()[:200]}"
    if "Traceback" in res["stderr"] or len(lines) != 1:
        return f"not one error line: {res['stderr'][:300]}"
    if not lines[0].startswith(f"rgbaz: error: {path}: "):
        return f"badly formed error line: {lines[0]}"
    return None


def _agrees_with_openexr(path: str) -> str | None:
    """For a file rgbaz read successfully: do the OpenEXR bindings see the same parts and windows?"""
    import OpenEXR

    from rgbaz.info import describe

    try:
        ref = OpenEXR.File(path, separate_channels=True, header_only=True)
    except Exception as e:  # noqa: BLE001
        return f"rgbaz read it, the OpenEXR bindings cannot: {e}"
    ours = describe(path, stats=False)
    if len(ours["parts"]) != len(ref.parts):
        return "part count differs from the OpenEXR bindings"
    for p, rp in zip(ours["parts"], ref.parts, strict=True):
        dw = rp.header["dataWindow"]
        if p["data_window"] != [*map(int, dw[0]), *map(int, dw[1])]:
            return "data window differs from the OpenEXR bindings"
    return None


@pytest.mark.realfiles
@pytest.mark.slow
def test_every_damaged_file_fails_cleanly():
    folder = exr_images("Damaged")
    files = sorted(str(p) for p in folder.iterdir() if p.is_file() and not p.name.endswith((".rst", ".md")))
    assert len(files) > 100
    halves = [files[0::2], files[1::2]]
    t0 = time.time()
    with ThreadPoolExecutor(2) as pool:
        results = [r for batch in pool.map(_run_batch, halves) for r in batch]
    elapsed = time.time() - t0
    assert len(results) == len(files)
    problems = []
    slowest = max(results, key=lambda r: r.get("seconds", 0.0))
    for r in results:
        path = r["file"]
        if "crash" in r:
            problems.append(f"{path}: worker {r['crash']}")
            continue
        readable = r["info"]["rc"] == 0
        for what in ("info", "diff"):
            res = r[what]
            if res["rc"] == 0 and readable:
                continue
            why = _clean_failure(res, path)
            if why:
                problems.append(f"{path}: rgbaz {what}: {why}")
        rd = r["read"]
        if not rd["ok"] and rd["exit_code"] != 2:
            problems.append(f"{path}: read() raised something other than an InputError: {rd['message']}")
        if readable or rd["ok"]:
            why = _agrees_with_openexr(path)
            if why:
                problems.append(f"{path}: {why}")
        if r["seconds"] > 10:
            problems.append(f"{path}: took {r['seconds']:.1f} s")
    assert not problems, "\n".join(problems)
    print(f"{len(files)} damaged files in {elapsed:.1f} s; slowest {slowest['file']} "
          f"{slowest.get('seconds', 0):.2f} s")
