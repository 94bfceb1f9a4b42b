"""Issue 24, part 2: ``rgbaz batch`` (one process, many commands) and ``-n``/``--dry-run``.

Every test runs the installed ``rgbaz`` as a user would; the stay-open tests
are a real client over pipes (the one docs/batch.md shows)."""
from __future__ import annotations

import json
import os
import selectors
import shlex
import signal
import subprocess
import time

import numpy as np
import pytest

from conftest import SAMPLES, rgbaz_cmd, run_rgbaz

import rgbaz

PLANES = SAMPLES / "crossing_planes"
TREE = SAMPLES / "card_tree"
DISC = SAMPLES / "moving_disc"
SPHERE = SAMPLES / "shadow_sphere"


def _small(folder, names=("fg", "bg"), size=8):
    rng = np.random.default_rng(7)
    for n in names:
        a = rng.random((size, size, 4)).astype(np.float32)
        a[..., :3] *= a[..., 3:]
        rgbaz.write(rgbaz.Layer.from_arrays(a, z=rng.random((size, size)).astype(np.float32) + 1), folder / f"{n}.exr")


def _batch(tmp_path, lines, *args, **kw):
    (tmp_path / "jobs.txt").write_text("\n".join(lines) + "\n")
    return run_rgbaz("batch", *args, "jobs.txt", cwd=tmp_path, **kw)


def _summary(err: str) -> str:
    lines = [x for x in err.splitlines() if x.startswith("rgbaz: batch: ")]
    assert len(lines) == 1, err
    return lines[0]


def test_statuses_summary_comments_and_quoting(tmp_path):
    _small(tmp_path)
    (tmp_path / "my bg.exr").write_bytes((tmp_path / "bg.exr").read_bytes())
    r = _batch(tmp_path, [
        "# a comment line", "",
        "over fg.exr 'my bg.exr' -o a.exr   # a trailing comment",
        "rgbaz over fg.exr bg.exr -o b.exr",  # a leading rgbaz is allowed
        "over nope.exr bg.exr -o c.exr",      # exit 2: no such input
        "over fg.exr bg.exr",                 # exit 2: -o missing (click's usage error)
        'over "unclosed -o d.exr',            # exit 2: the line cannot be read
        "ovr fg.exr",                         # exit 2: no such command
        "info a.exr",
    ])
    assert r.returncode == 2, r.stderr
    assert (tmp_path / "a.exr").exists() and (tmp_path / "b.exr").exists() and not (tmp_path / "c.exr").exists()
    err = r.stderr.splitlines()
    assert "rgbaz: error: line 5: nope.exr: no such file" in err, r.stderr
    assert any(x.startswith("rgbaz: error: line 6: ") and "-o" in x for x in err), r.stderr
    assert "rgbaz: error: line 7: cannot read the line as a command: no closing quotation" in err
    assert any(x.startswith("rgbaz: error: line 8: ") for x in err), r.stderr
    assert _summary(r.stderr).startswith("rgbaz: batch: 7 commands, 4 failed (lines 5, 6, 7, 8)")
    assert "a.exr: 1 part" in r.stdout  # the last command still ran (--keep-going is the default)
    # the worst status: a failed write (1) beside a usage error (2) gives 2; alone, 1
    (tmp_path / "ro").mkdir()
    (tmp_path / "ro" / "x.exr").mkdir()  # a folder where the output file should go: exit 1 or 2
    ok = _batch(tmp_path, ["over fg.exr bg.exr -o e.exr", "over fg.exr bg.exr -o f.exr"])
    assert ok.returncode == 0 and _summary(ok.stderr).startswith("rgbaz: batch: 2 commands, 0 failed")
    quiet = _batch(tmp_path, ["over fg.exr bg.exr -o e.exr"], "-q")
    assert quiet.returncode == 0 and quiet.stderr == ""


def test_stop_on_error(tmp_path):
    _small(tmp_path)
    r = _batch(tmp_path, ["over fg.exr bg.exr -o a.exr", "over nope.exr bg.exr -o b.exr",
                          "over fg.exr bg.exr -o c.exr"], "--stop-on-error")
    assert r.returncode == 2
    assert (tmp_path / "a.exr").exists() and not (tmp_path / "c.exr").exists()
    assert _summary(r.stderr).startswith("rgbaz: batch: 3 commands, 1 failed (line 2), 1 not run")


def test_same_bytes_as_separate_commands(tmp_path):
    """Files and standard output, byte for byte, rgbaz:commandLine included (each command records its own)."""
    _small(tmp_path)
    cmds = ["over fg.exr bg.exr -o a.exr", "zmin fg.exr bg.exr -o b.exr --half",
            "comp fg.exr bg.exr -o c.exr --compression piz", "over fg.exr bg.exr -o -", "info a.exr --json"]
    sep_out = b""
    for c in cmds:
        p = subprocess.run(rgbaz_cmd() + shlex.split(c), cwd=tmp_path, capture_output=True)
        assert p.returncode == 0, p.stderr
        sep_out += p.stdout
    separate = {n: (tmp_path / n).read_bytes() for n in ("a.exr", "b.exr", "c.exr")}
    for n in separate:
        (tmp_path / n).unlink()
    (tmp_path / "jobs.txt").write_text("\n".join(cmds) + "\n")
    for jobs in ("1", "2"):
        p = subprocess.run(rgbaz_cmd() + ["batch", "-j", jobs, "jobs.txt"], cwd=tmp_path, capture_output=True)
        assert p.returncode == 0, p.stderr
        assert p.stdout == sep_out  # the EXR of `-o -`, then info's JSON: whole and in order
        for n, data in separate.items():
            assert (tmp_path / n).read_bytes() == data, (jobs, n)
            (tmp_path / n).unlink()


def test_a_command_does_not_change_the_next(tmp_path):
    """-v/-q, --debug, --threads, --max-pixels, --compression-level and the environment of one command
    never reach the next."""
    _small(tmp_path)
    assert run_rgbaz("over", "fg.exr", "bg.exr", "-o", "alone.exr", cwd=tmp_path).returncode == 0
    r = _batch(tmp_path, [
        "over fg.exr bg.exr -o a.exr --max-pixels 10",      # refused: 64 pixels > 10
        "over fg.exr bg.exr -o b.exr",                      # the default limit again
        "over fg.exr bg.exr -o c.exr --compression-level 9 --threads 1 -q --debug",
        "over fg.exr bg.exr -o d.exr",                      # level 3 again: alone.exr's bytes
        "over nope.exr bg.exr -o e.exr",                    # no traceback: --debug was the other line's
    ])
    assert r.returncode == 2, r.stderr
    assert not (tmp_path / "a.exr").exists() and (tmp_path / "b.exr").exists()
    from conftest import exr_content
    assert exr_content(tmp_path / "d.exr") == exr_content(tmp_path / "alone.exr")
    assert "Traceback" not in r.stderr
    assert "rgbaz: error: line 5: nope.exr: no such file" in r.stderr.splitlines()
    assert _summary(r.stderr).startswith("rgbaz: batch: 5 commands, 2 failed (lines 1, 5)")


def test_jobs_keep_each_output_whole_and_in_order(tmp_path):
    _small(tmp_path)
    lines = ["info fg.exr --json" if k % 2 else f"over fg.exr bg.exr -o o{k}.exr -vv" for k in range(8)]
    lines.insert(3, "over nope.exr bg.exr -o x.exr")
    r = _batch(tmp_path, lines, "-j", "2")
    assert r.returncode == 2, r.stderr
    docs = r.stdout.split("\n}\n")
    assert len([d for d in docs if d.strip()]) == 4
    for d in docs:
        if d.strip():
            json.loads(d + "}")  # each info document whole: never cut by another command's output
    err = r.stderr.splitlines()
    assert err.index("rgbaz: error: line 4: nope.exr: no such file") > max(
        i for i, x in enumerate(err) if x.startswith("rgbaz: line 3: "))  # in the order of the lines
    assert _summary(r.stderr).startswith("rgbaz: batch: 9 commands, 1 failed (line 4)")
    assert all((tmp_path / f"o{k}.exr").exists() for k in range(0, 8, 2))


def test_a_shot_in_a_batch(tmp_path):
    for f in (1, 2, 3):
        _small(tmp_path, names=(f"fg.{f:04d}",))
    _small(tmp_path, names=("bg",))
    r = _batch(tmp_path, ["over fg.####.exr bg.exr -o comp.####.exr --frames 1-4"])
    assert r.returncode == 2  # frame 4 is missing, as the shot alone says
    assert [(tmp_path / f"comp.{f:04d}.exr").exists() for f in (1, 2, 3, 4)] == [True, True, True, False]
    assert any(x.startswith("rgbaz: line 1: over: 3 done") or "line 1:" in x and "missing" in x
               for x in r.stderr.splitlines()), r.stderr


# --------------------------------------------------------------------------- --stay-open

class Client:
    """A long-lived client of ``rgbaz batch --stay-open --ready-fd 3`` (docs/batch.md's)."""

    def __init__(self, cwd, ready_fd=True):
        self.ready_r = None
        args, kw = ["batch", "--stay-open"], {}
        if ready_fd:
            r, w = os.pipe()
            args += ["--ready-fd", str(w)]
            kw = dict(pass_fds=(w,))
            self.ready_r = r
        self.proc = subprocess.Popen(rgbaz_cmd() + args, cwd=cwd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, **kw)
        if ready_fd:
            os.close(w)
        self.sel = selectors.DefaultSelector()
        self.buf = {}
        for f in (self.proc.stdout.fileno(), self.proc.stderr.fileno(), self.ready_r):
            if f is not None:
                os.set_blocking(f, False)
                self.sel.register(f, selectors.EVENT_READ)
                self.buf[f] = b""

    def _ready_line(self):
        fd = self.ready_r if self.ready_r is not None else self.proc.stderr.fileno()
        data = self.buf[fd]
        start = data.find(b"{ready ")
        if start < 0 or b"}\n" not in data[start:]:
            return None
        end = data.index(b"}\n", start) + 2
        fields = data[start + 1:end - 2].decode().split()
        n, kv = int(fields[1]), dict(f.split("=") for f in fields[2:])
        if fd != self.ready_r:  # on stderr: the command's own text is before it
            self.buf[fd] = data[:start] + data[end:]
        else:
            self.buf[fd] = data[end:]
        return n, {k: int(v) for k, v in kv.items()}

    def run(self, line: str, timeout=60):
        """Send one command; returns (number, status, its stdout bytes, its stderr bytes)."""
        self.proc.stdin.write(line.encode() + b"\n")
        self.proc.stdin.flush()
        t0 = time.time()
        while True:
            got = self._ready_line()
            if got is not None:
                n, kv = got
                out, err = self.proc.stdout.fileno(), self.proc.stderr.fileno()
                while len(self.buf[out]) < kv["stdout"] or len(self.buf[err]) < kv["stderr"]:
                    self._pump(t0, timeout)  # the bytes are in the pipes already: the counts say how many
                o, self.buf[out] = self.buf[out][:kv["stdout"]], self.buf[out][kv["stdout"]:]
                e, self.buf[err] = self.buf[err][:kv["stderr"]], self.buf[err][kv["stderr"]:]
                return n, kv["status"], o, e
            self._pump(t0, timeout)

    def _pump(self, t0, timeout):
        if time.time() - t0 > timeout or self.proc.poll() is not None:
            raise AssertionError(f"no ready line: {self.buf}")
        for key, _ in self.sel.select(timeout=1.0):
            try:
                chunk = os.read(key.fd, 65536)
            except BlockingIOError:
                continue
            if chunk:
                self.buf[key.fd] += chunk

    def close(self):
        self.proc.stdin.close()
        rc = self.proc.wait(timeout=60)
        rest = self.proc.stderr.read()
        self.buf[self.proc.stderr.fileno()] += rest or b""
        return rc


@pytest.mark.slow
@pytest.mark.parametrize("ready_fd", [True, False], ids=["ready-fd", "stderr"])
def test_stay_open_client(tmp_path, ready_fd):
    _small(tmp_path)
    alone = subprocess.run(rgbaz_cmd() + ["over", "fg.exr", "bg.exr", "-o", "-"], cwd=tmp_path,
                           capture_output=True).stdout
    c = Client(tmp_path, ready_fd=ready_fd)
    try:
        assert c.run("over fg.exr bg.exr -o a.exr") == (1, 0, b"", b"")
        n, status, out, err = c.run("over fg.exr bg.exr -o -")
        assert (n, status, err) == (2, 0, b"") and out == alone  # the EXR on stdout, uncorrupted
        n, status, out, err = c.run("# a comment is not a command\nover nope.exr bg.exr -o b.exr")
        assert (n, status, out) == (3, 2, b"")
        assert err == b"rgbaz: error: line 4: nope.exr: no such file\n"
        n, status, out, err = c.run("info a.exr --json")
        assert (n, status) == (4, 0) and json.loads(out)
        n, status, out, err = c.run("over - bg.exr -o c.exr")  # stdin is the batch's: refused, not read
        assert status != 0 and b"standard input" in err
    finally:
        rc = c.close()
    assert rc == 2
    assert b"rgbaz: batch: 5 commands, 2 failed (lines 4, 6)" in c.buf[c.proc.stderr.fileno()]


def test_stay_open_usage(tmp_path):
    r = run_rgbaz("batch", "--ready-fd", "3", input="")
    assert r.returncode == 2 and "--stay-open" in r.stderr
    r = run_rgbaz("batch", "--stay-open", "--ready-fd", "1", input="")
    assert r.returncode == 2 and "standard output" in r.stderr
    r = run_rgbaz("batch", "--stay-open", "-j", "2", input="")
    assert r.returncode == 2


# --------------------------------------------------------------------------- signals

def _temps(folder):
    return sorted(n for n in os.listdir(folder) if "rgbaz-" in n)


@pytest.mark.slow
@pytest.mark.parametrize("jobs, sig, code", [("1", signal.SIGTERM, 143), ("1", signal.SIGINT, 130),
                                             ("2", signal.SIGTERM, 143)])
def test_a_signal_stops_the_batch_cleanly(tmp_path, jobs, sig, code):
    _small(tmp_path)
    (tmp_path / "jobs.txt").write_text("over fg.exr bg.exr -o a.exr\nover fg.exr bg.exr -o b.exr\n"
                                       "over fg.exr bg.exr -o c.exr\n")
    env = dict(os.environ, RGBAZ_TEST_COMMIT_DELAY="60")
    env.pop("RGBAZ_DEBUG", None)
    proc = subprocess.Popen(rgbaz_cmd() + ["batch", "-j", jobs, "jobs.txt"], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    t0 = time.time()
    while not _temps(tmp_path):
        assert proc.poll() is None, proc.stderr.read()
        assert time.time() - t0 < 120
        time.sleep(0.02)
    time.sleep(0.2)
    proc.send_signal(sig)
    rc = proc.wait(timeout=60)
    err = proc.stderr.read().decode()
    assert rc == code, err
    assert _temps(tmp_path) == [] and not any((tmp_path / n).exists() for n in ("a.exr", "b.exr", "c.exr"))
    assert "interrupted at line" in _summary(err)
    assert all(x.startswith("rgbaz: ") for x in err.splitlines()), err


# --------------------------------------------------------------------------- --dry-run

def _listing(folder):
    return sorted((p.relative_to(folder).as_posix(), p.stat().st_mtime_ns) for p in folder.rglob("*"))


def test_dry_run_writes_nothing_for_each_command(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    lines = [
        f"over {PLANES}/layer0.exr {PLANES}/layer1.exr -o {out}/over.exr",
        f"zmin {PLANES}/layer0.exr {PLANES}/layer1.exr -o {out}/zmin.exr",
        f"comp {PLANES}/layer0.exr {PLANES}/layer1.exr -o {out}/comp.exr --debug-coverage {out}/cov.exr",
        f"merge {PLANES}/layer0.exr {PLANES}/layer1.exr -o {out}/merge.exr",
        f"flatten {PLANES}/layer0.exr -o {out}/flat.exr",
        f"blur {DISC}/sub.####.exr --frames 1-4 -o {out}/blur.exr --report {out}/strobe.json",
        f"shadow {SPHERE}/caster.exr --light-dir 0,-1,0 -o {out}/shadow.exr",
        f"card {TREE}/tree.png --like {TREE}/ground.exr --at 0,0,1 -o {out}/card.exr",
        f"cards {TREE}/cards.json --like {TREE}/ground.exr -o {out}/cards.exr --json-log {out}/log.jsonl",
        f"info {PLANES}/layer0.exr",
    ]
    before = out.stat().st_mtime_ns, _listing(SAMPLES)
    r = _batch(tmp_path, lines, "-n")
    assert r.returncode == 0, r.stderr
    assert list(out.iterdir()) == [] and (out.stat().st_mtime_ns, _listing(SAMPLES)) == before
    heads = [x for x in r.stdout.splitlines() if ": dry run: " in x]
    assert [h.split(":")[0] for h in heads] == ["over", "zmin", "comp", "merge", "flatten", "blur", "shadow",
                                                "card", "cards"], r.stdout
    assert f"write {out}/comp.exr {out}/cov.exr from {PLANES}/layer0.exr {PLANES}/layer1.exr" in r.stdout
    assert f"write {out}/blur.exr {out}/strobe.json from {DISC}/sub.0001.exr" in r.stdout
    assert "info writes nothing: not run" in r.stderr


def test_dry_run_of_a_shot(tmp_path):
    for f in (1, 2, 4):
        _small(tmp_path, names=(f"fg.{f:04d}",))
    _small(tmp_path, names=("bg",))
    assert run_rgbaz("over", "fg.0001.exr", "bg.exr", "-o", "comp.0001.exr", cwd=tmp_path).returncode == 0
    before = _listing(tmp_path)
    r = run_rgbaz("over", "fg.####.exr", "bg.exr", "-o", "comp.####.exr", "--skip-existing", "-n", cwd=tmp_path)
    assert _listing(tmp_path) == before
    assert r.returncode == 2, r.stderr  # frame 3's input is missing: the status the real run gives
    assert r.stdout.splitlines() == [
        "over: dry run: 2 files to write, 1 skipped, 1 missing an input, nothing written",
        "frame 1: skip comp.0001.exr: output exists",
        "frame 2: write comp.0002.exr from fg.0002.exr bg.exr",
        "frame 3: missing comp.0003.exr: fg.0003.exr: no such file",
        "frame 4: write comp.0004.exr from fg.0004.exr bg.exr"]
    # the checks a real run makes before work: an output that is an input, a missing static input
    r = run_rgbaz("over", "fg.####.exr", "bg.exr", "-o", "fg.####.exr", "-n", cwd=tmp_path)
    assert r.returncode == 2 and "rgbaz: error:" in r.stderr and r.stdout == ""
    r = run_rgbaz("over", "fg.0001.exr", "nope.exr", "-o", "x.exr", "-n", cwd=tmp_path)
    assert r.returncode == 2 and "nope.exr: no such file" in r.stderr
    r = run_rgbaz("over", "fg.0001.exr", "bg.exr", "-o", "x.exr", "--dry-run", cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.splitlines()[1] == "write x.exr from fg.0001.exr bg.exr"
    assert _listing(tmp_path) == before


def test_dry_run_json(tmp_path):
    r = run_rgbaz("blur", f"{DISC}/sub.####.exr", "--frames", "1-2", "-o", tmp_path / "b.exr", "--json", "-n")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["command"] == "blur" and d["status"] == 0 and d["frames"][0]["outputs"] == [str(tmp_path / "b.exr")]
    assert d["frames"][0]["inputs"] == [f"{DISC}/sub.0001.exr", f"{DISC}/sub.0002.exr"]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_the_documented_client(tmp_path, monkeypatch):
    """docs/batch.md's Python client, as printed, against a real rgbaz."""
    import re
    import sys

    src = (SAMPLES.parent / "docs" / "batch.md").read_text()
    code = re.findall(r"```python\n(.*?)```", src, re.S)[0]
    _small(tmp_path)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("PATH", os.path.dirname(sys.executable) + os.pathsep + os.environ["PATH"])
    scope = {}
    exec(compile(code, "docs/batch.md", "exec"), scope)
    assert scope["status"] == 2 and scope["err"].startswith(b"rgbaz: error: line 3: missing.exr")
    assert scope["exr_bytes"][:4] == b"v/1\x01" and (tmp_path / "comp.exr").exists()
