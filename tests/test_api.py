"""Issue 24 part 1: the public Python API (``import rgbaz``; docs/api.md).

Every operation from paths and from layers, ``Layer.from_arrays``, the errors a script meets (a bare
array is a UsageError, never an AttributeError), a script writing the command line's bytes (less the
``rgbaz:commandLine`` attribute, which records a command line), the shot runner, logging records and
the lazy import.
"""
from __future__ import annotations

import logging
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import rgbaz
from conftest import cli, exr_content, run_rgbaz

SAMPLES = Path(__file__).resolve().parents[1] / "sample_layers"


def _pair(tmp_path, half=True, size=8):
    """Two layers with Z, ``fg`` half covering, ``bg`` opaque behind it, written as files."""
    rng = np.random.default_rng(7)
    dt = np.float16 if half else np.float32
    fg = rng.random((size, size, 4)).astype(np.float32) * 0.8
    fg[..., :3] *= fg[..., 3:]
    bg = rng.random((size, size, 4)).astype(np.float32)
    bg[..., 3] = 1
    zf = (rng.random((size, size)) + 1).astype(np.float32)
    zb = (rng.random((size, size)) + 1.5).astype(np.float32)
    a = rgbaz.Layer.from_arrays(fg.astype(dt), z=zf)
    b = rgbaz.Layer.from_arrays(bg.astype(dt), z=zb, window=(2, 1, size + 1, size), display_window=(0, 0, 11, 11))
    pa, pb = tmp_path / "fg.exr", tmp_path / "bg.exr"
    rgbaz.write(a, pa)
    rgbaz.write(b, pb)
    return pa, pb


def _same_pixels(x, y):
    assert x.data_window == y.data_window and x.display_window == y.display_window
    np.testing.assert_array_equal(x.rgba, y.rgba)
    if x.z is None:
        assert y.z is None
    else:
        np.testing.assert_array_equal(x.z, y.z)


# --------------------------------------------------------------------------- the package's face

def test_all_names_resolve_and_are_documented():
    assert set(rgbaz.__all__) == {"__version__", *rgbaz._EXPORTS}
    for name in rgbaz.__all__:
        obj = getattr(rgbaz, name)
        assert obj is not None
        if callable(obj) and not isinstance(obj, type) and name != "LayerLike":
            assert obj.__doc__ and len(obj.__doc__) > 40, name
    assert set(rgbaz.__all__) <= set(dir(rgbaz))
    with pytest.raises(AttributeError):
        rgbaz.no_such_thing  # noqa: B018


def test_py_typed_is_package_data():
    import tomllib

    root = Path(rgbaz.__file__).parent
    assert (root / "py.typed").exists()
    doc = tomllib.loads((root.parent / "pyproject.toml").read_text())
    assert "py.typed" in doc["tool"]["setuptools"]["package-data"]["rgbaz"]


def test_import_is_lazy():
    """``import rgbaz`` and touching a name import no numpy or numba; calling an operation does."""
    code = ("import sys, rgbaz\n"
            "assert 'numpy' not in sys.modules, 'numpy at import'\n"
            "rgbaz.over, rgbaz.run_shot, rgbaz.UsageError, rgbaz.InputError\n"
            "assert 'numpy' not in sys.modules and 'numba' not in sys.modules, 'numpy on touching a name'\n"
            "rgbaz.Layer\n"
            "assert 'numpy' in sys.modules and 'numba' not in sys.modules\n"
            "print('ok')\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr


# --------------------------------------------------------------------------- layers from arrays

def test_from_arrays_round_trip(tmp_path):
    rgba = np.random.default_rng(1).random((3, 5, 4)).astype(np.float16)
    z = np.arange(15, dtype=np.float64).reshape(3, 5) + 1
    layer = rgbaz.Layer.from_arrays(rgba, z=z, window=rgbaz.Window(10, 20, 14, 22), display_window=(0, 0, 63, 63))
    assert layer.rgba.dtype == np.float16 and layer.z.dtype == np.float32
    rgbaz.write(layer, tmp_path / "a.exr")
    back = rgbaz.read(tmp_path / "a.exr")
    assert isinstance(back, rgbaz.Layer)
    _same_pixels(layer, back)
    assert back.channel_types == {"R": "half", "G": "half", "B": "half", "A": "half", "Z": "float"}
    opaque = rgbaz.Layer.from_arrays(np.zeros((2, 2, 3)))
    assert opaque.rgba.dtype == np.float32 and (opaque.rgba[..., 3] == 1).all() and opaque.z is None


@pytest.mark.parametrize("call, says", [
    (lambda: rgbaz.Layer.from_arrays(np.zeros((2, 2, 5))), "(H, W, 4)"),
    (lambda: rgbaz.Layer.from_arrays(np.zeros((2, 2, 4)), z=np.zeros((3, 2))), "z must be an (H, W) array"),
    (lambda: rgbaz.Layer.from_arrays(np.zeros((2, 2, 4)), window=(0, 0, 2, 2)), "the arrays are 2x2"),
    (lambda: rgbaz.Layer.from_arrays(np.zeros((2, 2, 4)), window="0,0,1,1"), "window must be"),
    (lambda: rgbaz.Layer.from_arrays(np.array([[["a"] * 4]])), "must hold numbers"),
    (lambda: rgbaz.Layer.from_arrays(np.zeros((1, 1, 4)), display_window=(0, 0, -1, -1)), "is empty"),
    (lambda: rgbaz.Layer.from_arrays(np.zeros((1, 1, 4)), channel_types={"R": "double"}), "half, float or uint"),
])
def test_from_arrays_refuses_what_does_not_fit(call, says):
    with pytest.raises(rgbaz.UsageError) as e:
        call()
    assert says in str(e.value)


@pytest.mark.parametrize("op", ["over", "zmin", "comp", "merge"])
def test_a_bare_array_is_a_usage_error(op):
    layer = rgbaz.Layer.from_arrays(np.zeros((1, 1, 4), np.float32), z=np.ones((1, 1)))
    with pytest.raises(rgbaz.UsageError, match="numpy array, not a layer.*from_arrays"):
        getattr(rgbaz, op)([layer, np.zeros((1, 1, 4))])
    with pytest.raises(rgbaz.UsageError, match="got int"):
        getattr(rgbaz, op)([layer, 3])
    with pytest.raises(rgbaz.UsageError, match="list of layers"):
        getattr(rgbaz, op)("a.exr")
    for op1 in (rgbaz.flatten, rgbaz.info, rgbaz.read):
        with pytest.raises(rgbaz.UsageError):
            op1(np.zeros((1, 1, 4)))


# --------------------------------------------------------------------------- each operation, paths and layers

def test_flat_operations_from_paths_and_layers(tmp_path):
    pa, pb = _pair(tmp_path)
    a, b = rgbaz.read(pa), rgbaz.read(str(pb))
    for op in (rgbaz.over, rgbaz.zmin, rgbaz.comp):
        from_paths, from_layers, mixed = op([pa, pb]), op([a, b]), op([a, str(pb)])
        _same_pixels(from_paths, from_layers)
        _same_pixels(from_paths, mixed)
    out, coverage = rgbaz.comp([a, b], with_coverage=True)
    _same_pixels(out, rgbaz.comp([a, b]))
    moved = rgbaz.over([a, b], offsets={0: (3, 2)})
    assert moved.data_window == rgbaz.Window(2, 1, 10, 9)
    with pytest.raises(rgbaz.InputError, match="no Z"):
        rgbaz.zmin([pa, _no_z(tmp_path)])


def _no_z(tmp_path):
    p = tmp_path / "noz.exr"
    rgbaz.write(rgbaz.Layer.from_arrays(np.zeros((1, 1, 4), np.float32)), p)
    return p


def test_deep_operations_from_paths_and_layers(tmp_path):
    pa, pb = _pair(tmp_path, half=False)
    deep = rgbaz.merge([pa, pb])
    assert isinstance(deep, rgbaz.DeepLayer) and deep.tidy
    rgbaz.write(deep, tmp_path / "deep.exr")
    back = rgbaz.read(tmp_path / "deep.exr")
    assert isinstance(back, rgbaz.DeepLayer) and back.total_samples == deep.total_samples
    flat_of_file, flat_of_layer = rgbaz.flatten(tmp_path / "deep.exr"), rgbaz.flatten(deep)
    _same_pixels(flat_of_file, flat_of_layer)
    # deep input to comp: merged and flattened, as the command line does
    _same_pixels(rgbaz.comp([tmp_path / "deep.exr"]), flat_of_layer)
    _same_pixels(rgbaz.flatten(rgbaz.merge([back, pa])), rgbaz.flatten(rgbaz.merge([tmp_path / "deep.exr", pa])))
    with pytest.raises(rgbaz.InputError, match="merge input 0: has no Z"):
        rgbaz.merge([rgbaz.Layer.from_arrays(np.zeros((1, 1, 4)))])
    with pytest.raises(rgbaz.InputError, match="noz.exr: has no Z"):
        rgbaz.merge([pa, _no_z(tmp_path)])


def test_diff_and_info(tmp_path):
    pa, pb = _pair(tmp_path)
    same = rgbaz.diff(pa, pa)
    assert same["differing_pixels"] == 0 and same["max_rmse"] == 0
    by_path, by_layer = rgbaz.diff(pa, pb), rgbaz.diff(rgbaz.read(pa), rgbaz.read(pb))
    assert by_path["channels"] == by_layer["channels"] and by_path["differing_pixels"] > 0
    assert rgbaz.diff(pa, pb, mask=pa)["pixels"] == rgbaz.diff(rgbaz.read(pa), pb, mask=rgbaz.read(pa))["pixels"]
    desc = rgbaz.info(pa)
    assert desc["parts"][0]["data_window"] == [0, 0, 7, 7] and not desc["deep"]


def test_blur_and_vector_blur():
    disc = SAMPLES / "moving_disc"
    subs = sorted(disc.glob("sub.*.exr"))
    out = rgbaz.blur(subs, shutter_angle=180)
    assert isinstance(out, rgbaz.Layer) and out.rgba.shape[2] == 4
    with pytest.raises(rgbaz.UsageError, match="file name"):
        rgbaz.blur([rgbaz.read(subs[0])])
    with pytest.raises(rgbaz.UsageError, match="times"):
        rgbaz.blur(subs, times=[0.0])
    from_file = rgbaz.vector_blur(disc / "frame.exr", samples=8)
    frame = rgbaz.read(disc / "frame.exr", extra=("motion.u", "motion.v"))
    from_layer = rgbaz.vector_blur(frame, u=frame.extra["motion.u"], v=frame.extra["motion.v"], samples=8)
    np.testing.assert_array_equal(from_file.rgba, from_layer.rgba)
    with pytest.raises(rgbaz.UsageError, match="u and v"):
        rgbaz.vector_blur(frame)


def test_shadow_and_cards():
    sphere = SAMPLES / "shadow_sphere"
    from_path = rgbaz.shadow([sphere / "caster.exr"], light_dir=(0, -1, 0))
    from_layer = rgbaz.shadow([rgbaz.read(sphere / "caster.exr")], light_dir=(0, -1, 0))
    _same_pixels(from_path, from_layer)
    assert from_path.rgba[..., 3].max() > 0
    with pytest.raises(rgbaz.UsageError, match="opacity"):
        rgbaz.shadow([sphere / "caster.exr"], opacity=2)
    with pytest.raises(rgbaz.UsageError, match="unexpected keyword"):
        rgbaz.shadow([sphere / "caster.exr"], light_direction=(0, -1, 0))
    tree = SAMPLES / "card_tree"
    one = rgbaz.card(tree / "tree.png", like=tree / "ground.exr", at=(0.15, -0.1, 0.6), size=(1.3, None),
                     anchor="bottom", facing="cylindrical", quality="draft")
    listed = rgbaz.cards(tree / "cards.json", like=tree / "ground.exr", quality="draft")
    np.testing.assert_array_equal(one.rgba, listed.rgba)
    entries = rgbaz.cards([dict(image=str(tree / "tree.png"), at=[0.15, -0.1, 0.6], size=[1.3], anchor="bottom",
                                facing="cylindrical")], like=tree / "ground.exr", quality="draft")
    np.testing.assert_array_equal(one.rgba, entries.rgba)
    deep = rgbaz.card(tree / "tree.png", like=tree / "ground.exr", at=(0.15, -0.1, 0.6), deep=True, quality="draft")
    assert isinstance(deep, rgbaz.DeepLayer)


# --------------------------------------------------------------------------- the command line's bytes

def _cli(*args):
    proc = run_rgbaz(*map(str, args))
    assert proc.returncode == 0, proc.stderr
    return proc


def test_a_script_writes_the_command_lines_bytes(tmp_path):
    pa, pb = _pair(tmp_path)
    _cli("over", pa, pb, "-o", tmp_path / "cli_over.exr")
    rgbaz.write(rgbaz.over([pa, pb]), tmp_path / "api_over.exr")
    assert exr_content(tmp_path / "cli_over.exr") == exr_content(tmp_path / "api_over.exr")
    # with the command line's own rgbaz:commandLine, every byte
    from rgbaz.io import read_attributes

    line = read_attributes(str(tmp_path / "cli_over.exr"))["rgbaz:commandLine"]
    rgbaz.write(rgbaz.over([pa, pb]), tmp_path / "api_over2.exr", command_line=line)
    assert (tmp_path / "cli_over.exr").read_bytes() == (tmp_path / "api_over2.exr").read_bytes()

    _cli("comp", pa, pb, "--metadata-from", "1", "-o", tmp_path / "cli_comp.exr")
    rgbaz.write(rgbaz.comp([pa, pb]), tmp_path / "api_comp.exr", metadata_from=pb)
    assert exr_content(tmp_path / "cli_comp.exr") == exr_content(tmp_path / "api_comp.exr")

    _cli("merge", pa, pb, "-o", tmp_path / "cli_deep.exr")
    _cli("flatten", tmp_path / "cli_deep.exr", "-o", tmp_path / "cli_flat.exr")
    deep = rgbaz.merge([pa, pb])
    rgbaz.write(deep, tmp_path / "api_deep.exr")
    rgbaz.write(rgbaz.flatten(tmp_path / "api_deep.exr"), tmp_path / "api_flat.exr")
    assert exr_content(tmp_path / "cli_deep.exr") == exr_content(tmp_path / "api_deep.exr")
    assert exr_content(tmp_path / "cli_flat.exr") == exr_content(tmp_path / "api_flat.exr")

    import json

    from rgbaz.ops.metrics import json_ready

    proc = run_rgbaz("diff", pa, pb, "--json")  # a FAILURE (exit 1) by idiff's limits, the report printed
    assert proc.returncode == 1, proc.stderr
    cli = json.loads(proc.stdout)
    api = rgbaz.diff(pa, pb)
    for key in ("channels", "differing_pixels", "max_rmse", "window", "notes", "status", "reason", "limits"):
        assert json.loads(json.dumps(json_ready(api)[key], allow_nan=False)) == cli[key], key


# --------------------------------------------------------------------------- shots

def test_run_shot_over_a_frame_range(tmp_path):
    pa, pb = _pair(tmp_path)
    for f in (1001, 1002, 1003):
        shutil.copy(pa, tmp_path / f"fg.{f}.exr")
    result = rgbaz.run_shot("over", [tmp_path / "fg.####.exr", pb], tmp_path / "out.####.exr", frames="1001-1003")
    assert result.ok and result.status == 0
    assert [(o.frame, o.status) for o in result.outcomes] == [(1001, "done"), (1002, "done"), (1003, "done")]
    rgbaz.write(rgbaz.over([pa, pb]), tmp_path / "one.exr")
    assert exr_content(tmp_path / "out.1002.exr") == exr_content(tmp_path / "one.exr")
    missing = rgbaz.run_shot("over", [tmp_path / "fg.####.exr", pb], tmp_path / "o2.####.exr", frames="1002-1004")
    assert missing.status == 2 and [o.status for o in missing.outcomes] == ["done", "done", "missing"]
    # a plain run (no pattern) is one frame; its diff report is the outcome's stdout
    d = rgbaz.run_shot("diff", [pa, pa])
    assert d.status == 0 and '"differing_pixels"' in d.outcomes[0].stdout[0]
    failed = rgbaz.run_shot("diff", [tmp_path / "fg.####.exr", pb], frames="1001-1002", fail=0.0)
    assert failed.status == 1 and {o.status for o in failed.outcomes} == {"failed"}


def test_the_batch_script_of_docs_api_md_runs(tmp_path, monkeypatch, capsys):
    text = (Path(__file__).resolve().parents[1] / "docs" / "api.md").read_text()
    script = text.split("## A batch script", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    pa, pb = _pair(tmp_path, half=False)
    for f in (1001, 1002, 1003):
        shutil.copy(pa, tmp_path / f"fg.{f}.exr")
    shutil.copy(pb, tmp_path / "ref.exr")
    rgbaz.write(rgbaz.merge([pa]), tmp_path / "chars.deep.exr")
    rgbaz.write(rgbaz.merge([pb]), tmp_path / "env.deep.exr")
    monkeypatch.chdir(tmp_path)
    exec(compile(script, "docs/api.md", "exec"), {"__name__": "__main__"})
    out = capsys.readouterr().out
    assert "1001 done" in out and '"1003"' in out
    for name in ("chars", "env"):
        assert isinstance(rgbaz.read(tmp_path / f"{name}.held.exr"), rgbaz.Layer)
    # the element in front keeps its colour where it is alone; the one behind is held out by it
    chars, env = rgbaz.read(tmp_path / "chars.held.exr"), rgbaz.read(tmp_path / "env.held.exr")
    assert chars.rgba[..., :3].sum() > 0 and env.rgba[..., :3].sum() < rgbaz.read(pb).rgba[..., :3].sum()


# --------------------------------------------------------------------------- messages through logging

def test_warnings_are_logging_records(tmp_path, caplog):
    big = rgbaz.Layer.from_arrays(np.full((1, 1, 4), 60000, np.float16))
    with caplog.at_level(logging.INFO, logger="rgbaz"):
        out = rgbaz.over([big, big])
    assert out.rgba.dtype == np.float32  # computed again in float
    records = [(r.name, r.levelname, r.getMessage()) for r in caplog.records]
    assert ("rgbaz", "WARNING", "over: R, G, B, A exceed the half range (65504) in the result; computed and "
            "written as float instead of inf") in records
    pa, pb = _pair(tmp_path)
    caplog.clear()
    with caplog.at_level(logging.DEBUG, logger="rgbaz"):
        rgbaz.merge([pa, pb])
    assert any(r.levelname == "INFO" and r.getMessage().startswith("merge: 2 input(s)") for r in caplog.records)


def test_the_command_line_prints_logged_warnings_as_one_line(tmp_path):
    """A warning the library logs without a callback (a half write that overflows) is the CLI's one line."""
    p = tmp_path / "big.exr"
    rgbaz.write(rgbaz.Layer.from_arrays(np.full((1, 1, 4), 1e6, np.float32)), p)
    proc = run_rgbaz("over", str(p), "--half", "-o", str(tmp_path / "o.exr"))
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert lines and all(line.startswith("rgbaz: warning: ") for line in lines), proc.stderr
    assert any("exceed the half range" in line for line in lines)
    quiet = run_rgbaz("over", str(p), "--half", "-q", "-o", str(tmp_path / "o2.exr"))
    assert quiet.returncode == 0 and quiet.stderr == ""


def test_run_shot_blur_and_shadow_are_the_command_line(tmp_path, capsys):
    subs = sorted((SAMPLES / "moving_disc").glob("sub.*.exr"))[:4]
    for f in (1, 2):
        for k, s in enumerate(subs):
            shutil.copy(s, tmp_path / f"sub.{f:04d}.{k:02d}.exr")
    blur = rgbaz.run_shot("blur", [tmp_path / "sub.####.@@.exr"], tmp_path / "api.####.exr", frames="1-2",
                          shutter_angle=180)
    assert blur.ok and [o.status for o in blur.outcomes] == ["done", "done"]
    assert cli(capsys, "blur", tmp_path / "sub.####.@@.exr", "--frames", "1-2", "--shutter-angle", "180",
               "-o", tmp_path / "cli.####.exr")[0] == 0
    assert exr_content(tmp_path / "api.0002.exr") == exr_content(tmp_path / "cli.0002.exr")
    caster = SAMPLES / "shadow_sphere" / "caster.exr"
    for f in (1, 2):
        shutil.copy(caster, tmp_path / f"caster.{f:04d}.exr")
    from rgbaz.ops.shadow import ShadowOptions

    shadow = rgbaz.run_shot("shadow", [tmp_path / "caster.####.exr"], tmp_path / "sh.####.exr",
                            shadow_options=ShadowOptions(light_dir=(0, -1, 0)))
    assert shadow.ok and len(shadow.outcomes) == 2
    assert cli(capsys, "shadow", tmp_path / "caster.####.exr", "--light-dir", "0,-1,0",
               "-o", tmp_path / "shcli.####.exr")[0] == 0
    assert exr_content(tmp_path / "sh.0001.exr") == exr_content(tmp_path / "shcli.0001.exr")
    with pytest.raises(rgbaz.UsageError, match="opacity"):
        rgbaz.run_shot("shadow", [tmp_path / "caster.####.exr"], tmp_path / "x.####.exr",
                       shadow_options=ShadowOptions(opacity=3))
