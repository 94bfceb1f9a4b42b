"""The conventions users know from oiiotool, idiff, git and their shell (issue 24, part 3): file-name
completion, "did you mean", grouped help, one name one meaning, frame-pattern hints, info's
attributes, --version's libraries.  diff's PASS/WARNING/FAILURE is in test_diff.py."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import cli, rgbaz_cmd, run_rgbaz

BASH = shutil.which("bash")


# --------------------------------------------------------------------------- completion

def _complete(words: list[str], cwd: Path) -> list[str]:
    """What bash offers for the last of ``words`` (``""``: a new word) through the script click
    generates (``_RGBAZ_COMPLETE=bash_source``), run in a real bash.  The script asks bash for its
    own file completion (``compopt -o default``) where rgbaz says "a file"; outside an interactive
    completion compopt cannot run, so a stand-in records the request and ``compgen -f`` does what
    readline then does."""
    exe = Path(rgbaz_cmd()[0])
    env = dict(os.environ, PATH=f"{exe.parent}{os.pathsep}{os.environ.get('PATH', '')}")
    source = subprocess.run([str(exe)], env=dict(env, _RGBAZ_COMPLETE="bash_source"), capture_output=True,
                            text=True, check=True).stdout
    assert "complete -o nosort -F _rgbaz_completion rgbaz" in source
    quoted = " ".join("'" + w.replace("'", "'\\''") + "'" for w in ["rgbaz", *words])
    script = f"""{source}
compopt() {{ wanted="$1 $2"; }}  # "$*" would join with the caller's IFS (a newline)
COMP_WORDS=({quoted}); COMP_CWORD={len(words)}; COMPREPLY=(); wanted=
_rgbaz_completion rgbaz
if [[ $wanted == "-o default" ]]; then compgen -f -- "${{COMP_WORDS[COMP_CWORD]}}" | sort
else printf '%s\\n' "${{COMPREPLY[@]}}"; fi
"""
    out = subprocess.run([BASH, "--norc", "--noprofile", "-c", script], cwd=cwd, env=env, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return [line for line in out.stdout.splitlines() if line]


@pytest.mark.slow
@pytest.mark.skipif(BASH is None, reason="no bash")
def test_bash_completes_file_names_of_every_path_argument_and_option(tmp_path):
    for name in ("fg.0001.exr", "fg.0002.exr", "bg.exr", "cams.json"):
        (tmp_path / name).write_bytes(b"")
    files = ["bg.exr", "cams.json", "fg.0001.exr", "fg.0002.exr"]
    assert _complete(["over", "fg"], tmp_path) == ["fg.0001.exr", "fg.0002.exr"]
    for words in (["over", "bg.exr", "-o", ""], ["info", ""], ["card", "--like", ""], ["diff", "a", "--mask", ""],
                  ["over", "a", "--json-log", ""], ["zmin", "a", "--matte", ""], ["cards", ""],
                  ["blur", "a", "--static", ""], ["shadow", "a", "--receiver", ""]):
        assert _complete(words, tmp_path) == files, words
    assert _complete(["ov"], tmp_path) == ["over"]  # commands and options stay click's
    assert "--mask-channel" in _complete(["diff", "a", "--mask-"], tmp_path)


# --------------------------------------------------------------------------- did you mean

@pytest.mark.parametrize("typed, hint", [("ovr", "'over'"), ("flaten", "'flatten'"), ("infp", "'info'"),
                                         ("dif", "'diff'")])
def test_a_mistyped_command_gets_did_you_mean(capsys, typed, hint):
    code, out, err = cli(capsys, typed, "a.exr")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and f"No such command '{typed}' (did you mean {hint}" in err, err


def test_an_unknown_command_far_from_any_gets_no_guess(capsys):
    code, _, err = cli(capsys, "zzzzzz")
    assert code == 2 and err.count("\n") == 1 and "did you mean" not in err and "rgbaz --help" in err


# --------------------------------------------------------------------------- diff offers only what it honours

def test_diff_help_offers_only_what_it_honours(capsys):
    code, out, _ = cli(capsys, "diff", "--help")
    assert code == 0
    assert "--skip-existing" not in out and "black" not in out and "--z-filter" not in out
    for option in ("--fail ", "--warn ", "--fail-percent", "--hard-fail", "--fail-rmse", "--json-log", "--missing"):
        assert option in out, option
    assert "Exit status: 0 PASS or WARNING, 1" in " ".join(out.split())


def test_the_completion_script_is_documented():
    text = (Path(__file__).resolve().parents[1] / "docs" / "operations.md").read_text()
    assert "_RGBAZ_COMPLETE=bash_source" in text and "_RGBAZ_COMPLETE=zsh_source" in text


def test_version_names_every_library_without_importing_numba():
    code = ("import sys; from rgbaz.cli.main import main\n"
            "try:\n    main(['--version'])\nexcept SystemExit:\n    pass\n"
            "assert 'numba' not in sys.modules, 'numba imported'\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    for name in ("numpy", "numba", "llvmlite", "OpenEXR", "OpenImageIO", "click", "fileseq", "deflate",
                 "distributed", "dask", "matplotlib"):
        assert f"{name} " in proc.stdout, (name, proc.stdout)
    assert run_rgbaz("--version").returncode == 0


# --------------------------------------------------------------------------- info shows every attribute

def test_info_text_shows_every_attribute_json_shows(tmp_path, capsys):
    import json

    import numpy as np
    OpenEXR = pytest.importorskip("OpenEXR")

    path = tmp_path / "attrs.exr"
    rgba = np.full((2, 3), 0.5, np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
              "owner": "(c) Studio\nall rights", "capDate": "2026:12:22 01:02:03",
              "framesPerSecond": (24, 1), "studio:shotTake": 7, "studio:gain": 1.5}
    OpenEXR.File(header, {"R": rgba, "G": rgba, "B": rgba, "A": rgba}).write(str(path))
    code, out, err = cli(capsys, "info", path, "--json", "--header-only")
    assert code == 0, err
    attributes = json.loads(out)["files"][0]["parts"][0]["attributes"]
    # OpenImageIO names EXR's owner Copyright, capDate DateTime
    assert {"Copyright", "DateTime", "studio:shotTake", "studio:gain"} <= set(attributes), attributes
    code, text, err = cli(capsys, "info", path, "--header-only")
    assert code == 0, err
    for name in attributes:
        assert f"    {name}: " in text, (name, text)
    assert "    Copyright: (c) Studio all rights" in text  # one line each
    assert "    studio:gain: 1.5" in text and "    studio:shotTake: 7" in text


# --------------------------------------------------------------------------- one name, one meaning

def _layer_file(path):
    import numpy as np

    from rgbaz.core.model import Layer, Window
    from rgbaz.io import write_layer

    w = Window(0, 0, 7, 5)
    rgba = np.zeros((6, 8, 4), np.float32)
    rgba[1:4, 2:6] = (0.4, 0.3, 0.2, 1.0)
    z = np.where(rgba[..., 3] > 0, 5.0, np.inf).astype(np.float32)
    write_layer(Layer(rgba=rgba, z=z, data_window=w, display_window=w), str(path))
    return path


def test_renamed_options_work_hidden_with_a_warning(tmp_path, capsys):
    from rgbaz.cli.options import RENAMED

    code, out, _ = cli(capsys, "shadow", "--help")
    assert RENAMED["samples"] == ("--samples", "--subsamples") and RENAMED["view"] == ("--view", "--display-view")
    assert "--subsamples K" in out and "  --samples" not in out and "--colour" in out
    for command in ("over", "card"):
        code, out, _ = cli(capsys, command, "--help")
        assert "--display-view" in out and "--view " not in out, command
    a = _layer_file(tmp_path / "a.exr")
    # the old spelling still works and warns once; -q silences the warning; both spellings disagree: usage
    code, _, err = cli(capsys, "over", a, "-o", tmp_path / "o.png", "--view", "nosuch")
    assert code == 2 and "--view is now --display-view" in err and "--display-view 'nosuch'" in err, err
    code, _, err = cli(capsys, "over", a, "-o", tmp_path / "o.png", "--display-view", "x", "--view", "y")
    assert code == 2 and "--view is the old name of --display-view" in err
    code, _, err = cli(capsys, "over", a, "-o", tmp_path / "o2.exr", "--view", "x", "-q")
    assert "--view is now" not in err


@pytest.mark.slow
def test_shadow_subsamples_and_its_old_spelling_give_the_same_pixels(tmp_path):
    from conftest import SAMPLES, exr_content

    caster = SAMPLES / "crossing_planes" / "layer0.exr"
    new = run_rgbaz("shadow", caster, "--light-dir", "0,-1,0", "--subsamples", "2",
                    "--colour", "0.1,0,0", "-o", tmp_path / "new.exr")
    assert new.returncode == 0, new.stderr
    old = run_rgbaz("shadow", caster, "--light-dir", "0,-1,0", "--samples", "2",
                    "--color", "0.1,0,0", "-o", tmp_path / "old.exr")
    assert old.returncode == 0 and "--samples is now --subsamples" in old.stderr, old.stderr
    assert exr_content(tmp_path / "new.exr") == exr_content(tmp_path / "old.exr")


# --------------------------------------------------------------------------- frame patterns

def _frames(tmp_path, name, frames=(1, 2, 3)):
    a = _layer_file(tmp_path / "one.exr")
    for f in frames:
        shutil.copy(a, tmp_path / name.format(f))
    return a


def test_a_pattern_without_frames_names_the_files_that_exist(tmp_path, capsys):
    _frames(tmp_path, "sub.{:04d}.exr", range(1, 11))
    code, _, err = cli(capsys, "info", tmp_path / "sub.#.exr")
    assert code == 2 and err.count("\n") == 1
    assert (f"no frames of it on disk (on disk: sub.0001.exr … sub.0010.exr (10 files); the pattern for them is "
            f"{tmp_path / 'sub.####.exr'})") in err, err
    code, _, err = cli(capsys, "over", tmp_path / "sub.%02d.exr", "-o", tmp_path / "o.####.exr")
    assert code == 2 and "the pattern for them is" in err and "sub.####.exr" in err, err
    code, _, err = cli(capsys, "info", tmp_path / "nothing.####.exr")  # nothing near: no hint
    assert code == 2 and err.strip().endswith("no frames of it on disk"), err


def test_an_output_padded_less_than_the_inputs_warns(tmp_path, capsys):
    _frames(tmp_path, "fg.{:04d}.exr")
    code, _, err = cli(capsys, "over", tmp_path / "fg.####.exr", "-o", tmp_path / "x.#.exr")
    assert code == 0, err
    warnings = [line for line in err.splitlines() if "warning" in line]
    assert len(warnings) == 1 and "frame 1 is written as x.1.exr, not x.0001.exr" in warnings[0], err
    assert f"-o {tmp_path / 'x.####.exr'} pads as the inputs do" in warnings[0]
    assert sorted(p.name for p in tmp_path.glob("x.*")) == ["x.1.exr", "x.2.exr", "x.3.exr"]  # as documented
    for out in ("y.####.exr", "y.%04d.exr"):  # the same padding: nothing to say
        code, _, err = cli(capsys, "over", tmp_path / "fg.####.exr", "-o", tmp_path / out)
        assert code == 0 and "warning" not in err, err
    _frames(tmp_path, "big.{:04d}.exr", (1001, 1002))  # frames as long as the padding: the names agree
    code, _, err = cli(capsys, "over", tmp_path / "big.####.exr", "-o", tmp_path / "z.#.exr")
    assert code == 0 and "warning" not in err, err


# --------------------------------------------------------------------------- grouped help

def test_help_is_grouped_own_options_first_with_o_at_the_top(capsys):
    import click

    from rgbaz.cli.main import COMMANDS, cli as group
    from rgbaz.cli.options import HELP_SECTIONS

    order = ["Options", *HELP_SECTIONS]
    for name in COMMANDS:
        code, out, _ = cli(capsys, name, "--help-all")  # every option's help, in its section
        assert code == 0, name
        titles = [line[:-1] for line in out.splitlines() if line.endswith(":") and not line.startswith(" ")
                  and line[:-1] in order]
        assert titles[0] == "Options" and titles == sorted(titles, key=order.index), (name, titles)
        own = out.split("\nOptions:\n", 1)[1].split("\n\n", 1)[0]
        command = group.get_command(click.Context(group), name)
        if any(p.name == "output" for p in command.params):
            assert own.lstrip().startswith("-o, --output"), (name, own[:80])
        # every option that is not hidden is in the help, once
        for p in command.params:
            if isinstance(p, click.Option) and not p.hidden:
                assert sum(line.lstrip().startswith(p.opts[0]) or f", {p.opts[0]}" in line.split("  ")[1]
                           for line in out.splitlines() if line.startswith("  -")) >= 1, (name, p.opts)
        assert out.rstrip().endswith("Show this message and exit."), name  # help last, under Execution


def test_help_gives_the_commands_own_options_and_names_the_shared_ones(capsys):
    """--help is about the command: its own options in full, each shared option named once, one line
    per section, and where their help is (--help-all)."""
    import click

    from rgbaz.cli.main import COMMANDS, cli as group
    from rgbaz.cli.options import HELP_SECTIONS

    shared = {n for names in HELP_SECTIONS.values() for n in names}
    for name in COMMANDS:
        code, out, _ = cli(capsys, name, "--help")
        assert code == 0, name
        _, full, _ = cli(capsys, name, "--help-all")
        command = group.get_command(click.Context(group), name)
        folded = [p for p in command.params if isinstance(p, click.Option) and not p.hidden and p.name in shared]
        if not folded:
            continue
        assert f"Shared options (their help: rgbaz {name} --help-all):" in out, name
        tail = out.split("Shared options", 1)[1]
        for p in folded:
            assert max(p.opts, key=len) in [w.rstrip(",") for w in tail.split()], (name, p.opts)  # whole, never split
        assert len(out.splitlines()) < len(full.splitlines()), name
    code, out, _ = cli(capsys, "over", "--help")
    assert len(out.splitlines()) <= 45 and "--matte" in out and "Frame sequences:" not in out


# --------------------------------------------------------------------------- the bench plot

@pytest.mark.slow
@pytest.mark.parametrize("families", [1, 2, 3])
def test_bench_plot_keeps_its_title_and_labels_inside_the_figure(tmp_path, families):
    pytest.importorskip("matplotlib")
    from rgbaz.apps.bench import Row, figure, plot, pyplot

    rows = []
    for k, family in enumerate(["intersecting", "motion", "shadow"][:families]):
        for i, method in enumerate(["zmin", "comp auto", "comp subsample:4", "comp subsample:16 (a long name)"]):
            r = Row(family, f"{family}_scene", method, error_vs="truth.exr RGBA")
            r.set_times([10.0 ** (-3 + i + k / 10)])
            r.rmse = 10.0 ** (-1 - i)
            rows.append(r)
    caption = "2 CPUs (Intel(R) Xeon(R) Platinum 8370C CPU @ 2.80GHz), numba threads 2 (workqueue), rgbaz 0.1.0"
    plt = pyplot()
    fig = figure(plt, rows, caption)
    fig.canvas.draw()
    renderer, box = fig.canvas.get_renderer(), fig.bbox
    texts = [fig._suptitle] + [t for ax in fig.axes for t in (ax.title, ax.xaxis.label, ax.yaxis.label)]
    for t in texts:
        if t is None or not t.get_text():
            continue
        e = t.get_window_extent(renderer)
        assert e.x0 >= box.x0 - 1 and e.x1 <= box.x1 + 1 and e.y1 <= box.y1 + 1, (t.get_text(), e, box)
        assert t.get_fontsize() >= 10, t.get_text()
    plt.close(fig)
    assert plot(rows, tmp_path / "bench.png", caption) and (tmp_path / "bench.png").stat().st_size > 10_000
