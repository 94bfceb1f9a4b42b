"""The command line calls the public API (issue 24 part 1): every command that reads or writes images
runs through :func:`rgbaz.api.run_shot`, whose request is built once, per command, by
:mod:`rgbaz.shot.requests`; no command module reaches past the API into the library's floors.

So a script's ``rgbaz.run_shot(command, ...)`` and the command line give the same request, and the
same bytes, by construction: checked here for every command, on the request itself and on real files.
"""
from __future__ import annotations

import ast
import shutil
from pathlib import Path

import numpy as np
import pytest

import rgbaz
from conftest import cli, exr_content

ROOT = Path(__file__).resolve().parents[1]
CLI = ROOT / "rgbaz" / "cli"
SAMPLES = ROOT / "sample_layers"

#: what a command module may import from rgbaz: the API, the apps (info, bench, batch), the
#: core (errors, format tables, the console's streams); the CLI's plumbing (options, main) also
#: configures the kernels (-q, -vv, --version) and parses --matte/--offset into their typed values
ALLOWED = ("rgbaz.api", "rgbaz.apps", "rgbaz.core")
PLUMBING = {"options.py": ("rgbaz.kernels.aot", "rgbaz.kernels", "rgbaz.ops.composite"),
            "main.py": ("rgbaz.kernels.aot",)}


def _rgbaz_imports(path: Path):
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").startswith("rgbaz"):
            yield node.lineno, node.module
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("rgbaz"):
                    yield node.lineno, alias.name


@pytest.mark.parametrize("path", sorted(CLI.glob("*.py")), ids=lambda p: p.name)
def test_no_command_reaches_past_the_api(path):
    allowed = ALLOWED + PLUMBING.get(path.name, ())
    bad = [(line, mod) for line, mod in _rgbaz_imports(path)
           if mod != "rgbaz" and not any(mod == a or mod.startswith(a + ".") for a in allowed)]
    assert not bad, f"{path.name} imports past rgbaz.api: {bad}"


#: (command, its command-line arguments, the API keywords that ask for the same run)
CASES = [
    ("over", ["a.exr", "b.exr", "--matte", "1=k.exr:R", "--offset", "0=5,-6", "--channels", "diffuse.*"],
     dict(inputs=["a.exr", "b.exr"], mattes={1: "k.exr:R"}, offsets={0: (5, -6)}, channels="diffuse.*")),
    ("zmin", ["a.exr", "b.exr", "--zero-is-inf", "--half"],
     dict(inputs=["a.exr", "b.exr"], zero_is_inf=True, colour_type="half")),
    ("comp", ["a.exr", "b.exr", "--method", "subsample:4", "--z-filter", "center", "--compression", "piz"],
     dict(inputs=["a.exr", "b.exr"], method="subsample:4", z_filter="center", compression="piz")),
    ("merge", ["a.exr", "b.exr", "--cull", "0.9", "--tile", "32,16"],
     dict(inputs=["a.exr", "b.exr"], cull=0.9, tile=(32, 16), compression="zips")),
    ("flatten", ["d.exr", "--z-rule", "opaque"], dict(inputs=["d.exr"], z_rule="opaque")),
    ("deepen", ["f.exr", "--z", "5", "--thickness", "0.5"],
     dict(inputs=["f.exr"], z=5.0, thickness=0.5, compression="zips")),
    ("holdout", ["a.exr", "b.exr", "--frontier"], dict(inputs=["a.exr", "b.exr"], frontier=True, compression="zips")),
    ("recolor", ["d.exr", "f.exr", "--target-alpha"],
     dict(inputs=["d.exr", "f.exr"], target_alpha=True, compression="zips")),
    ("blur", ["s.1.exr", "s.2.exr", "--shutter-angle", "180", "--shutter", "tent", "--no-strobe-check"],
     dict(inputs=["s.1.exr", "s.2.exr"], shutter_angle=180.0, shape="tent", strobe_check=False)),
    ("shadow", ["c.exr", "--light-dir", "0,-1,0", "--opacity", "0.5", "--subsamples", "2"],
     dict(inputs=["c.exr"], light_dir=(0, -1, 0), opacity=0.5, samples=2)),
]


def _request_of_the_cli(monkeypatch, command, args, output):
    """The ShotRequest that the command line hands the planner (nothing runs)."""
    from rgbaz.cli.main import main

    seen = {}

    def shot(request, settings):
        seen["request"] = request
        return 0

    monkeypatch.setattr("rgbaz.shot.run_shot", shot)
    try:
        main([command, *args, "-o", output])
    except SystemExit as e:
        assert not e.code, e
    return seen["request"]


def _comparable(request):
    options = dict(request.options)
    options.pop("metadata", None)  # records the command line
    return (request.command, request.inputs, request.output, request.files, request.side_outputs, options,
            request.frames, request.missing, request.skip_existing, request.subframes)


@pytest.mark.parametrize("command, args, keywords", CASES, ids=[c[0] for c in CASES])
def test_the_command_line_and_a_script_build_one_request(command, args, keywords, monkeypatch, tmp_path):
    from rgbaz.shot.requests import build_request

    monkeypatch.chdir(tmp_path)
    cli_request = _request_of_the_cli(monkeypatch, command, args, "out.exr")
    kw = dict(keywords)
    api_request = build_request(command, kw.pop("inputs"), "out.exr", **kw)
    assert _comparable(cli_request) == _comparable(api_request)


def test_diff_and_cards_go_through_run_shot(monkeypatch, tmp_path):
    """Commands without -o in CASES' shape: diff (no output), card and cards (no inputs)."""
    calls = []

    def spy(command, inputs=(), output=None, **kw):
        calls.append((command, list(inputs), output, kw))
        return rgbaz.ShotResult(0)

    monkeypatch.setattr("rgbaz.api.run_shot", spy)
    from rgbaz.cli.main import main

    for args in (["diff", "a.exr", "b.exr", "--fail", "0.1"],
                 ["card", "tree.png", "--like", "r.exr", "--at", "0,0,5", "-o", "c.exr"],
                 ["cards", "list.json", "--like", "r.exr", "-o", "c.exr"]):
        try:
            main(args)
        except SystemExit as e:
            assert not e.code
    assert [c[0] for c in calls] == ["diff", "card", "cards"]
    assert calls[0][3]["fail"] == 0.1 and calls[1][3]["at"] == "0,0,5" and calls[2][3]["card_list"] == "list.json"


def test_an_unknown_option_is_named_with_the_commands_own():
    with pytest.raises(rgbaz.UsageError, match=r"over takes no option 'z_rule' \(its options: mattes, offsets"):
        rgbaz.run_shot("over", ["a.exr", "b.exr"], "o.exr", z_rule="front")
    with pytest.raises(rgbaz.UsageError, match="run_shot runs over"):
        rgbaz.run_shot("info", ["a.exr"])


def test_run_shot_carries_every_channel_as_the_command_line_does(tmp_path, capsys):
    """A script's over of multi-channel layers writes the command line's bytes: every channel carried
    (the script used to read the beauty only)."""
    rng = np.random.default_rng(3)
    paths = []
    for k in range(2):
        rgba = rng.random((6, 7, 4)).astype(np.float32)
        rgba[..., :3] *= rgba[..., 3:]
        layer = rgbaz.Layer.from_arrays(rgba, z=(rng.random((6, 7)) + 1 + k).astype(np.float32))
        layer.extra["diffuse.R"] = (rgba[..., 0] * 0.5).astype(np.float32)
        layer.extra["N.x"] = rng.random((6, 7)).astype(np.float32)
        p = tmp_path / f"l{k}.exr"
        rgbaz.write(layer, p)
        paths.append(p)
    result = rgbaz.run_shot("over", paths, tmp_path / "api.exr")
    assert result.ok
    assert cli(capsys, "over", *paths, "-o", tmp_path / "cli.exr")[0] == 0
    assert exr_content(tmp_path / "api.exr") == exr_content(tmp_path / "cli.exr")
    names = [c["name"] for c in rgbaz.info(tmp_path / "api.exr", stats=False)["parts"][0]["channels"]]
    assert {"diffuse.R", "N.x"} <= set(names)


@pytest.mark.skipif(not (SAMPLES / "moving_disc").is_dir(), reason="sample_layers absent")
def test_a_dry_run_is_the_plan_the_command_line_prints(tmp_path, capsys):
    subs = sorted((SAMPLES / "moving_disc").glob("sub.*.exr"))[:2]
    for k, s in enumerate(subs):
        shutil.copy(s, tmp_path / f"a.{k + 1:04d}.exr")
    result = rgbaz.run_shot("over", [tmp_path / "a.####.exr", subs[0]], tmp_path / "o.####.exr", dry_run=True)
    assert result.status == 0 and [f["frame"] for f in result.plan["frames"]] == [1, 2]
    code, out, _ = cli(capsys, "over", tmp_path / "a.####.exr", subs[0], "-o", tmp_path / "o.####.exr", "-n")
    assert code == 0 and out.splitlines() == rgbaz.api.dry_run_lines(result.plan)
    assert not list(tmp_path.glob("o.*.exr"))
