"""The command-line I/O contract: stdin/stdout, --no-clobber, atomic writes, write failures."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import SAMPLES, exr_images, rgbaz_cmd, run_rgbaz
from rgbaz.core.errors import InputError, WorkError
from rgbaz.io import is_preview_path, read_layer, write_layer

A = SAMPLES / "silhouettes" / "layer0.exr"
B = SAMPLES / "silhouettes" / "layer1.exr"


def _pixels(path):
    layer = read_layer(str(path))
    return layer.data_window, layer.rgba.astype(np.float32), layer.z


def _same(p, q):
    wa, ca, za = _pixels(p)
    wb, cb, zb = _pixels(q)
    assert wa == wb
    np.testing.assert_array_equal(ca, cb)
    np.testing.assert_array_equal(za, zb)


def _leftovers(folder):
    return [n for n in os.listdir(folder) if n.startswith(".rgbaz-")]


def test_stdout_output_equals_file_output(tmp_path):
    ref = tmp_path / "ref.exr"
    assert run_rgbaz("over", A, B, "-o", ref).returncode == 0
    proc = subprocess.run(rgbaz_cmd() + ["over", str(A), str(B), "-o", "-"], capture_output=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout[:4] == b"\x76\x2f\x31\x01"
    out = tmp_path / "piped.exr"
    out.write_bytes(proc.stdout)
    _same(ref, out)


def test_stdin_input_and_pipeline(tmp_path):
    ref = tmp_path / "ref.exr"
    assert run_rgbaz("over", A, B, "-o", ref).returncode == 0
    out = tmp_path / "from_stdin.exr"
    with open(A, "rb") as fh:
        proc = subprocess.run(rgbaz_cmd() + ["over", "-", str(B), "-o", str(out)], stdin=fh,
                              capture_output=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    _same(ref, out)
    # over ... -o - | info -
    first = subprocess.Popen(rgbaz_cmd() + ["over", str(A), str(B), "-o", "-"], stdout=subprocess.PIPE)
    second = subprocess.run(rgbaz_cmd() + ["info", "-", "--json"], stdin=first.stdout, capture_output=True,
                            timeout=120, text=True)
    first.stdout.close()
    assert first.wait(timeout=120) == 0
    assert second.returncode == 0, second.stderr
    assert '"files"' in second.stdout


def test_no_clobber_refuses_and_keeps_the_file(tmp_path):
    out = tmp_path / "out.exr"
    out.write_bytes(b"precious")
    proc = run_rgbaz("over", A, B, "-o", out, "--no-clobber")
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("rgbaz: error: ") and "no-clobber" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert out.read_bytes() == b"precious"
    assert _leftovers(tmp_path) == []
    # without the flag it overwrites, like oiiotool
    assert run_rgbaz("over", A, B, "-o", out).returncode == 0
    assert out.read_bytes()[:4] == b"\x76\x2f\x31\x01"


def test_missing_output_folder_is_bad_usage(tmp_path):
    proc = run_rgbaz("over", A, B, "-o", tmp_path / "nope" / "out.exr")
    assert proc.returncode == 2  # issue 21: said before any work (rgbaz does not create folders)
    assert len(proc.stderr.strip().splitlines()) == 1 and "the folder" in proc.stderr and "nope" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    out = tmp_path / "out.exr"
    out.write_bytes(b"old frame")
    layer = read_layer(str(A))

    import OpenEXR

    class Exploding:
        def __init__(self, *a, **k):
            pass

        def write(self, path):
            with open(path, "wb") as fh:
                fh.write(b"half a frame")  # a partial file, as a killed writer leaves it
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(OpenEXR, "File", Exploding)
    with pytest.raises(WorkError):
        # PIZ: a compression the bindings encode (rgbaz's own encoder: tests/test_exr_encoder.py)
        write_layer(layer, str(out), compression="piz")
    assert out.read_bytes() == b"old frame"
    assert _leftovers(tmp_path) == []


def test_successful_write_leaves_no_temporary(tmp_path):
    out = tmp_path / "out.exr"
    write_layer(read_layer(str(A)), str(out))
    assert out.exists() and _leftovers(tmp_path) == []
    assert is_preview_path("x.png") and not is_preview_path("-")


# --------------------------------------------------------------------------- reading without OpenImageIO

def _layer_bytes(layer):
    """Everything a read layer holds, as comparable values (arrays by their bits)."""
    def bits(a):
        return None if a is None else (a.dtype.str, a.shape, np.ascontiguousarray(a).tobytes())
    return (bits(layer.rgba), bits(layer.z), bits(layer.zback), bits(layer.alpha_rgb), layer.data_window,
            layer.display_window, dict(layer.channel_types), {k: bits(v) for k, v in layer.extra.items()},
            repr(sorted(layer.attributes.items())), layer.name)


def test_direct_read_is_the_openimageio_read(monkeypatch):
    """A single-part scan-line file is read without OpenImageIO (start-up): such real files read with
    OpenImageIO's opening forbidden (all but those whose wanted channels are a small part of the file)
    and give the same layer, bit for bit, as the OpenImageIO path."""
    from rgbaz.io import exr as X
    from rgbaz.io.validate import check_file

    files = sorted(p for p in exr_images().rglob("*.exr") if "Damaged" not in p.parts)
    direct = []
    for path in files:
        try:
            parts = check_file(str(path))
        except Exception:  # noqa: BLE001 - files rgbaz refuses are the damaged tests' business
            continue
        choice = X._direct_choice(parts, None)
        if choice is not None and not choice.spec.deep:
            direct.append(str(path))
    assert len(direct) >= 10, direct

    class Opened(Exception):
        pass

    def forbidden(*a, **k):
        raise Opened

    served = 0
    for path in direct:
        with monkeypatch.context() as m:
            m.setattr(X, "_direct_choice", lambda parts, name: None)
            want = X.read_layer(path)
        with monkeypatch.context() as m:
            m.setattr(X, "_open", forbidden)
            try:
                got = X.read_layer(path)
            except Opened:  # the wanted channels are a small part of the file: decoded by OpenImageIO
                got = None
        if got is not None:
            served += 1
            assert _layer_bytes(got) == _layer_bytes(want), path
        assert _layer_bytes(X.read_layer(path)) == _layer_bytes(want), path
    assert served >= 0.75 * len(direct), (served, len(direct))


def test_what_the_direct_read_cannot_serve_goes_through_openimageio(monkeypatch, tmp_path):
    """A NAME, several parts, tiles or a partial channel read open OpenImageIO; a bad input's message is
    OpenImageIO's path's (channels in its order)."""
    from rgbaz.io import exr as X

    opened = []
    real_open = X._open

    def spy(path, parts=None):
        opened.append(path)
        return real_open(path, parts)

    monkeypatch.setattr(X, "_open", spy)
    plain = str(SAMPLES / "sphere_plane" / "layer0.exr")
    X.read_layer(plain)
    assert opened == []
    X.read_layer(plain, colour=False)  # depth only: a partial read
    assert opened == [plain]
    tiled = tmp_path / "tiled.exr"
    layer = X.read_layer(plain)
    write_layer(layer, str(tiled), tile=(16, 16))
    X.read_layer(str(tiled))
    assert opened[-1] == str(tiled)
    with pytest.raises(InputError, match=r"has no Z channel.*\(have: R, G, B, A\)"):
        nz = tmp_path / "noz.exr"
        write_layer(type(layer)(rgba=layer.rgba, z=None, data_window=layer.data_window,
                                display_window=layer.display_window), str(nz))
        X.read_layer(str(nz), require_z=True)
    try:
        multi = exr_images("Beachball", "multipart.0001.exr")
    except pytest.skip.Exception:
        return
    X.read_layer(f"{multi}:left")
    assert opened[-1] == str(multi)


def test_a_flat_command_does_not_import_openimageio(tmp_path):
    check = ("import sys\nfrom rgbaz.cli.main import main\ntry:\n    main(sys.argv[1:])\n"
             "except SystemExit as e:\n    code = e.code\nprint('OpenImageIO' in sys.modules, file=sys.stderr)")
    layers = [str(SAMPLES / "sphere_plane" / f"layer{k}.exr") for k in (0, 1)]
    out = tmp_path / "o.exr"
    p = subprocess.run([sys.executable, "-c", check, "over", *layers, "-o", str(out)], capture_output=True,
                       text=True, timeout=120)
    assert p.stderr.strip().splitlines()[-1] == "False", p.stderr
    assert out.exists()
