"""Issue 12: every subcommand over damaged files, checked for one-line errors and bounded cost.

Inputs: OpenEXR's damaged sample set (``Damaged/``, via conftest.exr_images)
and deterministic mutations of the sample layers (bit flips, truncations,
header field edits, chunk table edits; fixed seed).  Every input goes
through ``info``, ``diff``, ``over``, ``zmin``, ``comp``, ``merge``,
``flatten``, ``blur`` and ``shadow``.  A run passes when it

* exits 0 (the input was readable after all) or 2 (a bad input), never 1
  (an internal error, out of memory) and never with an exception;
* prints only ``rgbaz: ...`` lines on stderr, with exactly one
  ``rgbaz: error:`` line, the last, when it fails; nothing from a C++
  library on stdout or stderr, no traceback;
* takes at most :data:`SECONDS` and keeps the worker under :data:`RSS_MB`.

Commands run in worker processes (tests/workers.py: ``main()`` in-process,
stdout and stderr captured at the file-descriptor level, so what OpenEXR
prints is seen); a worker that crashes or stops answering is restarted
after the input it was on, which is reported.  ``RGBAZ_FUZZ_MUTANTS=N`` (default 240) sets how many
mutated files are made; ``RGBAZ_FUZZ_ALL=1`` runs every command on every
mutant (by default each mutant gets ``info`` and three of the others, in
turn), which is the bigger run.
"""
from __future__ import annotations

import os
import struct
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import SAMPLES, exr_images
from workers import run_in_two

#: the full `make test` only: `make test-fast` is the quick loop (README)
pytestmark = pytest.mark.slow

#: a command that takes longer than this (on a loaded 2-core machine) is a failure
SECONDS = 30.0
#: and a worker whose peak resident memory grows beyond this
RSS_MB = 2500.0
HANG_SECONDS = 120.0

VALID = SAMPLES / "moving_disc" / "sub.0001.exr"
COMMANDS = ("info", "diff", "over", "zmin", "comp", "merge", "flatten", "blur", "shadow")

def _args(command: str, path: str, out: str) -> list[str]:
    valid = str(VALID)
    return {
        "info": ["info", path],
        "diff": ["diff", path, valid],
        "over": ["over", path, valid, "-o", out],
        "zmin": ["zmin", path, valid, "-o", out],
        "comp": ["comp", path, valid, "-o", out],
        "merge": ["merge", path, "-o", out],
        "flatten": ["flatten", path, "-o", out],
        "blur": ["blur", path, valid, "-o", out],
        "shadow": ["shadow", path, "-o", out],
    }[command]


def _diff_failure(r: dict) -> bool:
    """A diff whose verdict is FAILURE (exit 1, as idiff): two readable images that differ."""
    return r["args"][0] == "diff" and r["rc"] == 1 and ": FAILURE: " in r["stderr"]


def _problem(r: dict) -> str | None:
    """What is wrong with one result, or None."""
    if "crash" in r:
        return f"worker {r['crash']}"
    rc, err, out = r["rc"], r["stderr"], r["stdout"]
    if not isinstance(rc, int):
        return rc
    lines = [ln for ln in err.splitlines() if ln.strip()]
    verdict = _diff_failure(r)
    if rc not in (0, 2) and not verdict:
        return f"exit {rc}: {err.strip()[:300]}"
    if "Traceback" in err or any(not ln.startswith("rgbaz: ") for ln in lines):
        return f"stray stderr: {err.strip()[:400]}"
    errors = [ln for ln in lines if ln.startswith("rgbaz: error: ")]
    if rc in (1, 2) and (len(errors) != 1 or lines[-1] != errors[0]):
        return f"not one error line: {err.strip()[:400]}"
    if rc == 0 and errors:
        return f"exit 0 with an error line: {errors[0]}"
    if out and (r["args"][0] not in ("info", "diff") or rc == 2):
        return f"stray stdout: {out.strip()[:300]}"
    if r["seconds"] > SECONDS:
        return f"took {r['seconds']:.1f} s"
    if r["rss_mb"] > RSS_MB:
        return f"worker memory reached {r['rss_mb']:.0f} MB"
    return None


def _check(files: list[Path], commands_for, tmp_path) -> tuple[int, float]:
    jobs = []
    for k, f in enumerate(files):
        for c in commands_for(k):
            out = str(tmp_path / f"out{k}_{c}.exr")
            jobs.append({"id": len(jobs), "file": str(f), "args": _args(c, str(f), out)})
    t0 = time.time()
    results = run_in_two(jobs, HANG_SECONDS)
    elapsed = time.time() - t0
    assert len(results) == len(jobs)
    problems = []
    for r in results:
        why = _problem(r)
        if why:
            problems.append(f"rgbaz {' '.join(r['args'][:1])} {r['file']}: {why}")
    assert not problems, f"{len(problems)} of {len(jobs)} runs:\n" + "\n".join(problems[:40])
    return len(jobs), elapsed


# --------------------------------------------------------------------------- mutants

def _header_end(data: bytes) -> int:
    """Where the (first) header ends: the chunk offset table starts there."""
    try:
        from rgbaz.io import exrheader

        return exrheader.parse(data, "x").data_start
    except Exception:  # noqa: BLE001 - a mutant's source is valid; this is only a guess for it
        return min(len(data), 400)


def _attr_value(data: bytearray, name: bytes) -> tuple[int, int] | None:
    """(offset, size) of attribute ``name``'s value in the first header, or None."""
    i = data.find(name + b"\0")
    if i < 0:
        return None
    j = data.find(b"\0", i + len(name) + 1)
    if j < 0 or j + 5 > len(data):
        return None
    size = struct.unpack_from("<i", data, j + 1)[0]
    return j + 5, size


_INTS = [0, 1, -1, 2, 255, 2**30, -(2**30), 2**31 - 1, -(2**31), 1_000_000_000, -1_000_000_000, 20000, 65535]


def mutate(data: bytes, rng: np.random.Generator) -> tuple[bytes, str]:
    """One deterministic mutation of an EXR file: (bytes, what was done)."""
    b = bytearray(data)
    n = len(b)
    head = _header_end(data)
    kind = rng.choice(["flip", "header_flip", "truncate", "field", "offsets", "zero", "append"])
    if kind == "flip":
        for _ in range(int(rng.integers(1, 9))):
            b[int(rng.integers(0, n))] ^= 1 << int(rng.integers(0, 8))
    elif kind == "header_flip":
        for _ in range(int(rng.integers(1, 4))):
            b[int(rng.integers(0, head))] ^= 1 << int(rng.integers(0, 8))
    elif kind == "truncate":
        b = b[: int(rng.integers(0, n))]
    elif kind == "field":
        name = rng.choice([b"dataWindow", b"displayWindow", b"compression", b"channels", b"lineOrder",
                           b"chunkCount", b"tiles"])
        where = _attr_value(b, bytes(name))
        if where is None:
            kind = "field (absent)"
        else:
            pos, size = where
            if name in (b"dataWindow", b"displayWindow"):
                k = int(rng.integers(0, 4))
                struct.pack_into("<i", b, pos + 4 * k, int(rng.choice(_INTS)))
                kind = f"{name.decode()}[{k}]"
            elif name == b"channels":
                # a pixel type or a sampling rate of one channel
                names_end = [i for i in range(pos, min(pos + size, n)) if b[i] == 0]
                if names_end:
                    i = int(rng.choice(names_end))
                    field = int(rng.choice([0, 8, 12]))
                    if i + 1 + field + 4 <= n:
                        struct.pack_into("<i", b, i + 1 + field, int(rng.choice(_INTS)))
                kind = "channels"
            elif size >= 1 and pos < n:
                b[pos] = int(rng.integers(0, 256))
                kind = name.decode()
    elif kind == "offsets":
        if head + 8 <= n:
            k = int(rng.integers(0, max(1, (n - head) // 8)))
            pos = min(head + 8 * k, n - 8)
            struct.pack_into("<Q", b, pos, int(rng.choice([0, 1, n - 1, n + 100, 2**63, int(rng.integers(0, n))])))
    elif kind == "zero":
        lo = int(rng.integers(head, n)) if head < n else 0
        hi = min(n, lo + int(rng.integers(1, 256)))
        b[lo:hi] = bytes(hi - lo)
    else:
        b += rng.integers(0, 256, int(rng.integers(1, 64)), dtype=np.uint8).tobytes()
    return bytes(b), str(kind)


def _sources(tmp_path) -> list[Path]:
    """The sample layers, plus a small deep file and a multi-part file made here."""
    from rgbaz.io import write_deep, write_parts
    from rgbaz.core.model import DeepLayer, Layer, Window

    files = sorted(SAMPLES.glob("*/*.exr"))
    w = Window(0, 0, 5, 3)
    counts = np.arange(24) % 3
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    n = int(offsets[-1])
    deep = DeepLayer(offsets, np.full((n, 4), 0.25, np.float32), np.linspace(1, 5, n).astype(np.float32),
                     np.linspace(1.5, 6, n).astype(np.float32), w, w, has_zback=True)
    write_deep(deep, str(tmp_path / "deep.exr"))
    flat = Layer(np.full((4, 6, 4), 0.5, np.float16), np.ones((4, 6), np.float32), w, w)
    write_parts([flat, flat], str(tmp_path / "parts.exr"), names=["left", "right"])
    return files + [tmp_path / "deep.exr", tmp_path / "parts.exr"]


def test_every_command_on_mutated_samples(tmp_path):
    count = int(os.environ.get("RGBAZ_FUZZ_MUTANTS", "240"))
    every = os.environ.get("RGBAZ_FUZZ_ALL") == "1"
    rng = np.random.default_rng(1212)
    sources = _sources(tmp_path)
    data = {p: p.read_bytes() for p in sources}
    folder = tmp_path / "mutants"
    folder.mkdir()
    files = []
    for k in range(count):
        src = sources[k % len(sources)]
        b, kind = mutate(data[src], rng)
        path = folder / f"m{k:04d}_{src.parent.name}_{src.stem}.exr"
        path.write_bytes(b)
        files.append(path)
    others = [c for c in COMMANDS if c != "info"]

    def commands_for(k):
        if every:
            return COMMANDS
        return ("info",) + tuple(others[(3 * k + j) % len(others)] for j in range(3))

    n, elapsed = _check(files, commands_for, tmp_path)
    print(f"{n} runs over {len(files)} mutants in {elapsed:.1f} s")


@pytest.mark.realfiles
def test_every_command_on_the_damaged_set(tmp_path):
    folder = exr_images("Damaged")
    files = sorted(p for p in folder.iterdir() if p.is_file() and not p.name.endswith((".rst", ".md")))
    assert len(files) > 100
    n, elapsed = _check(files, lambda k: COMMANDS, tmp_path)
    print(f"{n} runs over {len(files)} damaged files in {elapsed:.1f} s")


def test_mutations_are_deterministic():
    src = VALID.read_bytes()
    a = [mutate(src, np.random.default_rng(5)) for _ in range(3)]
    b = [mutate(src, np.random.default_rng(5)) for _ in range(3)]
    assert a == b and any(m != src for m, _ in a)


# --------------------------------------------------------------------------- card lists, keyframes, textures

_ODD = [None, True, False, -1, 0, 3, 1e308, -1e308, 1e-320, float("inf"), float("nan"), "x", "", "1,2", "0,0,1e308",
        [], [1], [1, 2, 3], [0, 0, 1e300], [[1, 2, 3, 4]], {"a": 1}, "\u0000\ud7ff", 10 ** 30, "a.png", "fire.##.png",
        "p.csv", "../../etc/passwd", "nope.png", [[0, 0, 0, 10], [0, 1, 1, 10]], "fixed", "bottom", "srgb"]


def _card_list(rng, base: list) -> bytes:
    """A card list mutated: values swapped for odd ones, keys dropped or added, the structure bent, or
    its text's bytes damaged."""
    import json

    cards = json.loads(json.dumps(base))
    kind = int(rng.integers(6))
    if kind <= 2:  # odd values
        for _ in range(int(rng.integers(1, 4))):
            c = cards[int(rng.integers(len(cards)))]
            key = ["image", "loop", "at", "path", "size", "anchor", "facing", "normal", "up", "roll", "color",
                   "opacity", "loop_offset", "colorspace", "name", "bogus"][int(rng.integers(16))]
            if rng.random() < 0.2:
                c.pop(key, None)
            else:
                c[key] = _ODD[int(rng.integers(len(_ODD)))]
        doc = cards if rng.random() < 0.7 else {"defaults": {"size": _ODD[int(rng.integers(len(_ODD)))]},
                                                 "cards": cards}
        return json.dumps(doc).encode()
    if kind == 3:  # the structure
        return json.dumps([[cards], {"cards": {"x": 1}}, {"defaults": [], "cards": cards}, "cards", 7,
                           {"cards": cards, "more": 1}][int(rng.integers(6))]).encode()
    if kind == 4:  # nesting and sizes
        return [b"[" * 50000, b"{\"a\":" * 30000, b"[" + b"1" * 6000 + b"]", b"", b"\xef\xbb\xbf[]",
                b"[" + b"{}," * 20000 + b"{}]"][int(rng.integers(6))]
    data = bytearray(json.dumps(cards).encode())  # the bytes: flips, cuts, non-UTF-8
    for _ in range(int(rng.integers(1, 6))):
        data[int(rng.integers(len(data)))] = int(rng.integers(256))
    return bytes(data[: int(rng.integers(len(data) // 2, len(data) + 1))])


def _keyframes(rng) -> bytes:
    rows = [[1, 0, 0, 10], [4, 2, 1, 12]]
    kind = int(rng.integers(4))
    if kind == 0:
        vals = ["nan", "inf", "1e308", "-0", "x", "", "1e-320", "99999999999999999999"]
        text = "\n".join(",".join(str(v) if rng.random() < 0.7 else vals[int(rng.integers(len(vals)))] for v in r)
                         for r in rows)
        return text.encode()
    if kind == 1:
        return b"frame,x,y,z\n" + b"\n".join(b"1,2,3" + b",4" * int(rng.integers(0, 4)) for _ in range(3))
    if kind == 2:
        return [b"\xff\xfe1,0,0,10\n", b"[" * 40000, b'[{"frame": 1, "at": [1e400, 0, 0]}]', b'{"keys": 5}',
                b"1,0,0,10\n1,0,0,11\n"][int(rng.integers(5))]
    data = bytearray(b"1,0,0,10\n4,2,1,12\n")
    for _ in range(int(rng.integers(1, 4))):
        data[int(rng.integers(len(data)))] = int(rng.integers(256))
    return bytes(data)


def _texture(rng, png: bytes) -> bytes:
    data = bytearray(png)
    kind = int(rng.integers(3))
    if kind == 0:
        return bytes(data[: int(rng.integers(8, len(data)))])
    if kind == 1:  # the IHDR's width and height (bytes 16..23): a small file that declares a huge image
        data[16:24] = struct.pack(">II", int(rng.integers(1, 1 << 31)), int(rng.integers(1, 1 << 31)))
        return bytes(data)
    for _ in range(int(rng.integers(1, 8))):
        data[int(rng.integers(len(data)))] = int(rng.integers(256))
    return bytes(data)


def test_card_lists_keyframes_and_textures_mutated(tmp_path):
    """Card inputs mutated (JSON card lists, CSV and JSON keyframes, PNG textures): every run exits
    0 or 2 with one error line, no traceback, in bounded time and memory."""
    import json

    from test_cards import CAM90, write_png, write_reference

    write_reference(tmp_path / "like.exr", CAM90, CAM90.display_window)
    # RGBAZ_FUZZ_CARDS=N and RGBAZ_FUZZ_CARD_SEED=S make a bigger or another run
    rng = np.random.default_rng(int(os.environ.get("RGBAZ_FUZZ_CARD_SEED", "2121")))
    write_png(tmp_path / "a.png", (rng.random((16, 16, 4)) * 255).astype(np.uint8))
    for k in (1, 2):
        write_png(tmp_path / f"fire.{k:02d}.png", (rng.random((4, 4, 4)) * 255).astype(np.uint8))
    (tmp_path / "p.csv").write_text("1,0,0,10\n4,2,1,12\n")
    base = [{"image": "a.png", "at": [0, 0, 10], "size": 2},
            {"loop": "fire.##.png", "path": "p.csv", "size": [1, 2], "facing": "cylindrical", "roll": 10}]
    png = (tmp_path / "a.png").read_bytes()
    like = str(tmp_path / "like.exr")
    limit = ["--max-pixels", "4000000"]
    jobs = []
    for k in range(int(os.environ.get("RGBAZ_FUZZ_CARDS", "36"))):
        out = str(tmp_path / f"card{k}.exr")
        which = k % 3
        if which == 0:
            f = tmp_path / f"list{k}.json"
            f.write_bytes(_card_list(rng, base))
            args = ["cards", str(f), "--like", like, "--time", "2", *limit, "-o", out]
        elif which == 1:
            f = tmp_path / (f"keys{k}.csv" if k % 2 else f"keys{k}.json")
            f.write_bytes(_keyframes(rng))
            args = ["card", str(tmp_path / "a.png"), "--like", like, "--path", str(f), "--time", "1.5",
                    "--subframes", "2", *limit, "-o", str(tmp_path / f"sub{k}.####.exr")]
        else:
            f = tmp_path / f"tex{k}.png"
            f.write_bytes(_texture(rng, png))
            args = ["card", str(f), "--like", like, "--at", "0,0,10", *(["--deep"] if k % 2 else []), *limit,
                    "-o", out]
        jobs.append({"id": len(jobs), "file": str(f), "args": args})
    assert json.loads(json.dumps(base)) == base
    t0 = time.time()
    results = run_in_two(jobs, HANG_SECONDS)
    problems = [f"rgbaz {' '.join(r['args'][:1])} {r['file']}: {why}" for r in results if (why := _problem(r))]
    assert not problems, f"{len(problems)} of {len(jobs)} runs:\n" + "\n".join(problems[:40])
    codes = [r["rc"] for r in results]
    assert 0 in codes and 2 in codes  # the mutations make both good and bad inputs
    print(f"{len(jobs)} card runs in {time.time() - t0:.1f} s")


# --------------------------------------------------------------------------- shot paths (issue 21)

#: frame patterns of the same five-frame sequence (frame 3 missing), and ones that match nothing
_PATTERNS = ["fg.####.exr", "fg.@@@@.exr", "fg.%04d.exr", "fg.$F4.exr", "fg.1-5#.exr", "fg.1-5x2#.exr",
             "fg.#.exr", "fg.##.exr", "fg.%d.exr", "nope.####.exr", "fg.0001.exr"]
#: --frames strings: valid, reversed, empty, huge, garbage, with spaces and commas
_FRAMES = [None, "1-5", "1-5x2", "5-1", "2,4", "1-2,4-5", "", " ", "x", "1-", "-2--1", "1e9", "0-0",
           "1-100000000", "1,,2", "1 4", "1-2 4", "1001-1003 1005", "\u2013", "1-5:2", "9" * 40]


def _shot_args(rng: np.random.Generator, folder: Path, k: int) -> list[str]:
    command = str(rng.choice(["over", "comp", "zmin", "diff"]))
    pattern = str(rng.choice(_PATTERNS))
    out = folder / f"o{k}" / str(rng.choice(["o.####.exr", "o.%04d.exr", "o.exr", "o.#.exr"]))
    args = [command, str(folder / pattern), str(folder / "bg.exr")]
    if command != "diff":
        args += ["-o", str(out)]
    frames = _FRAMES[int(rng.integers(0, len(_FRAMES)))]
    if frames is not None:
        args += ["--frames", frames]
    extras = [[], [], ["--missing", "skip"], ["--missing", "black"], ["--skip-existing"]]
    args += extras[int(rng.integers(0, len(extras)))]
    if command == "comp" and rng.random() < 0.4:  # a side output, with or without its own pattern
        args += ["--debug-coverage", str(folder / f"o{k}" / str(rng.choice(["cov.####.exr", "cov.exr"])))]
    if rng.random() < 0.3:
        args += ["--json-log", str(folder / f"o{k}" / "log.jsonl")]
    if rng.random() < 0.5:
        args += ["-q"]
    return args


def _shot_problem(r: dict) -> str | None:
    """A shot's result: exit 0 or 2, only ``rgbaz: `` lines, no traceback; a failure ends with one line
    (the usage error alone, or the summary), within the time and memory bounds."""
    if "crash" in r:
        return f"worker {r['crash']}"
    rc, err = r["rc"], r["stderr"]
    lines = [ln for ln in err.splitlines() if ln.strip()]
    if rc not in (0, 2) and not _diff_failure(r):
        return f"exit {rc}: {err.strip()[:400]}"
    if "Traceback" in err or any(not ln.startswith("rgbaz: ") for ln in lines):
        return f"stray stderr: {err.strip()[:400]}"
    if rc == 2:
        last = lines[-1] if lines else ""
        summary = last.endswith("; exit 2") and not last.startswith("rgbaz: error: ")
        if not (summary or (len(lines) == 1 and last.startswith("rgbaz: error: "))):
            return f"not one closing line: {err.strip()[:400]}"
    if r["seconds"] > SECONDS:
        return f"took {r['seconds']:.1f} s"
    if r["rss_mb"] > RSS_MB:
        return f"worker memory reached {r['rss_mb']:.0f} MB"
    return None


def test_shot_paths_give_exit_0_or_2_and_one_closing_line(tmp_path):
    """Random frame patterns, --frames strings, --missing, side outputs and --json-log over a sequence
    with a gap, in the pipeline and (a few) with --parallel 2."""
    from rgbaz.io import write_layer

    from test_shot import layer

    rng = np.random.default_rng(2121)
    for f in (1, 2, 4, 5):
        write_layer(layer(rng), str(tmp_path / f"fg.{f:04d}.exr"))
    write_layer(layer(rng), str(tmp_path / "bg.exr"))
    jobs = []
    for k in range(36):
        args = _shot_args(rng, tmp_path, k)
        if k % 6 == 5:
            args += ["--parallel", "2"]
        (tmp_path / f"o{k}").mkdir()
        jobs.append({"id": k, "file": args[1], "args": args})
    results = run_in_two(jobs, HANG_SECONDS)
    assert len(results) == len(jobs)
    problems = [f"rgbaz {' '.join(r['args'])}: {why}" for r in results if (why := _shot_problem(r))]
    assert not problems, f"{len(problems)} of {len(jobs)} runs:\n" + "\n".join(problems)
    # the inputs are untouched whatever was asked
    assert sorted(p.name for p in tmp_path.glob("fg.*")) == [f"fg.{f:04d}.exr" for f in (1, 2, 4, 5)]
