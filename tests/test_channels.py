"""The channel plan both readers share (rgbaz.io.channels), and the direction of the io imports.

A flat file and a deep file holding the same channels must give the same
colour: the rules (Y means grey, no A means opaque, missing colour is 0)
are written once and exercised here through both readers.
"""
from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

OpenEXR = pytest.importorskip("OpenEXR")

from rgbaz.core.errors import InputError  # noqa: E402
from rgbaz.io import plan_channels, read, read_deep, read_layer  # noqa: E402

RGBAZ = Path(__file__).resolve().parent.parent / "rgbaz"


def _box(x0, y0, x1, y1):
    return (np.array([x0, y0], np.int32), np.array([x1, y1], np.int32))


def _files(tmp_path, channels: dict, h=3, w=4, seed=1):
    """The same pixels as a flat file and as a deep file with one sample per pixel.

    ``channels`` maps a channel name to its dtype; returns the two paths and
    the values written (name -> (H, W) array).
    """
    rng = np.random.default_rng(seed)
    values = {}
    for name, dt in channels.items():
        lo = 1.0 if name == "Z" else 0.0
        values[name] = rng.uniform(lo, lo + 1.0, (h, w)).astype(dt)
    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "dataWindow": _box(0, 0, w - 1, h - 1),
           "displayWindow": _box(0, 0, w - 1, h - 1)}
    flat, deep = tmp_path / "flat.exr", tmp_path / "deep.exr"
    OpenEXR.File({**hdr, "type": OpenEXR.scanlineimage}, dict(values)).write(str(flat))
    deep_values = {}
    for name, v in values.items():
        per_pixel = np.empty((h, w), dtype=object)
        for y in range(h):
            for x in range(w):
                per_pixel[y, x] = v[y, x:x + 1].copy()
        deep_values[name] = per_pixel
    OpenEXR.File({**hdr, "compression": OpenEXR.ZIPS_COMPRESSION, "type": OpenEXR.deepscanline},
                 deep_values).write(str(deep))
    return flat, deep, values


def test_grey_with_alpha_reads_as_grey_in_both_readers(tmp_path):
    """Y + A (a luminance-alpha image): R = G = B = Y and A from A, flat and deep alike."""
    flat, deep, v = _files(tmp_path, {"Y": np.float16, "A": np.float16, "Z": np.float32})
    layer = read_layer(str(flat))
    for k in range(3):
        np.testing.assert_array_equal(layer.rgba[..., k], v["Y"])
    np.testing.assert_array_equal(layer.rgba[..., 3], v["A"])
    assert layer.channel_types["R"] == layer.channel_types["A"] == "half" and "Y" not in layer.channel_types
    d = read_deep(str(deep))
    np.testing.assert_array_equal(d.rgba.reshape(layer.rgba.shape), layer.rgba.astype(np.float32))
    assert d.channel_types == {c: layer.channel_types[c] for c in d.channel_types}


@pytest.mark.parametrize("channels", [
    {"R": np.float16, "G": np.float16, "B": np.float16, "Z": np.float32},  # no A: opaque
    {"Y": np.float32, "Z": np.float32},                                      # grey, opaque
    {"G": np.float16, "A": np.float16, "Z": np.float32},                     # missing R, B are 0
    {"A": np.float16, "Z": np.float32},                                      # a matte: no colour, not opaque
])
def test_flat_and_deep_readers_agree(tmp_path, channels):
    flat, deep, v = _files(tmp_path, channels)
    layer = read(str(flat))
    d = read(str(deep))
    np.testing.assert_array_equal(d.rgba.reshape(layer.rgba.shape), layer.rgba.astype(np.float32))
    np.testing.assert_array_equal(d.z.reshape(layer.z.shape), layer.z)
    assert d.channel_types == {c: layer.channel_types[c] for c in d.channel_types}
    colour = any(c in channels for c in "RGBY")
    assert (layer.rgba[..., 3] == 1).all() == (colour and "A" not in channels)


def test_plan_rules():
    p = plan_channels(["B", "G", "R", "Y", "Z"], ["half", "half", "half", "float", "float"])
    assert not p.grey and "Y" not in p.sources and p.opaque  # Y is not read when there is colour
    assert p.channel_types == {"B": "half", "G": "half", "R": "half", "Z": "float", "A": "half"}
    p = plan_channels(["B", "G", "R", "Y"], ["half"] * 4, extra=("Y",))
    assert not p.grey and p.sources["Y"] == 3  # Y asked for by name is an extra, not grey colour
    p = plan_channels(["Z"], ["float"], colour=False)
    assert p.sources == {"Z": 0} and not p.opaque and "A" not in p.channel_types
    with pytest.raises(InputError, match="has no channel 'id'"):
        plan_channels(["R", "Z"], ["half", "float"], extra=("id",), path="x.exr")


def test_plan_prefix_and_deep_depth_from_base():
    names = ["left.A", "left.R", "Z", "left.ZBack"]
    flat = plan_channels(names, ["half", "half", "float", "float"], "left.")
    deep = plan_channels(names, ["half", "half", "float", "float"], "left.", depth_from_base=True)
    assert flat.sources == {"R": 1, "A": 0, "ZBack": 3}
    assert deep.sources == {"R": 1, "A": 0, "Z": 2, "ZBack": 3}


# --------------------------------------------------------------------------- import direction

def _imports(path: Path) -> set[str]:
    """Absolute names of the rgbaz modules ``path`` imports (deferred imports included)."""
    package = "rgbaz." + ".".join(path.relative_to(RGBAZ).with_suffix("").parts[:-1])
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rstrip(".").split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            names = [f"{mod}.{a.name}" for a in node.names]
            out.update(n for n in [mod, *names] if n.startswith("rgbaz"))
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("rgbaz"))
    return out


def test_io_and_model_import_nothing_above_them():
    """io uses core and the kernels facade, never ops, shot, apps or cli (tests/test_layers.py checks every
    floor); model uses nothing of rgbaz but the exception tree (Layer.from_arrays refuses bad arrays)."""
    above = ("rgbaz.ops", "rgbaz.shot", "rgbaz.apps", "rgbaz.cli")
    for path in sorted((RGBAZ / "io").glob("*.py")):
        bad = sorted(m for m in _imports(path) if m.startswith(above))
        assert not bad, f"{path.name} imports {bad}"
    assert {m for m in _imports(RGBAZ / "core" / "model.py") if not m.startswith("rgbaz.core.errors")} == set()


def test_io_modules_import_one_way():
    """Inside io: exr -> deep -> (paths, atomic, channels, exrheader); nothing imports back up."""
    order = ["exrheader", "paths", "atomic", "channels", "validate", "deep", "exr"]
    for k, name in enumerate(order):
        deps = {m.split(".")[2] for m in _imports(RGBAZ / "io" / f"{name}.py") if m.startswith("rgbaz.io.")}
        later = deps & set(order[k:])
        assert not later, f"io/{name}.py imports {sorted(later)}, which come after it"


def test_kernels_and_ops_import_nothing_above_them():
    """kernels use only errors, threads, formats and each other; ops never reach the command line."""
    allowed = ("rgbaz.kernels", "rgbaz.core.errors", "rgbaz.core.threads", "rgbaz.core.formats")
    for path in sorted((RGBAZ / "kernels").glob("*.py")):
        bad = sorted(m for m in _imports(path) if not m.startswith(allowed))
        assert not bad, f"kernels/{path.name} imports {bad}"
    for path in sorted((RGBAZ / "ops").glob("*.py")):
        bad = sorted(m for m in _imports(path) if m.startswith("rgbaz.cli"))
        assert not bad, f"ops/{path.name} imports {bad}"
