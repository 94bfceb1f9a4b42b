"""The ahead-of-time kernels (rgbaz.kernels.aot) give the same bytes as numba's JIT, on every path
a command takes, and let those commands run without loading numba."""
from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from rgbaz.kernels import aot, aot_build
from rgbaz.core.model import DeepLayer, Layer, Window
from rgbaz.ops import composite as C
from rgbaz.ops import deep as D

from conftest import exr_images


def require_compiled():
    """Skip when the ahead-of-time kernels are not built, or fail where they must be (RGBAZ_REQUIRE_AOT=1)."""
    if aot._load():
        return
    if aot_build.required():
        pytest.fail(f"{aot_build.REQUIRE_ENV} is set but the ahead-of-time kernels are unusable: {aot.status()}")
    pytest.skip(f"ahead-of-time kernels not built (make aot): {aot.status()}")


@pytest.fixture
def compiled():
    require_compiled()


needs_aot = pytest.mark.usefixtures("compiled")


def bits(a):
    a = np.ascontiguousarray(a)
    return a.view({2: np.uint16, 4: np.uint32, 8: np.uint64}[a.dtype.itemsize])


def same_layer(a: Layer, b: Layer):
    assert a.data_window == b.data_window
    np.testing.assert_array_equal(bits(a.rgba), bits(b.rgba))
    if a.z is None:
        assert b.z is None
    else:
        np.testing.assert_array_equal(bits(a.z), bits(b.z))


def both(monkeypatch, fn):
    """fn() with the compiled copies (which must serve every exported kernel) and with numba."""
    before = dict(aot.counts)
    monkeypatch.setenv("RGBAZ_KERNELS", "aot")
    a = fn()
    used = aot.counts["aot"] - before["aot"]
    monkeypatch.setenv("RGBAZ_KERNELS", "jit")
    b = fn()
    assert used > 0, "no compiled kernel ran"
    return a, b


def random_layers(n, h, w, dtype, seed=0, confused=True):
    rng = np.random.default_rng(seed)
    win = Window(0, 0, w - 1, h - 1)
    out = []
    yy, xx = np.mgrid[0:h, 0:w]
    for k in range(n):
        a = rng.random((h, w)).astype(np.float32)
        a[rng.random((h, w)) < 0.1] = 0.0
        a[rng.random((h, w)) < 0.2] = 1.0
        rgba = np.empty((h, w, 4), np.float32)
        rgba[..., :3] = rng.random((h, w, 3)) * a[..., None]
        rgba[..., 3] = a
        rgba[a == 0] = 0.0
        z = (2.0 + k * (0.02 if confused else 5.0) + 0.3 * np.sin(xx / 5.0 + k) * (k % 2 * 2 - 1)
             + 0.001 * yy).astype(np.float32)
        if confused:
            z[rng.random((h, w)) < 0.01] = np.inf  # (a far pixel would make the layers' depths overlap)
        out.append(Layer(rgba.astype(dtype), z, win, win, name=f"L{k}"))
    return out


def test_signatures_and_checker():
    assert aot_build.numba_signature("u64:2 f32:1 bool i64 f64") == \
        "void(uint64[:, ::1], float32[::1], boolean, int64, float64)"
    ok = aot._checker("u16:3 f32:2 bool i64")
    good = (np.zeros((2, 3, 4), np.uint16), np.zeros((2, 3), np.float32), True, 3)
    assert ok(good)
    assert not ok(good[:3])                                                   # arity
    assert not ok((good[0].view(np.int16),) + good[1:])                       # dtype
    assert not ok((good[0][:, ::2],) + good[1:])                              # not contiguous
    assert not ok((good[0], good[1][None]) + good[2:])                        # ndim
    assert not ok(good[:2] + (1, 3))                                          # int for bool
    assert not ok(good[:3] + (True,))                                         # bool for int
    frozen = good[1].copy()
    frozen.flags.writeable = False
    assert not ok((good[0], frozen) + good[2:])                               # read-only
    assert aot._checker("u8:1r")((np.frombuffer(b"ab", np.uint8),))           # allowed read-only
    assert aot_build.numba_signature("u8:1r") == "void(uint8[::1])"
    for name, (_, how, specs) in aot.EXPORTS.items():
        assert how in (aot.WHOLE, aot.SLICE_ROWS, aot.ROW_RANGE)
        for s in specs:
            aot_build.numba_signature(s)
        if how == aot.ROW_RANGE:
            assert all(s.split()[-2:] == ["i64", "i64"] for s in specs), name


@pytest.mark.slow
@needs_aot
@pytest.mark.parametrize("dtype", [np.float16, np.float32])
@pytest.mark.parametrize("n", [2, 3])
def test_flat_ops_same_bytes(monkeypatch, dtype, n):
    layers = random_layers(n, 37, 53, dtype)
    # three layers, or two whose data windows differ, take the general N-layer kernels
    shifted = [layers[0], replace(layers[1], data_window=Window(5, -3, 57, 33))]
    for stack in (layers, shifted):
        for op in (C.over, C.zmin, C.comp):
            a, b = both(monkeypatch, lambda op=op, stack=stack: op(stack))
            same_layer(a, b)


@needs_aot
@pytest.mark.parametrize("dtype", [np.float16, np.float32])
def test_comp_pair_same_bytes(monkeypatch, dtype):
    layers = random_layers(2, 64, 96, dtype, seed=3)
    (a, ca), (b, cb) = both(monkeypatch, lambda: C.comp(layers, with_coverage=True))
    same_layer(a, b)
    np.testing.assert_array_equal(bits(ca.beta), bits(cb.beta))
    np.testing.assert_array_equal(ca.confused, cb.confused)
    assert ca.confused.any()
    a, b = both(monkeypatch, lambda: C.comp(layers))
    same_layer(a, b)
    disjoint = random_layers(2, 40, 40, dtype, seed=4, confused=False)
    logs = []
    a, b = both(monkeypatch, lambda: C.comp(disjoint, log=logs.append))  # the disjoint-depth test
    same_layer(a, b)
    assert any("disjoint in depth" in m for m in logs)


@needs_aot
def test_row_bands_do_not_change_bytes(monkeypatch):
    layers = random_layers(2, 301, 257, np.float16, seed=5)
    monkeypatch.setenv("RGBAZ_KERNELS", "aot")
    outs = []
    for threads in (1, 2, 7):
        monkeypatch.setattr(aot, "_threads", lambda t=threads: t)
        outs.append((C.over(layers), C.zmin(layers), C.comp(layers)))
    for o in outs[1:]:
        for k in range(3):
            same_layer(o[k], outs[0][k])


def _deep_inputs():
    base = exr_images("v2", "LowResLeftView")
    from rgbaz.io.exr import read
    return [read(str(base / f"{n}.exr")) for n in ("Leaves", "Balls", "Trunks")]


def same_deep(a: DeepLayer, b: DeepLayer):
    np.testing.assert_array_equal(a.offsets, b.offsets)
    np.testing.assert_array_equal(bits(a.z), bits(b.z))
    np.testing.assert_array_equal(bits(a.rgba), bits(b.rgba))


@needs_aot
def test_deep_read_merge_flatten_same_bytes(monkeypatch):
    la, lb = both(monkeypatch, _deep_inputs)
    for x, y in zip(la, lb, strict=True):
        same_deep(x, y)
    a, b = both(monkeypatch, lambda: D.merge(la))
    same_deep(a, b)
    a, b = both(monkeypatch, lambda: D.merge(la, cull=0.99))
    same_deep(a, b)
    for rule in ("front", "alpha-weighted", "opaque"):
        a, b = both(monkeypatch, lambda rule=rule: D.flatten(D.merge(la), z_rule=rule))
        same_layer(a, b)
    monkeypatch.setenv("RGBAZ_KERNELS", "aot")
    flats = []
    for threads in (1, 2, 5):
        monkeypatch.setattr(aot, "_threads", lambda t=threads: t)
        flats.append(D.flatten(D.merge(la)))
    for f in flats[1:]:
        same_layer(f, flats[0])


def hard_layers(n, h, w, dtype, seed):
    """Layers with every awkward value: NaN and inf colour, glow, Z NaN/0/inf/negative/65504/1e10."""
    rng = np.random.default_rng(seed)
    out = []
    for layer in random_layers(n, h, w, np.float32, seed):
        rgba, z = layer.rgba.copy(), layer.z.copy()
        for mask_p, idx, value in ((0.05, 0, np.nan), (0.05, 1, np.inf), (0.05, 3, 0.0)):
            rgba[rng.random((h, w)) < mask_p, idx] = value
        for value in (np.nan, 0.0, np.inf, -1.0, 65504.0, 1e10):
            z[rng.random((h, w)) < 0.02] = value
        out.append(replace(layer, rgba=rgba.astype(dtype), z=z))
    return out


@needs_aot
@pytest.mark.parametrize("dtype", [np.float16, np.float32])
@pytest.mark.parametrize("n, h, w", [(2, 1, 1), (2, 23, 17), (3, 23, 17), (2, 2, 300)])
def test_hard_cases_same_bytes(monkeypatch, dtype, n, h, w):
    layers = hard_layers(n, h, w, dtype, seed=h * w + n)
    shifted = [layers[0], replace(layers[1], data_window=Window(3, -2, 3 + w - 1, -2 + h - 1))] + layers[2:]
    for stack in (layers, shifted):
        same_layer(*both(monkeypatch, lambda stack=stack: C.over(stack)))
        same_layer(*both(monkeypatch, lambda stack=stack: C.zmin(stack)))
        for method in ("auto", "analytic", "subsample:3"):
            for z_filter in ("closest", "center"):
                (a, ca), (b, cb) = both(monkeypatch, lambda stack=stack, method=method, z_filter=z_filter:
                                        C.comp(stack, method=method, z_filter=z_filter, with_coverage=True))
                same_layer(a, b)
                np.testing.assert_array_equal(bits(ca.beta), bits(cb.beta))
                same_layer(*both(monkeypatch, lambda stack=stack, method=method, z_filter=z_filter:
                                 C.comp(stack, method=method, z_filter=z_filter)))


def synthetic_deep(h, w, seed, x0=0, y0=0):
    """A deep layer with 0-5 samples per pixel: volumes, opaque, 1 - 2**-24 and zero alpha, Z NaN/inf/0,
    ZBack in front of Z."""
    rng = np.random.default_rng(seed)
    counts = rng.integers(0, 6, h * w)
    offsets = np.zeros(h * w + 1, np.int64)
    np.cumsum(counts, out=offsets[1:])
    n = int(offsets[-1])
    a = rng.random(n).astype(np.float32)
    a[rng.random(n) < 0.2] = 1.0
    a[rng.random(n) < 0.1] = 0.0
    a[rng.random(n) < 0.05] = 1 - 2 ** -24
    rgba = np.empty((n, 4), np.float32)
    rgba[:, :3] = rng.random((n, 3)) * a[:, None]
    rgba[:, 3] = a
    z = rng.choice(np.array([1, 2, 2.5, 3, np.nan, np.inf, 0, 1e10], np.float32), n)
    zb = (z + rng.choice(np.array([0, 0, 0.5, 1, np.inf, np.nan, -1], np.float32), n)).astype(np.float32)
    win = Window(x0, y0, x0 + w - 1, y0 + h - 1)
    return DeepLayer(offsets, rgba, z, zb, win, win, has_zback=True)


@needs_aot
def test_synthetic_deep_same_bytes(monkeypatch):
    inputs = [synthetic_deep(13, 11, 1), synthetic_deep(13, 11, 2), synthetic_deep(7, 9, 3, x0=4, y0=-2)]
    same_deep(*both(monkeypatch, lambda: D.merge(inputs)))
    same_deep(*both(monkeypatch, lambda: D.merge(inputs, cull=0.9)))
    for rule in ("front", "alpha-weighted", "opaque"):
        same_layer(*both(monkeypatch, lambda rule=rule: D.flatten(D.merge(inputs), z_rule=rule)))


def test_stale_build_is_not_used(monkeypatch):
    monkeypatch.setattr(aot, "_module", None)
    monkeypatch.setattr(aot, "fingerprint", lambda: {"sources": "something else"})
    assert aot._load() is False
    assert aot.status().startswith("numba (")
    monkeypatch.delenv("RGBAZ_KERNELS", raising=False)
    layers = random_layers(2, 8, 8, np.float16)
    before = aot.counts["jit"]
    C.over(layers)  # numba serves it
    assert aot.counts["jit"] == before + 1


def _fake_build(monkeypatch, tmp_path, stamp, target="host"):
    """A package folder ``tmp_path`` holding only ``target``'s stamp (``stamp``) and an empty module file."""
    import json

    monkeypatch.setattr(aot, "HERE", tmp_path)
    monkeypatch.setattr(aot, "_module", None)
    monkeypatch.delenv("RGBAZ_KERNELS", raising=False)
    monkeypatch.delenv(aot.TARGET_ENV, raising=False)
    t = aot.TARGETS[target]
    t.stamp(tmp_path).write_text(json.dumps(stamp))
    (tmp_path / f"{t.module}.cpython-311-x86_64-linux-gnu.so").write_bytes(b"")
    return t


FP = {"sources": "current", "python": sys.version.split()[0], "numpy": np.__version__, "compiler": "c"}


@pytest.mark.parametrize("stamp, why", [
    ([], "not built"),                                       # valid JSON, not a stamp
    ({"failed": "no compiler"}, "the build failed"),
    ({"fingerprint": FP, "cpu": "THIS", "library": ["other.so", 1, 2]}, "not the file the build wrote"),
    ({"fingerprint": FP | {"sources": "old"}, "cpu": "THIS"}, "other kernel sources"),
    ({"fingerprint": FP | {"python": "3.9.1"}, "cpu": "THIS"}, "built for Python 3.9.1"),
    ({"fingerprint": FP, "cpu": "ANOTHER"}, "built on another CPU"),
])
def test_bad_stamps_are_not_used(monkeypatch, tmp_path, stamp, why):
    if isinstance(stamp, dict) and "library" not in stamp and "failed" not in stamp:
        stamp = stamp | {"library": ["x", 0, ""]}
    _fake_build(monkeypatch, tmp_path, stamp)
    monkeypatch.setattr(aot, "fingerprint", lambda: FP)
    monkeypatch.setattr(aot, "cpu_fingerprint", lambda: "THIS")
    assert aot._load() is False
    assert why in aot.status()


def test_portable_copy_needs_its_features_not_the_exact_cpu(monkeypatch, tmp_path):
    """A portable copy runs on any CPU with its level's features (another CPU's exact flags do not matter)
    and is refused on a CPU that lacks one; the host copy needs the exact CPU."""
    v2 = aot.TARGETS["x86-64-v2"]
    lib = tmp_path / f"{v2.module}.so"
    lib.write_bytes(b"module")
    stamp = {"fingerprint": FP, "cpu": None, "requires": sorted(v2.requires), "library": aot.file_id(lib)}
    monkeypatch.setattr(aot, "_cpu_flags", lambda: " ".join(["fpu", "sse2", *sorted(v2.requires), "avx512f"]))
    assert aot.unusable(v2, stamp, lib, FP) == ""
    monkeypatch.setattr(aot, "_cpu_flags", lambda: "fpu sse2 ssse3 sse4_1")  # a 2008 CPU: no SSE4.2, POPCNT
    assert aot.unusable(v2, stamp, lib, FP).startswith("this CPU lacks ")
    assert "sse4_2" in aot.unusable(v2, stamp, lib, FP) and "popcnt" in aot.unusable(v2, stamp, lib, FP)
    host = aot.TARGETS["host"]
    assert aot.unusable(host, stamp | {"cpu": "another"}, lib, FP) == "built on another CPU"


def test_unknown_target_is_a_usage_error(monkeypatch):
    from rgbaz.core.errors import UsageError

    monkeypatch.setattr(aot, "_module", None)
    monkeypatch.setenv(aot.TARGET_ENV, "pentium")
    with pytest.raises(UsageError, match=f"{aot.TARGET_ENV}=pentium"):
        aot._load()


def test_unknown_kernel_mode_is_a_usage_error(monkeypatch):
    from rgbaz.core.errors import UsageError

    monkeypatch.setenv("RGBAZ_KERNELS", "fast")
    with pytest.raises(UsageError, match="RGBAZ_KERNELS=fast"):
        C.over(random_layers(2, 4, 4, np.float16))


CHECK = r'''
import sys
from rgbaz.cli.main import main
try:
    main(sys.argv[1:])
except SystemExit as e:
    code = e.code
from rgbaz.kernels import aot
print("numba" in sys.modules, code, aot.counts["aot"], file=sys.stderr)
'''


@needs_aot
def test_commands_run_without_numba(tmp_path):
    from rgbaz.io.exr import write_layer

    paths = []
    for k, layer in enumerate(random_layers(2, 50, 70, np.float16, seed=7)):
        paths.append(str(tmp_path / f"l{k}.exr"))
        write_layer(layer, paths[-1])
    cases = [["over", *paths], ["zmin", *paths], ["comp", *paths]]
    from test_cards import CAM90, write_png, write_reference

    like = write_reference(tmp_path / "like.exr", CAM90, CAM90.display_window)
    write_png(tmp_path / "a.png", np.full((4, 4, 4), 200, np.uint8))
    cases.append(["card", str(tmp_path / "a.png"), "--like", str(like), "--at", "0,0,10"])
    try:
        base = exr_images("v2", "LowResLeftView")
        deep = [str(base / f"{n}.exr") for n in ("Leaves", "Balls", "Trunks")]
        cases += [["comp", *deep], ["merge", *deep[:2]]]
    except pytest.skip.Exception:
        pass
    env = {k: v for k, v in __import__("os").environ.items() if k != "RGBAZ_KERNELS"}
    for args in cases:
        out = str(tmp_path / "out.exr")
        proc = subprocess.run([sys.executable, "-c", CHECK, *args, "-o", out],
                              capture_output=True, text=True, timeout=120, env=env)
        numba_loaded, code, used = proc.stderr.strip().splitlines()[-1].split()
        assert code in ("0", "None"), proc.stderr
        assert numba_loaded == "False", f"rgbaz {args[0]} imported numba"
        assert int(used) > 0
        (tmp_path / "out.exr").unlink()


def test_vv_says_which_kernels(tmp_path):
    from conftest import run_rgbaz
    from rgbaz.io.exr import write_layer

    paths = []
    for k, layer in enumerate(random_layers(2, 6, 5, np.float16)):
        paths.append(tmp_path / f"l{k}.exr")
        write_layer(layer, str(paths[-1]))
    proc = run_rgbaz("over", *paths, "-o", tmp_path / "o.exr", "-vv", env={"RGBAZ_KERNELS": "jit"})
    assert proc.returncode == 0, proc.stderr
    assert "rgbaz: kernels: numba (RGBAZ_KERNELS=jit)" in proc.stderr


def test_build_options_name_exported_kernels():
    assert aot_build.PARFOR_PIPELINE <= set(aot.EXPORTS)
    assert aot_build.REFCOUNTED <= set(aot.EXPORTS)


def test_required_kernels_fail_instead_of_skipping(monkeypatch):
    monkeypatch.setattr(aot, "_module", False)
    monkeypatch.delenv(aot_build.REQUIRE_ENV, raising=False)
    with pytest.raises(pytest.skip.Exception):
        require_compiled()
    monkeypatch.setenv(aot_build.REQUIRE_ENV, "1")
    with pytest.raises(pytest.fail.Exception, match=aot_build.REQUIRE_ENV):
        require_compiled()
    monkeypatch.setenv(aot_build.REQUIRE_ENV, "0")
    with pytest.raises(pytest.skip.Exception):
        require_compiled()


def test_failed_build_exits_nonzero_only_when_required(monkeypatch, tmp_path, capsys):
    def no_compiler(target=None, out=None, verbose=True):
        raise RuntimeError("no C compiler")

    monkeypatch.setattr(aot_build, "build", no_compiler)
    monkeypatch.delenv(aot_build.REQUIRE_ENV, raising=False)
    args = ["--targets", "host", "--out", str(tmp_path), "--no-reuse"]
    assert aot_build.main(args) == 0
    assert "warning: the ahead-of-time kernels for host were not built (RuntimeError: no C compiler)" in \
        capsys.readouterr().err
    assert aot.read_stamp(aot.TARGETS["host"], tmp_path)["failed"] == "RuntimeError: no C compiler"
    assert aot_build.main([*args, "--if-stale"]) == 0          # a current failed build is not retried
    monkeypatch.setenv(aot_build.REQUIRE_ENV, "1")
    assert aot_build.main([*args, "--if-stale"]) == 1          # ... but is an error where the kernels are required
    assert f"{aot_build.REQUIRE_ENV} is set" in capsys.readouterr().err
    assert aot_build.main(args) == 1
    assert "error: the ahead-of-time kernels for host were not built" in capsys.readouterr().err


def test_run_time_does_not_import_numba():
    code = ("import sys\n"
            "import rgbaz.kernels.aot, rgbaz.kernels.aot_build, rgbaz.ops.blur, rgbaz.ops.shadow, rgbaz.ops.strobe\n"
            "print('numba' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "False"


@pytest.mark.slow
def test_blur_shadow_and_strobe_reach_kernels_through_the_facade(monkeypatch):
    from rgbaz.ops.blur import vector_blur
    from rgbaz.ops.shadow import silhouette_depth
    from rgbaz.ops.strobe import find_features

    monkeypatch.setenv("RGBAZ_KERNELS", "jit")
    layer = random_layers(1, 6, 7, np.float32)[0]
    calls = []
    for run in (lambda: vector_blur(layer, np.ones((6, 7), np.float32), np.zeros((6, 7), np.float32), samples=2),
                lambda: silhouette_depth(layer.z, layer.rgba[..., 3], True),
                lambda: find_features(layer.rgba[..., 3], layer.data_window, layer.display_window)):
        before = aot.counts["jit"]
        run()
        calls.append(aot.counts["jit"] - before)
    assert calls[0] >= 4 and calls[1] >= 2 and calls[2] >= 2, calls


@needs_aot
def test_cards_same_bytes(monkeypatch, tmp_path):
    """The card renderer's compiled copy: flat and deep, any thread count, the same bytes as numba's."""
    import json

    from rgbaz.ops import cards as CC
    from test_cards import CAM90, write_png, write_reference

    like = write_reference(tmp_path / "like.exr", CAM90, CAM90.display_window)
    rng = np.random.default_rng(3)
    tex = (rng.random((16, 16, 4)) * 255).astype(np.uint8)
    tex[..., 3][rng.random((16, 16)) < 0.3] = 0
    write_png(tmp_path / "a.png", tex)
    cards = [{"image": "a.png", "at": [float(x), float(y), float(z)], "size": float(s), "facing": facing,
              "normal": [0.3, 0.1, -1.0]}
             for x, y, z, s, facing in zip(rng.uniform(-4, 4, 12), rng.uniform(-3, 3, 12), rng.uniform(6, 14, 12),
                                           rng.uniform(0.5, 3, 12), ["camera", "fixed", "cylindrical"] * 4,
                                           strict=True)]
    (tmp_path / "c.json").write_text(json.dumps(cards))
    specs = CC.read_card_list(str(tmp_path / "c.json"))
    ref = CC.read_reference(str(like))
    for deep in (False, True):
        a, b = both(monkeypatch, lambda deep=deep: CC.render_cards(specs, ref, textures=CC.TextureCache(), deep=deep))
        (same_deep if deep else same_layer)(a, b)
        monkeypatch.setenv("RGBAZ_KERNELS", "aot")
        for threads in (1, 3):
            monkeypatch.setattr(aot, "_threads", lambda t=threads: t)
            (same_deep if deep else same_layer)(CC.render_cards(specs, ref, textures=CC.TextureCache(), deep=deep), a)
        monkeypatch.undo()


@needs_aot
def test_deep_operations_same_bytes(monkeypatch):
    """holdout (volumetric and frontier, deep and flattened) and recolor: compiled copies, numba's bytes."""
    from rgbaz.ops import deepops as DO

    a, b = synthetic_deep(13, 11, 4), synthetic_deep(9, 12, 5, x0=3, y0=-2)
    flat = Layer.from_arrays(np.random.default_rng(6).random((13, 11, 4)).astype(np.float32))
    same_deep(*both(monkeypatch, lambda: DO.holdout(a, [b])))
    same_deep(*both(monkeypatch, lambda: DO.holdout_frontier(a, [b])))
    same_layer(*both(monkeypatch, lambda: DO.holdout(b, [a], flat=True)))
    for target in (False, True):
        same_deep(*both(monkeypatch, lambda target=target: DO.recolor(a, flat, target_alpha=target)))
