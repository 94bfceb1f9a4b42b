"""Values of the command line are parsed once, at the edge, into typed values that travel down
(issue 25 part 2): what the CLI hands the shot is what the library runs."""
from __future__ import annotations

import pickle

import pytest

from rgbaz.core.errors import UsageError
from rgbaz.ops.blur import Shutter, make_shutter
from rgbaz.ops.composite import Attachment, check_attachments, parse_attachment, parse_offset
from rgbaz.shot.task import FrameTask


def test_attachment_type_parses_matte_and_offset_once():
    from rgbaz.cli.options import AttachmentType

    matte = AttachmentType("--matte").convert("1=key.####.exr:R", None, None)
    assert matte == Attachment(1, "key.####.exr:R") and matte.text == "1=key.####.exr:R"
    offset = AttachmentType("--offset", offset=True).convert("-3, 4", None, None)
    assert offset == Attachment(0, (-3, 4))
    assert AttachmentType("--offset", offset=True).convert(offset, None, None) is offset  # already typed
    with pytest.raises(UsageError, match="expected X,Y"):
        AttachmentType("--offset", offset=True).convert("1=1.5,2", None, None)


def test_attachments_checked_against_the_inputs():
    assert check_attachments([parse_attachment("1=m.exr", "--matte")], "--matte", 2) == {1: "m.exr"}
    with pytest.raises(UsageError, match=r"--matte 2=m.exr: input index 2 out of range \(0..1\)"):
        check_attachments([parse_attachment("2=m.exr", "--matte")], "--matte", 2)
    with pytest.raises(UsageError, match="--offset given twice for input 0"):
        check_attachments([parse_attachment(t, "--offset", value=parse_offset) for t in ("1,1", "0=2,2")],
                          "--offset", 2)


def test_the_cli_hands_typed_values_to_the_shot(monkeypatch):
    """over's command receives Attachments (no text left to parse) and refuses a bad index before work."""
    from rgbaz.cli.over import command

    seen = {}

    def shot(request, settings):
        seen["request"] = request
        return 0

    monkeypatch.setattr("rgbaz.shot.run_shot", shot)  # what rgbaz.api.run_shot hands the planner
    monkeypatch.setattr("rgbaz.cli.options.Run.start", lambda self: None)
    command.main(["a.exr", "b.exr", "--matte", "1=k.exr:R", "--offset", "0=5,-6", "-o", "-"],
                 standalone_mode=False)
    req = seen["request"]
    assert req.files["mattes"] == [Attachment(1, "k.exr:R")]
    assert req.options["offsets"] == [Attachment(0, (5, -6))]
    with pytest.raises(UsageError, match="out of range"):
        command.main(["a.exr", "--offset", "1=5,6", "-o", "-"], standalone_mode=False)


def test_blur_hands_the_shutter_made_once(monkeypatch):
    from rgbaz.cli.blur import command

    seen = {}
    monkeypatch.setattr("rgbaz.shot.run_shot", lambda request, settings: seen.setdefault("r", request) and 0)
    monkeypatch.setattr("rgbaz.cli.options.Run.start", lambda self: None)
    command.main(["s.1.exr", "s.2.exr", "--shutter-angle", "180", "--shutter", "tent", "-o", "-"],
                 standalone_mode=False)
    assert seen["r"].options["shutter"] == Shutter(-0.25, 0.25, "tent")
    assert not {"shape", "shutter_angle", "shutter_offset", "open", "close"} & set(seen["r"].options)


def test_typed_values_pickle_with_the_task():
    """--parallel and --scheduler ship FrameTasks: the typed values go with them."""
    task = FrameTask("over", 1, 1, 1, ("a.exr",), "o.exr", files=dict(mattes=(Attachment(0, "m.exr", "m.exr"),)),
                     options=dict(offsets=(Attachment(0, (1, 2)),), shutter=make_shutter("gaussian", angle=90)))
    back = pickle.loads(pickle.dumps(task))
    assert back == task and back.files["mattes"][0].text == "m.exr"
    assert back.options["shutter"] == Shutter(-0.125, 0.125, "gaussian")


@pytest.mark.parametrize("args, verbosity, debug", [(["-q"], -1, False), (["-v", "-v"], 2, False),
                                                     (["--debug"], 0, True)])
def test_verbosity_and_debug_on_the_group_context(args, verbosity, debug, tmp_path, monkeypatch):
    """-v/-q and --debug land on the group's context object, where main's error handler reads them
    (no re-reading of argv)."""
    from rgbaz.cli.main import State, cli

    monkeypatch.setenv("RGBAZ_DEBUG", "0")  # restored after the test (--debug sets it)
    state = State()
    rv = cli.main(args=["info", str(tmp_path / "none.exr"), *args], prog_name="rgbaz", standalone_mode=False,
                  obj=state)
    assert rv == 2  # the missing file, reported by info
    assert (state.verbosity, state.debug, state.quiet) == (verbosity, debug, verbosity < 0)


def test_an_error_before_any_command_finds_rgbaz_debug(monkeypatch):
    from rgbaz.cli.main import State

    monkeypatch.setenv("RGBAZ_DEBUG", "1")
    assert State().debug
    monkeypatch.delenv("RGBAZ_DEBUG")
    assert not State().debug
