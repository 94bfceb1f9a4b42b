"""Every channel through blur, shadow and deep merge (docs/channels.md), against the references."""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import naive_deep as nd
from rgbaz.core.model import DeepLayer, Window
from rgbaz.ops import deep as od
from test_deep_ops import make_deep, samples

BEACH = Path("/work/shared/exr-images/Beachball")
beach = pytest.mark.skipif(not (BEACH / "singlepart.0002.exr").exists(), reason="Beachball images absent")


# --------------------------------------------------------------------------- deep merge: data channels

def _with_channels(deep: DeepLayer, rng, names) -> DeepLayer:
    n = deep.total_samples
    extra, kinds = {}, {}
    for name in names:
        kind = "data" if name.startswith("N.") or name == "id" else "colour"
        v = rng.integers(1, 9, n).astype(np.float32)
        extra[name] = v if kind == "data" else (v * deep.rgba[:, 3]).astype(np.float32)
        kinds[name] = kind
    return replace(deep, extra=extra, kinds=kinds)


def _check_merge_channels(inputs, window, names):
    out = od.merge(inputs)
    data = {n for n in names if any(d.kinds.get(n) == "data" for d in inputs)}
    ref = nd.merge_images_data(inputs, window, names, data)
    counts = [len(p) for p in ref]
    assert np.diff(out.offsets).tolist() == counts
    flat = [s for p in ref for s in p]
    for j, n in enumerate(names):
        want = np.array([0.0 if s[2][3 + j] is None else s[2][3 + j] for s in flat], np.float64)
        if n in data:  # never blended: exactly one input sample's value
            np.testing.assert_array_equal(out.extra[n].astype(np.float64), want, err_msg=n)
        else:
            np.testing.assert_allclose(out.extra[n], want, rtol=1e-5, atol=1e-6, err_msg=n)
    return out


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.lists(samples(), max_size=5), min_size=4, max_size=4),
       st.lists(st.lists(samples(), max_size=5), min_size=4, max_size=4),
       st.integers(0, 2 ** 16))
def test_deep_merge_keeps_data_channels_of_the_front_sample(a_pixels, b_pixels, seed):
    rng = np.random.default_rng(seed)
    w = Window(0, 0, 1, 1)
    a = _with_channels(make_deep(a_pixels, w), rng, ["diffuse.R", "N.x", "id"])
    b = _with_channels(make_deep(b_pixels, w), rng, ["diffuse.R", "N.x"])  # b has no 'id'
    _check_merge_channels([a, b], w, ["diffuse.R", "N.x", "id"])


def test_split_and_merged_volumes_keep_their_data_values():
    # a fog slab [1, 3] (N 5) and a slab [2, 4] (N 7): the pieces [1, 2] and [2, 3] of a keep 5,
    # b's [3, 4] keeps 7, and the overlap [2, 3] merges a (first input) with b: a's 5
    a = make_deep([[(1.0, 3.0, (0.2, 0.2, 0.2), 0.5)]])
    b = make_deep([[(2.0, 4.0, (0.1, 0.1, 0.1), 0.4)]])
    a = replace(a, extra={"N.x": np.array([5.0], np.float32), "diffuse.R": np.array([.2], np.float32)},
                kinds={"N.x": "data", "diffuse.R": "colour"})
    b = replace(b, extra={"N.x": np.array([7.0], np.float32)}, kinds={"N.x": "data"})
    out = _check_merge_channels([a, b], ONE, ["N.x", "diffuse.R"])
    assert out.z.tolist() == [1.0, 2.0, 3.0]
    assert out.extra["N.x"].tolist() == [5.0, 5.0, 7.0]
    # an input without the data channel gives no value: b first, then a
    out = od.merge([replace(b, extra={}, kinds={}), a])
    assert out.extra["N.x"].tolist() == [5.0, 5.0, 0.0]


def test_a_coincident_sample_without_alpha_gives_way():
    a = make_deep([[(1.0, 1.0, (0.1, 0.0, 0.0), 0.0)]])  # glow, no alpha
    b = make_deep([[(1.0, 1.0, (0.1, 0.0, 0.0), 0.5)]])
    a = replace(a, extra={"id": np.array([3.0], np.float32)}, kinds={"id": "data"})
    b = replace(b, extra={"id": np.array([4.0], np.float32)}, kinds={"id": "data"})
    assert od.merge([a, b]).extra["id"].tolist() == [4.0]
    assert od.merge([b, a]).extra["id"].tolist() == [4.0]


def test_a_depth_like_data_channel_without_value_is_inf():
    views = dict(multiView=("right", "left"))
    a = make_deep([[(1.0, 1.0, (0.1, 0.0, 0.0), 0.5)]])
    b = make_deep([[(2.0, 2.0, (0.1, 0.0, 0.0), 0.5)]])
    a = replace(a, extra={"left.Z": np.array([3.0], np.float32)}, kinds={"left.Z": "data"}, attributes=views)
    out = od.merge([a, b])
    assert out.extra["left.Z"].tolist() == [3.0, math.inf]


ONE = Window(0, 0, 0, 0)
