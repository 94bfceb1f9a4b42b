"""Every file in ../shared/exr-images/Damaged/ must fail cleanly: exit 2 and one error line.

A damaged file may crash or hang a decoder, so each file's ``rgbaz info FILE``,
``rgbaz diff FILE FILE`` (through the CLI's ``main``, in process) and library
call ``rgbaz.io.read(FILE)`` run in two worker subprocesses side by side
(tests/workers.py, which also serves tests/test_fuzz.py); a worker that dies or
stops answering is restarted after the job it was on, which is reported as a
crash or hang.

A file that really is readable may succeed instead of failing; it must then
agree with the OpenEXR bindings on its parts and windows.
"""
from __future__ import annotations

import time

import pytest

from conftest import exr_images
from workers import run_in_two

#: a read that takes longer than this is a hang
HANG_SECONDS = 60.0

def _jobs(files: list[str]) -> list[dict]:
    """Per file: ``rgbaz info FILE``, ``rgbaz diff FILE FILE`` and ``rgbaz.io.read(FILE)``."""
    jobs = []
    for f in files:
        for what, job in (("info", {"args": ["info", f]}), ("diff", {"args": ["diff", f, f]}), ("read", {"read": f})):
            jobs.append({"id": len(jobs), "file": f, "what": what, **job})
    return jobs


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

    from rgbaz.apps.info import describe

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
    t0 = time.time()
    runs = run_in_two(_jobs(files), HANG_SECONDS)
    elapsed = time.time() - t0
    results = {}
    for r in runs:
        results.setdefault(r["file"], {"file": r["file"], "seconds": 0.0})
        results[r["file"]][r["what"]] = r
        results[r["file"]]["seconds"] = max(results[r["file"]]["seconds"], r.get("seconds", 0.0))
    assert len(results) == len(files)
    problems = []
    slowest = max(results.values(), key=lambda r: r["seconds"])
    for path, r in results.items():
        crashed = [w for w in ("info", "diff", "read") if "crash" in r[w]]
        if crashed:
            problems.extend(f"{path}: {w}: worker {r[w]['crash']}" for w in crashed)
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
