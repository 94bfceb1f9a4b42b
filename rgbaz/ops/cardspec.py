"""Cards as the user gives them: specifications, keyframed paths, sprite loops and card lists.

A :class:`CardSpec` is one card of ``rgbaz card``'s options or of a card
list (:func:`read_card_list`); the card operation (:mod:`rgbaz.ops.cards`)
places and renders them.  Animation: a sprite loop (:class:`Loop`) picks
the texture by frame, wrapping around; keyframed positions
(:class:`Keyframes`) are interpolated linearly, also at fractional times
(sub-frames for ``rgbaz blur``).
"""
from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass

import numpy as np

from ..core.camera import parse_floats
from ..core.errors import InputError, UsageError
from ..core.formats import ANCHOR_ALIASES, ANCHORS, COLORSPACES, FACINGS

#: the largest size and distance from the origin a card takes: double precision keeps 16 digits, so a card
#: larger than this (or placed farther) has texture coordinates, depths and products that round to
#: nothing or overflow; no scene needs more
MAX_WORLD = 1e15

__all__ = ["ANCHORS", "COLORSPACES", "FACINGS", "CardSpec", "Keyframes", "Loop", "frame_of", "parse_size",
           "read_card_list", "spec_from_entry"]


@dataclass
class CardSpec:
    """One card as the user gives it (``rgbaz card`` flags, or one entry of a card list)."""

    image: str | None = None
    loop: str | None = None
    loop_offset: int = 0
    at: tuple | None = None
    path: Keyframes | None = None
    size: tuple = (1.0, None)
    anchor: str = "center"
    facing: str = "camera"
    normal: tuple | None = None
    up: tuple = (0.0, 1.0, 0.0)
    roll: float = 0.0
    color: tuple = (1.0, 1.0, 1.0)
    opacity: float = 1.0
    colorspace: str = "auto"
    label: str = "card"

    def validate(self) -> None:
        where = f"{self.label}: " if self.label != "card" else ""
        if (self.image is None) == (self.loop is None):
            raise UsageError(f"{where}give an image or a loop pattern (one of them)")
        if self.at is None and self.path is None:
            raise UsageError(f"{where}give a position (--at X,Y,Z) or keyframes (--path FILE)")
        self.anchor = ANCHOR_ALIASES.get(self.anchor, self.anchor)
        if self.anchor not in ANCHORS:
            raise UsageError(f"{where}unknown anchor '{self.anchor}' (choose from {', '.join(ANCHORS)})")
        if self.facing not in FACINGS:
            raise UsageError(f"{where}unknown facing '{self.facing}' (choose from {', '.join(FACINGS)})")
        if self.facing == "fixed" and self.normal is None:
            raise UsageError(f"{where}facing 'fixed' needs a normal (--normal X,Y,Z)")
        if self.normal is not None and not _length(self.normal) > 0:
            raise UsageError(f"{where}the normal must not be zero")
        if not _length(self.up) > 0:
            raise UsageError(f"{where}the up axis must not be zero")
        # a direction only matters by its direction: huge components (1e300) would overflow its length
        self.normal = _tame(self.normal)
        self.up = _tame(self.up)
        if self.facing == "fixed":
            n = np.asarray(self.normal, np.float64) / _length(self.normal)
            u = np.asarray(self.up, np.float64) / _length(self.up)
            side = u - (u @ n) * n
            if not np.sqrt(side @ side) > 1e-9:
                raise UsageError(f"{where}the card's normal (--normal) is parallel to its up axis (--up): "
                                 "give another --up or --normal")
        w, h = self.size
        got = f"{w:g}{'' if h is None else f',{h:g}'}"
        if not all(math.isfinite(v) for v in (w, h) if v is not None):
            raise UsageError(f"{where}the size must be a finite number of world units (got {got})")
        if not (w > 0) or (h is not None and not h > 0):
            raise UsageError(f"{where}the size must be positive (got {got}): a card of zero size covers nothing")
        if max(v for v in (w, h) if v is not None) > MAX_WORLD:
            raise UsageError(f"{where}the size {got} is more than {MAX_WORLD:g} world units: beyond what a card's "
                             "placement keeps exactly (its texture would be lost to rounding)")
        for what, points in (("--at", [self.at] if self.at is not None else []),
                             ("the keyframes", self.path.points if self.path is not None else [])):
            if any(not np.all(np.abs(np.asarray(p, np.float64)) <= MAX_WORLD) for p in points):
                raise UsageError(f"{where}{what}: a position more than {MAX_WORLD:g} world units from the "
                                 "origin is beyond what a card's placement keeps exactly")
        if not math.isfinite(self.roll):
            raise UsageError(f"{where}the roll must be a finite angle")
        if not (0.0 <= self.opacity <= 1.0):
            raise UsageError(f"{where}the opacity must be between 0 and 1, got {self.opacity}")
        if len(self.color) != 3 or not all(math.isfinite(c) for c in self.color):
            raise UsageError(f"{where}the color wants three finite numbers R,G,B")
        if self.colorspace not in COLORSPACES:
            raise UsageError(f"{where}unknown texture colour space '{self.colorspace}' "
                             f"(choose from {', '.join(COLORSPACES)})")

    @property
    def animated(self) -> bool:
        return self.loop is not None or self.path is not None

    def texture_at(self, time: float) -> str:
        if self.loop is None:
            return self.image
        return Loop.of(self.loop).file_at(frame_of(time), self.loop_offset)

    def position_at(self, time: float) -> np.ndarray:
        if self.path is not None:
            return self.path.at(time)
        return np.asarray(self.at, np.float64)


def _length(v) -> float:
    """The length of a direction, without overflow (a direction of 1e300s is as good as any)."""
    v = np.asarray(v, np.float64)
    big = float(np.max(np.abs(v))) if v.size else 0.0
    return big * float(np.sqrt(np.sum((v / big) ** 2))) if big > 0 and math.isfinite(big) else big


def read_text(path: str, what: str) -> str:
    """A text file (UTF-8), or the InputError naming it: unreadable, or not text."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except OSError as e:
        raise InputError(f"cannot read {what}: {e.strerror or e}", path) from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise InputError(f"{what} is not UTF-8 text (byte 0x{raw[e.start]:02x} at offset {e.start})", path) from None


def parse_json(text: str, path: str):
    """JSON, or the InputError naming the file: not JSON, nested too deeply for the parser, or a
    number too long to convert."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(f"not valid JSON: {e}", path) from None
    except RecursionError:
        raise InputError("not valid JSON here: nested too deeply (lists or objects inside each other "
                         "thousands of times)", path) from None
    except ValueError:  # an integer of more digits than Python converts (4300)
        raise InputError("not valid JSON here: a number with thousands of digits", path) from None


def _tame(v):
    """``v``, or the same direction with its largest component 1 when squaring it would overflow."""
    if v is None:
        return v
    big = float(np.max(np.abs(np.asarray(v, np.float64))))
    return tuple(float(c) / big for c in v) if big > 1e150 else v


def frame_of(time: float) -> int:
    """The frame whose interval ``[F - 0.5, F + 0.5)`` holds ``time`` (sub-frames use their frame's sprite)."""
    return int(math.floor(time + 0.5))

# --------------------------------------------------------------------------- keyframes and loops

@dataclass
class Keyframes:
    """Keyframed world positions, linearly interpolated; held constant before the first and after the last key."""

    frames: np.ndarray
    points: np.ndarray
    source: str = ""

    def at(self, time: float) -> np.ndarray:
        return np.array([np.interp(float(time), self.frames, self.points[:, k]) for k in range(3)])

    @classmethod
    def from_rows(cls, rows, source: str) -> Keyframes:
        if not rows:
            raise InputError("no keyframes (want lines of frame,x,y,z)", source)
        arr = np.asarray(rows, np.float64)
        if arr.ndim != 2 or arr.shape[1] != 4 or not np.all(np.isfinite(arr)):
            raise InputError("keyframes must be finite frame,x,y,z", source)
        order = np.argsort(arr[:, 0], kind="stable")
        arr = arr[order]
        if np.any(np.diff(arr[:, 0]) == 0):
            dup = arr[1:, 0][np.diff(arr[:, 0]) == 0][0]
            raise InputError(f"frame {dup:g} is keyed twice", source)
        return cls(arr[:, 0].copy(), arr[:, 1:].copy(), source)

    @classmethod
    def read(cls, path: str) -> Keyframes:
        """CSV (``frame,x,y,z`` per line; ``#`` comments and a header line are skipped) or JSON."""
        text = read_text(path, "the keyframe file")
        if path.lower().endswith(".json") or text.lstrip()[:1] in ("[", "{"):
            return cls.from_json(parse_json(text, path), path)
        rows = []
        for n, line in enumerate(text.splitlines(), 1):
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            parts = [p for p in re.split(r"[,;\s]+", line) if p]
            try:
                vals = [float(p) for p in parts]
            except ValueError:
                if not rows:
                    continue  # a header line
                raise InputError(f"line {n}: not numbers: '{line}'", path) from None
            if len(vals) != 4:
                raise InputError(f"line {n}: want frame,x,y,z, got {len(vals)} values", path)
            rows.append(vals)
        return cls.from_rows(rows, path)

    @classmethod
    def from_json(cls, data, source: str) -> Keyframes:
        """``[[f, x, y, z], ...]``, ``[{"frame": f, "x": .., "y": .., "z": ..} | {"frame": f, "at": [..]}]``,
        or either under a ``"keys"`` member."""
        if isinstance(data, dict):
            data = data.get("keys", data.get("path"))
        if not isinstance(data, list):
            raise InputError("keyframes JSON wants a list of [frame, x, y, z] or {frame, x, y, z}", source)
        rows = []
        for k, e in enumerate(data):
            try:
                if isinstance(e, dict):
                    p = e["at"] if "at" in e else [e["x"], e["y"], e["z"]]
                    rows.append([float(e["frame"])] + [float(v) for v in p])
                else:
                    rows.append([float(v) for v in e])
            except (KeyError, TypeError, ValueError):
                raise InputError(f"keyframe {k}: want [frame, x, y, z] or {{frame, x, y, z}}", source) from None
        return cls.from_rows(rows, source)


@dataclass
class Loop:
    """A sprite loop: the files of a frame pattern (``fire.####.png``) that exist, in frame order."""

    pattern: str
    numbers: list
    files: list

    @classmethod
    def of(cls, pattern: str) -> Loop:
        """The existing files of ``pattern``, listed once per process (every frame of a shot asks)."""
        from ..core.sequence import find_pattern

        hit = _LOOPS.get(pattern)
        if hit is None:
            p = find_pattern(pattern) if os.path.basename(pattern) else None
            if p is None:
                raise UsageError(f"loop '{pattern}' has no frame token (#, @, %04d or $F)")
            numbers = p.frames_on_disk()
            if not numbers:
                raise InputError("no files match this loop pattern", pattern)
            hit = _LOOPS[pattern] = cls(pattern, numbers, [p.file(n) for n in numbers])
        return hit

    def index(self, frame: int, offset: int = 0) -> int:
        """Position in the loop of output frame ``frame``: frame ``first`` shows the first sprite
        (shifted by ``offset``), wrapping around after the last."""
        return (int(frame) + int(offset) - self.numbers[0]) % len(self.files)

    def file_at(self, frame: int, offset: int = 0) -> str:
        return self.files[self.index(frame, offset)]


_LOOPS: dict = {}


# --------------------------------------------------------------------------- card lists

_LIST_KEYS = {"image", "loop", "loop_offset", "at", "path", "size", "anchor", "facing", "normal", "up",
              "roll", "color", "colour", "opacity", "colorspace", "name"}


def _vector(value, n, what, where) -> tuple:
    if isinstance(value, str):
        return tuple(parse_floats(value, n, what))
    if isinstance(value, (int, float)) and not isinstance(value, bool) and n == 1:
        return (float(value),)
    try:
        vals = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise InputError(f"{what} wants {n} numbers", where) from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise InputError(f"{what} wants {n} finite numbers, got {list(value)}", where)
    return vals


def parse_size(value, where: str = "--size") -> tuple:
    """``W`` or ``W,H`` (a number, a string or a list) -> (W, H or None)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (float(value), None)
    if isinstance(value, str):
        vals = parse_floats(value, (1, 2), where)
    else:
        try:
            vals = [float(v) for v in value]
        except (TypeError, ValueError):
            raise UsageError(f"{where} wants W or W,H") from None
        if len(vals) not in (1, 2):
            raise UsageError(f"{where} wants W or W,H")
    return (float(vals[0]), float(vals[1]) if len(vals) == 2 else None)


def spec_from_entry(entry: dict, base_dir: str, label: str, defaults: dict | None = None) -> CardSpec:
    """One card of a card list (see :func:`read_card_list`); relative file names are relative to the list."""
    where = label
    if not isinstance(entry, dict):
        raise InputError("a card must be a JSON object", where)
    merged = dict(defaults or {})
    merged.update(entry)
    # null is "not given" (a card may take back a default): never a file named None
    merged = {k: v for k, v in merged.items() if v is not None}
    unknown = sorted(set(merged) - _LIST_KEYS)
    if unknown:
        raise InputError(f"unknown key{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} "
                         f"(known: {', '.join(sorted(_LIST_KEYS))})", where)

    def rel(p):
        return p if os.path.isabs(p) else os.path.join(base_dir, p)

    spec = CardSpec(label=merged.get("name", label))
    try:
        if "image" in merged:
            spec.image = rel(str(merged["image"]))
        if "loop" in merged:
            spec.loop = rel(str(merged["loop"]))
        spec.loop_offset = int(merged.get("loop_offset", 0))
        if "at" in merged:
            spec.at = _vector(merged["at"], 3, "at", where)
        if "path" in merged:
            p = merged["path"]
            spec.path = Keyframes.read(rel(p)) if isinstance(p, str) else Keyframes.from_json(p, where)
        if "size" in merged:
            spec.size = parse_size(merged["size"], "size")
        spec.anchor = str(merged.get("anchor", spec.anchor))
        spec.facing = str(merged.get("facing", spec.facing))
        if "normal" in merged:
            spec.normal = _vector(merged["normal"], 3, "normal", where)
        if "up" in merged:
            spec.up = _vector(merged["up"], 3, "up", where)
        spec.roll = float(merged.get("roll", 0.0))
        col = merged.get("color", merged.get("colour"))
        if col is not None:
            spec.color = _vector(col, 3, "color", where)
        spec.opacity = float(merged.get("opacity", 1.0))
        spec.colorspace = str(merged.get("colorspace", "auto"))
    except (TypeError, ValueError, OverflowError) as e:  # OverflowError: int(Infinity)
        raise InputError(f"bad value: {e}", where) from None
    except UsageError as e:
        raise InputError(e.message, where) from None
    try:
        spec.validate()
    except UsageError as e:
        raise InputError(e.message.removeprefix(f"{spec.label}: "), where) from None
    return spec


def read_card_list(path: str) -> list:
    """A card list: ``[card, ...]`` or ``{"defaults": {...}, "cards": [card, ...]}``, each card a JSON
    object with the keys of ``rgbaz card``'s options (``image`` or ``loop``, ``at`` or ``path``,
    ``size``, ``anchor``, ``facing``, ``normal``, ``up``, ``roll``, ``color``, ``opacity``,
    ``loop_offset``, ``colorspace``, ``name``)."""
    data = parse_json(read_text(path, "the card list"), path)
    defaults = {}
    if isinstance(data, dict):
        defaults = data.get("defaults", {})
        if not isinstance(defaults, dict):
            raise InputError("'defaults' must be an object", path)
        extra = sorted(set(data) - {"defaults", "cards"})
        if extra:
            raise InputError(f"unknown top-level key {', '.join(extra)} (want 'cards' and 'defaults')", path)
        data = data.get("cards")
    if not isinstance(data, list):
        raise InputError("a card list is a JSON list of cards, or an object with a 'cards' list", path)
    base = os.path.dirname(os.path.abspath(path))
    return [spec_from_entry(e, base, f"{path}: card {k}", defaults) for k, e in enumerate(data)]
