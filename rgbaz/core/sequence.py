"""Frame-numbered file patterns and frame lists, parsed with ``fileseq``.

Renderers and farms write one file per (sub-)frame; a pattern names them
all.  A frame token is

* ``####`` or ``@@@@``: one zero-padded digit per character, as Nuke and
  Houdini users write it (``fg.####.exr`` is ``fg.0007.exr`` for frame 7);
  a single ``#`` is therefore *one* digit, unpadded (``fg.#.exr`` is
  ``fg.7.exr``).  oiiotool and fileseq's default read a single ``#`` as
  four digits: write ``####`` for that.
* ``%04d`` (printf style; ``%d`` is unpadded) or Houdini's ``$F4``;
* any of these after an inline frame list, ``fg.1001-1100#.exr``, which
  also says which frames the input has.

A frame list is ``1001-1100``, ``1001-1100x2`` (every second),
``1,5,9-12``, ``10-1`` (descending) or one number; negative frames are
``-3--1``; the syntax is the one oiiotool, Nuke and fileseq share.  Spaces
separate frames as commas do (``1001-1003 1005``, as Deadline writes
frame lists).  Frame
numbers are formatted with the sign outside the padding (``@@`` of -3 is
``-03``).  An input without a token is not a pattern: it is the same file
for every frame.

>>> expand_pattern("sub.####.exr", parse_frames("1-3"))
['sub.0001.exr', 'sub.0002.exr', 'sub.0003.exr']
>>> expand_pattern("sub.%03d.exr", [7])
['sub.007.exr']
>>> find_pattern("fg.1001-1100#.exr").path(1005), find_pattern("plate.exr")
('fg.1005.exr', None)
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass

from .errors import UsageError

#: the most frames one run takes; a longer list is a mistake to report before anything is expanded
MAX_FRAMES = 100_000

# a frame token in a file name; fileseq knows one token per name, this finds a second one (blur's
# sub-frame index) and tells a token from digits that merely look like a frame number
_TOKEN = re.compile(r"%0?(\d*)d|#+|@+|\$F\d*")


def _fileseq():
    """fileseq, imported when a name has a frame token (its parser costs start-up time a plain
    single-frame command should not pay)."""
    import fileseq
    return fileseq


def pad_style():
    """``#`` is one digit (Nuke, Houdini), not fileseq's default of four."""
    return _fileseq().PAD_STYLE_HASH1


def _has_token(text: str) -> bool:
    return _TOKEN.search(text) is not None


def is_pattern(name: str) -> bool:
    """True when ``name`` holds a frame-number token (``#``, ``@``, ``%0Nd`` or ``$F``)."""
    return _has_token(name)


# --------------------------------------------------------------------------- frame lists

class TooManyFrames(UsageError):
    """A frame list longer than one run takes (:data:`MAX_FRAMES`)."""


def frame_set(text: str, what: str = "--frames"):
    """The frames of ``text`` as a :class:`fileseq.FrameSet`, which holds ranges, not lists:
    ``1-99999999`` costs nothing until it is iterated (callers check ``len`` first).  Order is kept,
    a repeated frame counts once."""
    fileseq = _fileseq()
    text = _separators(text)
    try:
        if not text or not fileseq.FrameSet.isFrameRange(text):
            raise fileseq.ParseException(text)
        fs = fileseq.FrameSet(text)
    except fileseq.MaxSizeException:
        raise TooManyFrames(f"{what} {text}: more than {MAX_FRAMES} frames in one run") from None
    except fileseq.ParseException:
        raise UsageError(f"bad frame list '{text}' (use e.g. 1001-1100, 1001-1100x2 or 1,3,5)") from None
    try:
        sub = fs.hasSubFrames()
    except ArithmeticError:  # numbers beyond fileseq's decimal context (some 30 digits)
        sub = None
    if sub is None:
        raise UsageError(f"{what} {text}: frame numbers out of range")
    if sub:
        raise UsageError(f"{what} {text}: frame numbers are whole numbers")
    return fs


_JOIN = re.compile(r"\s*(-\s+|[xy:])\s*")  # "1001 - 1010", "1-9 x 2": spaces inside one range
_SEPARATE = re.compile(r"[\s,]+")


def _separators(text) -> str:
    """Spaces separate frames as commas do (Deadline writes ``1001-1003 1005``); spaces inside one
    range (``1001 - 1010``, ``1-9 x2``) are dropped.  A ``-`` right before a number and after a space
    starts a negative frame (``1 -3`` is 1 and -3).

    >>> _separators(" 1001 1003"), _separators("1001-1003 1005"), _separators("1001 - 1010, 1-9 x 2")
    ('1001,1003', '1001-1003,1005', '1001-1010,1-9x2')
    >>> _separators("1 -3"), _separators("-3--1")
    ('1,-3', '-3--1')
    """
    text = _JOIN.sub(lambda m: m.group(1).strip(), str(text).strip())
    return _SEPARATE.sub(",", text).strip(",")


def parse_frames(text: str, limit: int = MAX_FRAMES) -> list[int]:
    """Frame numbers of ``1-64``, ``1-64x2``, ``10-1`` (descending), ``1,3,5-9``; order kept.

    >>> parse_frames("1-7x3,10")
    [1, 4, 7, 10]
    """
    fs = frame_set(text)
    if len(fs) > limit:
        raise TooManyFrames(f"frame list '{text}' has {len(fs)} frames, more than {limit} in one run")
    return [int(f) for f in fs]


def frame_ranges(frames) -> str:
    """``[1, 2, 3, 5, 9, 10]`` -> ``'1-3,5,9-10'`` (for messages)."""
    frames = sorted(set(int(f) for f in frames))
    return _fileseq().FrameSet.framesToFrameRange(frames, sort=False, compress=True) if frames else "none"


# --------------------------------------------------------------------------- patterns

@dataclass(frozen=True)
class Pattern:
    """One frame token in a name: ``head + frame + tail``, the ``:NAME`` selector kept apart, and
    the inline frame list if the name had one."""

    text: str
    head: str
    width: int
    tail: str
    selector: str = ""
    inline: str | None = None

    def file(self, frame: int) -> str:
        """The file of ``frame`` (without a ``:NAME`` selector)."""
        f = int(frame)
        return f"{self.head}{'-' if f < 0 else ''}{abs(f):0{self.width}d}{self.tail}"

    def path(self, frame: int) -> str:
        """The input spec of ``frame``: its file and the selector."""
        return self.file(frame) + self.selector

    @property
    def display(self) -> str:
        """The pattern as the user wrote it, without an inline frame list."""
        return self.text if not self.inline else self.text.replace(self.inline, "", 1)

    def frames_on_disk(self) -> list[int]:
        """Every frame whose file exists, ascending: one directory listing, nothing expanded.

        A file counts only if formatting its number gives its name back
        (``fg.7.exr`` is not frame 7 of ``fg.####.exr``).
        """
        return sorted(f for f, name in self._numbered() if os.path.basename(self.file(f)) == name)

    def _numbered(self) -> list[tuple[int, str]]:
        """``(number, file)`` of every file in the folder that is head + a number + tail, any padding."""
        folder, head_name = os.path.split(self.head)
        name_rx = re.compile(re.escape(head_name) + r"(-?\d+)" + re.escape(self.tail) + r"\Z")
        try:
            entries = os.listdir(folder or ".")
        except OSError:
            return []
        return [(int(m.group(1)), e) for e in entries if (m := name_rx.match(e))]


    def other_widths(self) -> list[tuple[int, str]]:
        """The files of this pattern's folder that only the padding keeps out of it, as
        ``(frame, file)`` ascending (``sub.0001.exr`` for ``sub.#.exr``): what a pattern that finds
        no frame should point at."""
        return sorted(x for x in self._numbered() if os.path.basename(self.file(x[0])) != x[1])

    def hint(self) -> str:
        """What is on disk when the pattern finds no frame: the files that differ only in padding and
        the pattern that names them (``sub.0001.exr … sub.0010.exr (10 files): the pattern is
        sub.####.exr``), or "" when there are none."""
        near = self.other_widths()
        if not near:
            return ""
        widths = {len(name) - len(os.path.basename(self.head)) - len(self.tail) - (f < 0) for f, name in near}
        span = near[0][1] if len(near) == 1 else f"{near[0][1]} … {near[-1][1]} ({len(near)} files)"
        if len(widths) != 1:
            return f"on disk: {span}, with different paddings"
        return f"on disk: {span}; the pattern for them is {self.respelled(widths.pop())}"

    def respelled(self, width: int) -> str:
        """The pattern as written with its frame token as ``width`` ``#`` (``sub.#.exr`` -> ``sub.####.exr``)."""
        base = self.display
        token = list(_TOKEN.finditer(base))
        return base[:token[-1].start()] + "#" * width + base[token[-1].end():] if token else base


def _split_part(name: str) -> tuple[str, str]:
    """``fg.####.exr:left`` -> (``fg.####.exr``, ``:left``): the part/prefix selector stays outside."""
    base, sep, sel = name.rpartition(":")
    if sep and base and sel and "/" not in sel and _has_token(base) and not _has_token(sel):
        return base, ":" + sel
    return name, ""


def find_pattern(name: str) -> Pattern | None:
    """The frame pattern of ``name``, or None for a plain file name.

    ``FILE:NAME`` keeps NAME outside the pattern.  A file that exists under
    its literal name is never a pattern.
    """
    if not _has_token(name) or os.path.exists(name):
        return None
    fileseq = _fileseq()
    path, selector = _split_part(name)
    try:
        seq = fileseq.FileSequence(path, pad_style=pad_style())
    except fileseq.FileSeqException:
        seq = None
    pad = seq.padding() if seq is not None else ""
    if seq is None or not pad or pad not in path or _has_token(seq.dirname()) or _has_token(seq.basename()):
        tokens = _TOKEN.findall(path)
        raise UsageError(f"'{name}': cannot tell which part is the frame number "
                         f"({'one frame token, in the file name' if tokens else 'no frame token'} is needed)")
    if "." in pad:
        raise UsageError(f"'{name}': sub-frame numbers ({pad}) are not frame tokens; name sub-frames by an "
                         "index (see rgbaz blur --help)")
    if pad.startswith("%") and not re.fullmatch(r"%0?\d*d", pad):
        raise UsageError(f"'{name}': bad printf token {pad}")
    width = fileseq.getPaddingNum(pad, pad_style=pad_style())
    inline = seq.frameRange() or None
    if inline:
        frame_set(inline, what=f"'{name}':")  # a bad inline list is bad usage, said before any work
    if "/" in seq.extension() or os.sep in seq.extension():
        raise UsageError(f"'{name}': the frame token must be in the file name, not in a folder name")
    return Pattern(name, seq.dirname() + seq.basename(), width, seq.extension(), selector, inline)


def expand_pattern(pattern: str, frames) -> list[str]:
    """One file name per frame; the frame token of ``pattern`` is replaced."""
    p = _last_token_pattern(pattern)
    return [p.path(f) for f in frames]


def _last_token_pattern(pattern: str) -> Pattern:
    matches = list(_TOKEN.finditer(pattern))
    if not matches:
        raise UsageError(f"'{pattern}' has no frame token (#, @ or %04d)")
    m = matches[-1]
    tok = m.group(0)
    width = _fileseq().getPaddingNum(tok, pad_style=pad_style())
    return Pattern(pattern, pattern[:m.start()], width, pattern[m.end():])


def split_two_tokens(pattern: str) -> Pattern | None:
    """A name with two frame tokens (``sub.####.@@.exr``: the frame, then a sub-frame index) -> the
    pattern of its first token, whose :meth:`Pattern.path` is the one-token pattern of that frame's
    sub-frames (``sub.1001.@@.exr``); None when there are fewer than two.  Used by ``rgbaz blur``.

    >>> split_two_tokens("sub.####.@@.exr").path(1001)
    'sub.1001.@@.exr'
    """
    folder = len(os.path.dirname(pattern))
    matches = list(_TOKEN.finditer(pattern, folder))
    if len(matches) < 2:
        return None
    if len(matches) > 2:
        raise UsageError(f"'{pattern}': at most two frame tokens (frame, sub-frame index)")
    m = matches[0]
    width = _fileseq().getPaddingNum(m.group(0), pad_style=pad_style())
    return Pattern(pattern, pattern[:m.start()], width, pattern[m.end():])


def expand_inputs(names, frames: str | None) -> list[str]:
    """File names with patterns expanded over ``frames``; plain names are kept as they are.

    A pattern without ``frames`` (or ``frames`` without any pattern) is a
    usage error: the caller decides which frames exist (see
    :mod:`rgbaz.shot`), this function only names them.
    """
    names = list(names)
    # a file that exists under its literal name is never a pattern
    patterned = [n for n in names if is_pattern(n) and not os.path.exists(n)]
    if frames is None:
        if patterned:
            raise UsageError(f"'{patterned[0]}' is a frame pattern: give --frames (e.g. --frames 1-64)")
        return names
    if not patterned:
        raise UsageError("--frames was given but no input is a frame pattern (e.g. sub.####.exr)")
    nums = parse_frames(frames)
    out: list[str] = []
    for n in names:
        out.extend(expand_pattern(n, nums) if n in patterned else [n])
    return out
