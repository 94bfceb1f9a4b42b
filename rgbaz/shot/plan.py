"""From a command line to the frames of a shot: which frames, which files each reads, what is missing.

Every input (positional or a file option such as ``--matte``) is either a
frame pattern or static.  The frames are ``--frames`` if given, else the
inline list of a pattern (``fg.1001-1100#.exr``), else every frame from the
first to the last on disk of any patterned input; a frame missing inside
that range (a gap) is reported as missing, never skipped silently.  The
disk is listed once per pattern before any frame list is expanded, so a
mistyped ``--frames 1-99999999`` is a one-line error, not a list of a
hundred million names.
"""
from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field, replace
from functools import cached_property

from ..core.errors import InputError, UsageError
from ..core.sequence import (MAX_FRAMES, Pattern, TooManyFrames, find_pattern, frame_ranges, frame_set, parse_frames,
                        split_two_tokens)
from .commands import BLACK_OK
from .task import FAILED, MISSING, SKIPPED, FrameTask, Outcome

MISSING_POLICIES = ("error", "skip", "black")


@dataclass
class ShotRequest:
    """What a command line asks for; the CLI builds it, :func:`plan` turns it into frames."""

    command: str
    inputs: list
    output: str | None = None
    files: dict = field(default_factory=dict)  # option name -> None, a spec or a list of specs (read)
    side_outputs: dict = field(default_factory=dict)  # option name -> None or a path (written, e.g. a report)
    options: dict = field(default_factory=dict)
    frames: str | None = None
    missing: str = "error"
    skip_existing: bool = False
    subframes: str | None = None  # blur: sub-frames of each output frame (LIST with two tokens, or N)
    json_log: str | None = None  # --json-log: written by the run, so checked with the outputs

    @cached_property
    def side_patterns(self) -> dict:
        """Each side output's frame pattern (None: a plain file, '-' or not given), parsed once."""
        return {name: find_pattern(path) if path not in (None, "-") else None
                for name, path in self.side_outputs.items()}

    @property
    def no_clobber(self) -> bool:
        """--no-clobber, from the one container that holds it: the write options the writer gets."""
        return no_clobber_of(self.options)


def no_clobber_of(options: dict) -> bool:
    """A command's --no-clobber: its write options' (every writer refuses to replace a file at commit,
    :mod:`rgbaz.io.atomic`; :func:`clobbered` refuses it before the work)."""
    return bool((options.get("write_options") or {}).get("no_clobber"))


def clobbered(req: ShotRequest, output) -> bool:
    """True when ``output`` exists and --no-clobber was given: the frame fails before its work."""
    return req.no_clobber and output not in (None, "-") and os.path.exists(output)


def _clobber_outcome(f, i, total, specs, output) -> Outcome:
    return Outcome(f, i, total, FAILED, specs, output, error=f"{output}: exists and --no-clobber was given",
                   exit_code=2)


@dataclass
class Plan:
    """The frames in order: each a :class:`FrameTask` to run or an :class:`Outcome` already known
    (output exists, input missing)."""

    items: list
    shot: bool  # False: a plain single-frame run (no pattern anywhere): errors are raised as they are
    frames: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    @property
    def tasks(self) -> list[FrameTask]:
        return [i for i in self.items if isinstance(i, FrameTask)]


@dataclass
class _Ref:
    """One file-naming string: where it came from, the input it is attached to (a matte's
    :class:`rgbaz.ops.composite.Attachment`; None otherwise) and its pattern."""

    where: str  # "input" or the option name
    position: int
    raw: str
    attached: object  # the Attachment this spec came from, or None
    pattern: Pattern | None

    def spec(self, frame) -> str:
        return self.raw if self.pattern is None else self.pattern.path(frame)

    def value(self, frame):
        """What the frame's task carries: the spec, or the attachment with this frame's spec."""
        if self.attached is None:
            return self.spec(frame)
        from dataclasses import replace
        return replace(self.attached, value=self.spec(frame))

    def file(self, frame) -> str:
        from ..io import split_spec
        if self.pattern is None:
            return split_spec(self.raw)[0]
        return self.pattern.file(frame)


def _ref(where: str, position: int, value) -> _Ref:
    if isinstance(value, str):
        return _Ref(where, position, value, None, find_pattern(value))
    return _Ref(where, position, value.value, value, find_pattern(value.value))  # a matte: its file's spec


def _refs(req: ShotRequest, with_inputs: bool = True) -> list[_Ref]:
    refs = [_ref("input", k, s) for k, s in enumerate(req.inputs)] if with_inputs else []
    for name, value in req.files.items():
        if value is None:
            continue
        for k, s in enumerate([value] if isinstance(value, str) else value):
            refs.append(_ref(name, k, s))
    return refs


def _disk_summary(patterns) -> str:
    return "; ".join(f"{p.display} has {frame_ranges(p.frames_on_disk())}" for p in patterns)


def frame_numbers(text: str, what: str = "--frames", unit: str = "frames", scope: str = "in one run") -> list[int]:
    """The frame list ``text`` (--frames, --subframes) as numbers: parsed once, and refused past
    :data:`MAX_FRAMES` before a single number is listed (the one place that limit is checked)."""
    fs = frame_set(text, what=what)
    if len(fs) > MAX_FRAMES:
        raise TooManyFrames(f"{what} {text} is {len(fs)} {unit}, more than {MAX_FRAMES} {scope}")
    return [int(f) for f in fs]


def _frame_list(req: ShotRequest, patterns: list[Pattern]) -> list[int]:
    """The frames to make: --frames, else an inline list, else first to last on disk."""
    return _frames_for(req.frames, patterns)


def _frames_for(frames: str | None, patterns: list[Pattern]) -> list[int]:
    if frames is not None:
        try:
            return frame_numbers(frames)
        except TooManyFrames as e:
            raise UsageError(f"{e.message}; on disk: {_disk_summary(patterns) or 'no frame pattern'}") from None
    inline = [p for p in patterns if p.inline]
    if inline:
        lists = {}
        for p in inline:
            numbers = parse_frames(p.inline)
            lists.setdefault(frame_ranges(numbers), (p, numbers))
        if len(lists) > 1:  # which one would win is not for rgbaz to guess
            (a, (pa, _)), (b, (pb, _)) = list(lists.items())[:2]
            raise UsageError(f"the inline frame lists disagree: {pa.text} has {a}, {pb.text} has {b}; give "
                             "the same list, or --frames")
        return next(iter(lists.values()))[1]
    on_disk = set()
    for p in patterns:
        on_disk.update(p.frames_on_disk())
    if not on_disk:
        hint = next((h for h in (p.hint() for p in patterns) if h), "")
        raise InputError("no frames of it on disk" + (f" ({hint})" if hint else ""),
                         patterns[0].display if patterns else None)
    lo, hi = min(on_disk), max(on_disk)
    if hi - lo + 1 > MAX_FRAMES:
        raise UsageError(f"the frames on disk span {lo}-{hi}, more than {MAX_FRAMES} in one run: give --frames")
    return list(range(lo, hi + 1))


def _check_output(req: ShotRequest, out: Pattern | None, frames: list, reads):
    """-o of a shot (and the files every frame writes) against what it reads, before any work."""
    if req.output is None or req.output == "-":
        if req.output == "-" and len(frames) > 1:
            raise UsageError(f"-o -: {len(frames)} frames cannot all go to standard output")
    elif out is None and len(frames) > 1:
        raise UsageError(f"{len(frames)} frames would all be written to one file: give -o a frame pattern "
                         "(e.g. out.####.exr)", req.output)
    _check_side_outputs(req, frames)
    _check_writes(req, out, frames, reads)


def _check_writes(req: ShotRequest, out: Pattern | None, frames, reads, in_place=()):
    """Every file the run writes (each frame's output, side outputs, the JSON log) against every file it
    reads (:func:`rgbaz.io.clash.check_writes`); ``frames`` None: a single-frame run, whose -o may be
    an input (``in_place``)."""
    from ..io.clash import check_writes

    def writes():
        if req.output not in (None, "-"):
            if out is None or frames is None:
                yield req.output, "-o"
            else:
                yield from ((out.path(f), "-o") for f in frames)
        for name, path in req.side_outputs.items():
            if path in (None, "-"):
                continue
            what = "--" + name.replace("_", "-")
            p = req.side_patterns[name] if frames is not None else None
            if p is None:
                yield path, what
            else:
                yield from ((p.path(f), what) for f in frames)
        if req.json_log:
            yield req.json_log, "--json-log"

    views = req.options.get("views") or ()
    if views:  # merge --views: %V/%v in an input name is each view's file (rgbaz.io.paths.view_spec)
        from ..io.paths import view_spec
        reads = [view_spec(r, v) for r in reads for v in views if "%V" in r or "%v" in r] + [
            r for r in reads if "%V" not in r and "%v" not in r]
    check_writes(reads, writes(), in_place)


def _reads(refs: list[_Ref], frames) -> list:
    """The files ``refs`` name over ``frames`` (a static one once)."""
    files = []
    for r in refs:
        if r.pattern is None:
            files.append(r.file(0))
        else:
            files.extend(r.pattern.file(f) for f in frames)
    return files


def output_done(path: str) -> bool:
    """What ``--skip-existing`` skips: an output that exists and is complete and readable
    (:func:`rgbaz.io.validate.is_complete`); a 0-byte, truncated or damaged one is made again."""
    from ..io.validate import is_complete
    return is_complete(path)


def _nearest(frame: int, on_disk: list[int]) -> int | None:
    return min(on_disk, key=lambda g: (abs(g - frame), g)) if on_disk else None


def plan(req: ShotRequest) -> Plan:
    """The frames of ``req``: a plain single task when nothing is a pattern."""
    if req.missing not in MISSING_POLICIES:
        raise UsageError(f"unknown --missing '{req.missing}' (choose from {', '.join(MISSING_POLICIES)})")
    if req.command == "blur" and not req.options.get("vectors"):
        return _plan_blur(req)
    if req.command in CARD_COMMANDS:
        return _plan_cards(req)
    refs = _refs(req)
    patterns = [r.pattern for r in refs if r.pattern is not None]
    out = find_pattern(req.output) if req.output not in (None, "-") else None
    if not patterns and req.frames is None and out is None:
        _check_writes(req, None, None, _reads(refs, ()), in_place=(req.output,))
        return Plan([_task(req, None, 1, 1, list(req.inputs), _plain_files(req), req.output, frozenset())],
                    shot=False)
    if not patterns and req.frames is None:
        raise UsageError("-o is a frame pattern but no input is: give --frames", req.output)
    if not patterns and out is None:
        raise UsageError("--frames was given but no input or -o is a frame pattern (e.g. fg.####.exr)")
    if req.missing == "black" and req.command not in BLACK_OK:
        raise UsageError(f"--missing black makes empty layers; {req.command} takes error or skip")
    frames = _frame_list(req, patterns)
    _check_output(req, out, frames, _reads(refs, frames))
    _check_static(refs)
    disk = {id(p): set(p.frames_on_disk()) for p in patterns}
    sorted_disk = {id(p): sorted(disk[id(p)]) for p in patterns}
    static = frozenset(r.raw for r in refs if r.pattern is None)
    items = []
    total = len(frames)
    for i, f in enumerate(frames, 1):
        specs = [r.spec(f) for r in refs]
        output = out.path(f) if out is not None else req.output
        missing = [r for r in refs if r.pattern is not None and f not in disk[id(r.pattern)]]
        inputs = [r.spec(f) for r in refs if r.where == "input"]
        files = _frame_files(req, refs, f)
        if req.skip_existing and output not in (None, "-") and output_done(output):
            items.append(Outcome(f, i, total, SKIPPED, specs, output, reason="output exists"))
            continue
        black = {}
        if missing:
            names = ", ".join(r.pattern.file(f) for r in missing)
            if req.missing == "skip":
                items.append(Outcome(f, i, total, SKIPPED, specs, output, reason=f"missing input {names}"))
                continue
            if req.missing == "black" and all(r.where == "input" for r in missing):
                for r in missing:
                    like = _nearest(f, sorted_disk[id(r.pattern)])
                    if like is None:
                        break
                    black[r.spec(f)] = r.pattern.path(like)
            if len(black) != len(missing):
                items.append(Outcome(f, i, total, MISSING, specs, output, error=f"{names}: no such file",
                                     exit_code=2))
                continue
        if clobbered(req, output):
            items.append(_clobber_outcome(f, i, total, specs, output))
            continue
        items.append(_task(req, f, i, total, inputs, files, output, static, black))
    return Plan(items, shot=True, frames=frames, notes=_padding_notes(out, patterns, frames))


def _padding_notes(out: Pattern | None, patterns: list, frames: list) -> list[str]:
    """A warning when -o pads frame numbers less than the inputs do (``-o x.#.exr`` over
    ``fg.0001.exr``: rgbaz writes ``x.1.exr``, a single ``#`` being one digit as in Nuke, where
    oiiotool would write ``x.0001.exr``); the names stay as documented (docs/shots.md), the user is told."""
    if out is None or not patterns or not frames:
        return []
    wide = max(patterns, key=lambda p: p.width)
    short = [f for f in frames if len(str(abs(f))) < wide.width]
    if wide.width <= out.width or not short:
        return []
    f = short[0]
    return [f"warning: -o {out.display} pads frame numbers to {out.width} digit{'s' if out.width > 1 else ''} "
            f"and {wide.display} to {wide.width}: frame {f} is written as {os.path.basename(out.file(f))}, "
            f"not {os.path.basename(replace(out, width=wide.width).file(f))} "
            f"(a single # is one digit here; oiiotool reads it as four): -o {out.respelled(wide.width)} pads as "
            "the inputs do"]


def _check_static(refs: list[_Ref]):
    """A static input that does not exist fails every frame: say so once, before any frame runs."""
    for r in refs:
        if r.pattern is None:
            path = r.file(0)
            if path != "-" and not os.path.exists(path):
                raise InputError("no such file", path)


def _plain_files(req: ShotRequest) -> dict:
    return {k: (tuple(v) if isinstance(v, list) else v) for k, v in req.files.items()}


def _frame_files(req: ShotRequest, refs: list[_Ref], frame) -> dict:
    files = {}
    for name, value in req.files.items():
        if value is None:
            files[name] = None
            continue
        mine = [r.value(frame) for r in refs if r.where == name]
        files[name] = mine[0] if isinstance(value, str) else tuple(mine)
    return files


def _check_side_outputs(req: ShotRequest, frames: list):
    for name, path in req.side_outputs.items():
        if path not in (None, "-") and req.side_patterns[name] is None and len(frames) > 1:
            raise UsageError(f"{len(frames)} frames would all write this one file: give it a frame pattern "
                             f"too (--{name.replace('_', '-')})", path)


def _side_outputs(req: ShotRequest, frame) -> dict:
    out = {}
    for name, path in req.side_outputs.items():
        p = req.side_patterns[name] if frame is not None else None
        out[name] = p.path(frame) if p is not None else path
    return out


def _task(req, frame, index, total, inputs, files, output, static, black=None) -> FrameTask:
    files = {**files, **_side_outputs(req, frame)}
    return FrameTask(req.command, frame, index, total, tuple(inputs), output, files, dict(req.options),
                     static, dict(black or {}))


# --------------------------------------------------------------------------- blur

def _subframe_mode(req: ShotRequest, two: list) -> tuple:
    """How an output frame's sub-frames are named: ("index", the --subframes indices or None: those
    on disk) for inputs with two tokens (``two``: :func:`split_two_tokens` of each input; frame, sub-frame
    index), ("step", N) for one token counting sub-frames."""
    if any(t is not None for t in two):
        if not all(t is not None for t in two):
            raise UsageError("give every sub-frame input the same two tokens (frame, then sub-frame index)")
        if req.subframes is None:
            return "index", None
        # the sub-frame list is --subframes, and says so when it is wrong
        return "index", frame_numbers(req.subframes, what="--subframes", unit="sub-frames", scope="per frame")
    if req.subframes is None:
        raise UsageError("-o is a frame pattern: say how each frame's sub-frames are named, with a second "
                         "token (sub.####.@@.exr: frame, sub-frame index) or --subframes N (sub-frames "
                         "numbered N per frame)")
    try:
        n = int(req.subframes)
    except ValueError:
        raise UsageError(f"--subframes {req.subframes}: with one frame token it is a count N (sub-frames of "
                         "frame F are numbered F*N ... F*N+N-1)") from None
    if n < 1:
        raise UsageError("--subframes N: N must be at least 1")
    if n > MAX_FRAMES:  # every output frame reads N files: a mistyped N would list billions of names
        raise UsageError(f"--subframes {n}: more than {MAX_FRAMES} sub-frames per frame")
    return "step", n


def _two_token_rx(text: str) -> re.Pattern:
    from ..core.sequence import _TOKEN
    parts, last = [], 0
    for m in _TOKEN.finditer(os.path.basename(text)):
        parts.append(re.escape(os.path.basename(text)[last:m.start()]))
        parts.append(r"(-?\d+)")
        last = m.end()
    parts.append(re.escape(os.path.basename(text)[last:]))
    return re.compile("".join(parts) + r"\Z")


def _with_head(sub: Pattern, text: str) -> Pattern:
    """``sub`` (the sub-frame pattern of one frame) for the frame whose one-token name is ``text``: what
    follows the head (the token, the tail, the selector) is the same for every frame."""
    from dataclasses import replace

    rest = len(sub.text) - len(sub.head)
    return replace(sub, text=text, head=text[:len(text) - rest])


def _plan_blur(req: ShotRequest) -> Plan:
    out = find_pattern(req.output) if req.output not in (None, "-") else None
    file_refs = _refs(req, with_inputs=False)
    if req.missing == "black":
        raise UsageError("--missing black makes empty layers; blur takes error or skip")
    if out is None:
        return _plan_blur_single(req, file_refs)
    frame_pats = [split_two_tokens(s) for s in req.inputs]
    mode, arg = _subframe_mode(req, frame_pats)
    _check_static(file_refs)
    if mode == "index":
        if req.frames is not None:
            frames = _frame_list(req, [])
        else:
            seen = set()
            for s in req.inputs:
                rx = _two_token_rx(s)
                folder = os.path.dirname(s) or "."
                try:
                    names = os.listdir(folder)
                except OSError:
                    names = []
                seen.update(int(m.group(1)) for m in map(rx.match, names) if m)
            if not seen:
                raise InputError("no sub-frames of it on disk", req.inputs[0])
            frames = list(range(min(seen), max(seen) + 1))
    else:
        pats = [find_pattern(s) for s in req.inputs]
        if any(p is None for p in pats):
            raise UsageError("--subframes N needs every sub-frame input to be a frame pattern")
        if req.frames is not None:
            frames = _frame_list(req, pats)
        else:
            on = set()
            for p in pats:
                on.update(g // arg for g in p.frames_on_disk())
            if not on:
                raise InputError("no sub-frames of it on disk", pats[0].display)
            frames = list(range(min(on), max(on) + 1))
    from ..io import split_spec
    frame_specs = []
    # each input's sub-frame token, parsed once (the first frame's): another frame's differs in its head only
    subs = [find_pattern(fp.path(frames[0])) for fp in frame_pats] if mode == "index" and frames else []
    for f in frames:
        if mode == "index":
            specs = []
            for fp, sub0 in zip(frame_pats, subs, strict=True):
                sub = _with_head(sub0, fp.path(f))
                idx = arg if arg is not None else sub.frames_on_disk()
                specs.extend(sub.path(k) for k in idx)
        else:
            specs = [p.path(f * arg + k) for p in pats for k in range(arg)]
        frame_specs.append(specs)
    _check_output(req, out, frames, [split_spec(s)[0] for specs in frame_specs for s in specs]
                  + _reads(file_refs, frames))
    static = frozenset(r.raw for r in file_refs if r.pattern is None)
    items, total = [], len(frames)
    for i, (f, specs) in enumerate(zip(frames, frame_specs, strict=True), 1):
        output = out.path(f)
        files = _frame_files(req, file_refs, f)
        all_specs = specs + [s for s in files.values() if isinstance(s, str)]
        if req.skip_existing and output_done(output):
            items.append(Outcome(f, i, total, SKIPPED, all_specs, output, reason="output exists"))
            continue
        missing = [s for s in specs if not os.path.exists(split_spec(s)[0])]
        missing += [r.file(f) for r in file_refs if r.pattern is not None and not os.path.exists(r.file(f))]
        if not specs:
            missing.append(f"the sub-frames of frame {f}")
        if missing:
            names = ", ".join(missing[:3]) + (f" and {len(missing) - 3} more" if len(missing) > 3 else "")
            if req.missing == "skip":
                items.append(Outcome(f, i, total, SKIPPED, all_specs, output, reason=f"missing input {names}"))
            else:
                items.append(Outcome(f, i, total, MISSING, all_specs, output, error=f"{names}: no such file",
                                     exit_code=2))
            continue
        if clobbered(req, output):
            items.append(_clobber_outcome(f, i, total, all_specs, output))
            continue
        items.append(_task(req, f, i, total, specs, files, output, static))
    return Plan(items, shot=True, frames=frames)


def _plan_blur_single(req: ShotRequest, file_refs) -> Plan:
    """One blurred frame from sub-frames: patterned inputs are expanded over --frames (the sub-frame
    numbers), or over the sub-frames on disk; a missing sub-frame is an error (or, with
    --missing skip, left out with a warning)."""
    from ..io import split_spec

    if any(r.pattern is not None for r in file_refs):
        raise UsageError("a frame pattern in a file option needs -o to be a frame pattern too")
    pats = {s: find_pattern(s) for s in req.inputs}
    patterned = [p for p in pats.values() if p is not None]
    if req.frames is not None and not patterned:
        raise UsageError("--frames was given but no input is a frame pattern (e.g. sub.####.exr)")
    notes = []
    specs = list(req.inputs)
    if patterned:
        frames = _frame_list(req, patterned)
        specs = []
        for s in req.inputs:
            p = pats[s]
            specs.extend([s] if p is None else [p.path(f) for f in frames])
        missing = [s for s in specs if s != "-" and not os.path.exists(split_spec(s)[0])]
        if missing:
            more = f" ({len(missing) - 1} more sub-frame(s) missing too)" if len(missing) > 1 else ""
            if req.missing != "skip":
                raise InputError(f"no such file{more}", missing[0])
            notes.append(f"warning: {len(missing)} sub-frame(s) missing, left out (--missing skip): "
                         f"{', '.join(missing[:3])}" + (f" and {len(missing) - 3} more" if len(missing) > 3 else ""))
            specs = [s for s in specs if s not in set(missing)]
            if not specs:
                raise InputError("no sub-frames on disk", patterned[0].display)
    _check_writes(req, None, None, [split_spec(s)[0] for s in specs] + _reads(file_refs, ()),
                  in_place=(req.output,))
    return Plan([_task(req, None, 1, 1, specs, _plain_files(req), req.output, frozenset())], shot=False,
                notes=notes)


# --------------------------------------------------------------------------- card, cards

#: commands that make layers from card specifications rather than read them (:func:`_plan_cards`)
CARD_COMMANDS = ("card", "cards")


def _card_times(req: ShotRequest, out: Pattern | None) -> list[tuple]:
    """(number in the output's name or None, time the cards are evaluated at, frame of the reference)
    of each file a card command writes:

    * ``--frames``: one file per frame through the output pattern (``card.####.exr``);
    * ``--time T``: one file at that (fractional) time;
    * ``--subframes N`` with one frame or time ``T``: N files numbered 1..N through the pattern, at the
      centres of N equal slices of ``[T - 0.5, T + 0.5)`` (what ``rgbaz blur OUT.####.exr --frames 1-N``
      takes with its default shutter).

    An animated card (a loop or a path) needs a time; a still one is rendered at time 0.
    """
    from ..ops.cardspec import frame_of

    o = req.options
    time, subframes = o.get("time"), o.get("subframes")
    if req.frames is not None and time is not None:
        raise UsageError("give --frames or --time, not both")
    if time is not None and not math.isfinite(time):
        raise UsageError(f"--time must be a finite number, not {time}")
    nums = None
    if req.frames is not None:
        nums = frame_numbers(req.frames)
    if subframes is not None:
        if subframes < 1:
            raise UsageError("--subframes must be at least 1")
        if subframes > MAX_FRAMES:
            raise UsageError(f"--subframes {subframes} is more than {MAX_FRAMES} files in one run")
        if nums is not None:
            if len(nums) != 1:
                raise UsageError("--subframes renders the sub-frames of one frame: give one frame or --time")
            time = float(nums[0])
        if time is None:
            raise UsageError("--subframes needs the frame time: give --time T or --frames F")
        if out is None:
            raise UsageError(f"--subframes writes {subframes} files: -o must be a pattern (e.g. sub.####.exr)")
        return [(k + 1, time - 0.5 + (k + 0.5) / subframes, frame_of(time)) for k in range(subframes)]
    if nums is not None:
        if out is None and len(nums) != 1:
            raise UsageError("--frames with several frames needs an output pattern (e.g. card.####.exr)")
        return [(f, float(f), f) for f in nums]
    if out is not None:
        raise UsageError("-o is a frame pattern: give --frames (one file per frame) or --subframes N "
                         "(the sub-frames of one frame)", req.output)
    if time is not None:
        return [(None, float(time), frame_of(time))]
    if any(s.animated for s in o["specs"]):
        raise UsageError("an animated card (--loop or --path) needs --frames or --time")
    return [(None, 0.0, 0)]


def _plan_cards(req: ShotRequest) -> Plan:
    """The files of ``card`` and ``cards``: one task per frame or sub-frame (:func:`_card_times`), each
    naming the reference it is rendered against (``--like``, a pattern gives each frame its own) and
    the textures its cards show at its time (a sprite loop's files are listed here, once)."""
    out = find_pattern(req.output) if req.output not in (None, "-") else None
    times = _card_times(req, out)
    like = req.files["like"]
    like_pattern = find_pattern(like)
    if like_pattern is None and not os.path.exists(_split_spec_path(like)):
        raise InputError("no such file", _split_spec_path(like))
    specs = req.options["specs"]
    for s in specs:
        if s.loop is None and not os.path.exists(s.image):
            raise InputError("no such texture file", s.image)
    lists = tuple(req.files.get("lists") or ())
    shot = out is not None
    items, total = [], len(times)
    for i, (number, time, frame) in enumerate(times, 1):
        ref = like_pattern.path(frame) if like_pattern is not None else like
        sprites, textures = [], []
        for s in specs:
            f = s.texture_at(time)
            if f not in textures:
                textures.append(f)
            sprites.append(textures.index(f))
        files = dict(like=ref, textures=tuple(textures), lists=lists)
        output = out.path(number) if out is not None else req.output
        inputs = [ref, *textures, *lists]
        if shot and req.skip_existing and output_done(output):
            items.append(Outcome(number, i, total, SKIPPED, inputs, output, reason="output exists"))
            continue
        if shot and clobbered(req, output):
            items.append(_clobber_outcome(number, i, total, inputs, output))
            continue
        options = dict(req.options, time=time, sprites=tuple(sprites))
        items.append(FrameTask(req.command, number, i, total, (), output, files, options))
    # what every frame reads and writes, checked as every command's are (rgbaz.io.clash); a single
    # frame's -o is no exception here: a card reads its reference and textures lazily, while rendering
    from ..io.clash import check_writes

    reads = [_split_spec_path(f) for i in items for f in (i.all_inputs() if isinstance(i, FrameTask) else i.inputs)]
    writes = [(i.output, "-o") for i in items if i.output not in (None, "-")]
    check_writes(reads, writes + ([(req.json_log, "--json-log")] if req.json_log else []))
    notes = []
    if req.command == "cards":
        notes.append(f"log: cards: {len(specs)} card{'s' if len(specs) != 1 else ''}, {total} "
                     f"file{'s' if total != 1 else ''} to write")
    return Plan(items, shot=shot, frames=[t[0] for t in times] if shot else [], notes=notes)


def _split_spec_path(spec: str) -> str:
    from ..io import split_spec
    return split_spec(spec)[0]


# --------------------------------------------------------------------------- listing (info)

def listing(names, frames: str | None = None) -> list[tuple[str, str | None]]:
    """Files named by ``names`` (patterns expanded over ``frames`` or the frames on disk), each with
    None or what is wrong with it ("no such file" for a frame missing from the range)."""
    pats = {n: find_pattern(n) for n in names}
    patterned = [p for p in pats.values() if p is not None]
    if frames is not None and not patterned:
        raise UsageError("--frames was given but no file is a frame pattern (e.g. render.####.exr)")
    given = _frames_for(frames, patterned) if frames is not None else None  # --frames: parsed once for all
    out = []
    for n in names:
        p = pats[n]
        if p is None:
            out.append((n, None))
            continue
        wanted = given if given is not None else _frames_for(None, [p])
        on = set(p.frames_on_disk())
        out.extend((p.path(f), None if f in on else "no such file") for f in wanted)
    return out
