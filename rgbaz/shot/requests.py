"""One request builder per command: what ``rgbaz.run_shot`` and the command line both run.

:func:`build_request` turns a command, its inputs, its output and its options,
as Python values, into the :class:`~rgbaz.shot.plan.ShotRequest` that
:func:`rgbaz.shot.run_shot` plans and runs.  The command line parses its
options and calls :func:`rgbaz.api.run_shot`, which calls this; a script calls
the same function with the same keywords.  So a request is built in one
place, and a script and the command line give the same bytes by construction
(``tests/test_api.py``).

Every value is checked here, before any work: the output (its folder, its
format, ``--no-clobber``), ``--metadata-from``, mattes and offsets, the
shadow's and the diff's settings, the side outputs.  Each builder takes only
the options its command honours; another keyword is a :class:`UsageError`
that lists them.
"""
from __future__ import annotations

import os
from collections.abc import Mapping, Sequence

from ..core.errors import UsageError
from .plan import ShotRequest

#: the commands whose output is a deep image (their compression defaults to zips)
DEEP_OUTPUTS = ("merge", "deepen", "holdout", "recolor")


def _spec(value, what: str):
    """A path given as ``str`` or :class:`os.PathLike` as the ``str`` the planner reads; None stays None."""
    if value is None:
        return None
    from ..io import as_spec

    return as_spec(value, what)


def _floats(value, n: int, what: str) -> tuple | None:
    """``"X,Y,Z"`` or a sequence of ``n`` numbers as a tuple of floats (None stays None)."""
    if value is None:
        return None
    from ..core.camera import parse_floats

    if not isinstance(value, str):
        value = ",".join(repr(float(v)) for v in value)
    return tuple(float(v) for v in parse_floats(value, n, what))


def read_options(zero_is_inf: bool = False, unpremultiplied: bool = False, channels=None,
                 data_channels: str | None = None, colour_channels: str | None = None,
                 input_colorspace: str = "auto") -> dict:
    """How a command's inputs are read: ``--zero-is-inf``, ``--unpremultiplied`` and, for the commands
    that carry channels beyond the beauty, ``channels`` (``--channels``: ``all``, ``none`` or globs, or
    a :class:`~rgbaz.core.channels.ChannelRules`) with ``--data-channels``/``--colour-channels``, and
    ``--input-colorspace`` (plates).  ``channels=None``: the beauty only."""
    opts = dict(zero_is_inf=bool(zero_is_inf), unpremultiplied=bool(unpremultiplied))
    if channels is not None:
        from ..core.channels import ChannelRules

        opts["channels"] = channels if isinstance(channels, ChannelRules) else \
            ChannelRules.parse(channels, data_channels, colour_channels)
    elif data_channels or colour_channels:
        raise UsageError("--data-channels/--colour-channels need the channels carried (--channels)")
    if input_colorspace not in ("auto", "linear", "srgb"):
        raise UsageError(f"input_colorspace is auto, linear or srgb, not {input_colorspace!r}")
    if input_colorspace != "auto":
        opts["input_colorspace"] = input_colorspace
    return opts


def _attachments(given, what: str, n_inputs: int, offset: bool = False) -> list:
    """``--matte``/``--offset``: ``{index: value}``, or ``[INDEX=]VALUE`` texts (or parsed
    :class:`~rgbaz.ops.composite.Attachment`), checked against the inputs."""
    from ..ops.composite import Attachment, check_attachments, parse_attachment, parse_offset

    out = []
    if isinstance(given, Mapping):
        for k, v in sorted(given.items()):
            if not isinstance(k, int):
                raise UsageError(f"{what}: input indices are integers, got {k!r}")
            if offset:
                try:
                    v = tuple(int(c) for c in v)
                except (TypeError, ValueError):
                    raise UsageError(f"{what} of input {k} must be (X, Y) integers, got {v!r}") from None
                if len(v) != 2:
                    raise UsageError(f"{what} of input {k} must be (X, Y) integers, got {v!r}")
                out.append(Attachment(k, v, f"{k}={v[0]},{v[1]}"))
            else:
                out.append(Attachment(k, _spec(v, what), f"{k}={v}"))
    else:
        for a in given or ():
            out.append(a if isinstance(a, Attachment) else
                       parse_attachment(str(a), what, value=parse_offset if offset else None))
    check_attachments(out, what, n_inputs)
    return out


# --------------------------------------------------------------------------- the builders
# Each returns (files, options, side_outputs, subframes) for its command; ``b`` carries what every
# command shares (the inputs, the output, the read/write/metadata keywords).

class _Shared:
    __slots__ = ("command", "inputs", "output", "write_options", "metadata_from", "command_line",
                 "zero_is_inf", "unpremultiplied")

    def __init__(self, **kw):
        for k, v in kw.items():
            setattr(self, k, v)

    def metadata(self, n_inputs: int | None) -> dict:
        """--metadata-from checked against ``n_inputs`` (None: known per frame only; the frame checks)."""
        if n_inputs is not None:
            from .commands import check_metadata_from

            check_metadata_from(self.metadata_from, n_inputs)
        return dict(metadata_from=self.metadata_from, command_line=self.command_line)

    def read(self, **channel_keywords) -> dict:
        return read_options(self.zero_is_inf, self.unpremultiplied, **channel_keywords)

    def writing(self, n_inputs: int | None) -> dict:
        return dict(write_options=dict(self.write_options), metadata=self.metadata(n_inputs))


def _composite(b: _Shared, *, mattes=None, offsets=None, method: str = "auto", z_filter: str = "closest",
               debug_coverage=None, channels="all", data_channels=None, colour_channels=None,
               input_colorspace="auto"):
    n = len(b.inputs)
    options = dict(offsets=_attachments(offsets, "--offset", n, offset=True),
                   read_options=b.read(channels=channels, data_channels=data_channels,
                                       colour_channels=colour_channels, input_colorspace=input_colorspace),
                   **b.writing(n))
    side = {}
    if b.command == "comp":
        if z_filter not in ("closest", "center"):
            raise UsageError(f"z_filter is closest or center, not {z_filter!r}")
        options.update(method=method, z_filter=z_filter)
        side["debug_coverage"] = _side_output(b, debug_coverage, "--debug-coverage")
    elif method != "auto" or z_filter != "closest" or debug_coverage is not None:
        raise UsageError(f"method, z_filter and debug_coverage are comp's options, not {b.command}'s")
    return dict(mattes=_attachments(mattes, "--matte", n)), options, side, None


def _side_output(b: _Shared, path, what: str):
    """A second file the run writes (comp's --debug-coverage, blur's --report): not -o's file, in a
    folder that exists, refused before any work as -o is."""
    if path is None:
        return None
    from ..io.atomic import resolve_output, same_output
    from ..io.clash import check_folder

    path = _spec(path, what)
    if same_output(path, b.output):
        raise UsageError(f"{what} {path} and -o {b.output} name the same file: one would overwrite the other")
    check_folder(path, what)  # exit 2 before any work, as -o's
    resolve_output(path, b.write_options.get("no_clobber", False))
    return path


def _merge(b: _Shared, *, cull: float | None = None, tile=None, views=None, with_flat: bool = False,
           channels="all", data_channels=None, colour_channels=None, input_colorspace="auto"):
    if isinstance(views, str):
        views = [v.strip() for v in views.split(",") if v.strip()]
    if tile is not None:
        w, h = (int(v) for v in tile)
        if w < 1 or h < 1:
            raise UsageError(f"tile size {w}x{h} must be at least 1x1")
        tile = (w, h)
    options = dict(cull=cull, tile=tile, views=list(views or []), with_flat=bool(with_flat),
                   read_options=b.read(channels=channels, data_channels=data_channels,
                                       colour_channels=colour_channels, input_colorspace=input_colorspace),
                   **b.writing(len(b.inputs)))
    return {}, options, {}, None


def _flatten(b: _Shared, *, z_rule: str = "front", cull: float | None = None, channels="all",
             data_channels=None, colour_channels=None, input_colorspace="auto"):
    _count(b, 1)
    options = dict(z_rule=z_rule, cull=cull,
                   read_options=b.read(channels=channels, data_channels=data_channels,
                                       colour_channels=colour_channels, input_colorspace=input_colorspace),
                   **b.writing(1))
    return {}, options, {}, None


def _count(b: _Shared, n: int, at_least: bool = False, usage: str = "") -> None:
    k = len(b.inputs)
    if k < n if at_least else k != n:
        raise UsageError(usage or f"{b.command} takes {'at least ' if at_least else ''}{n} input"
                                  f"{'s' if n != 1 else ''}, got {k}")


def _deepen(b: _Shared, *, z: float = 1.0, thickness: float | None = None):
    _count(b, 1)
    _require_exr(b, "a deep image")
    return {}, dict(z=z, thickness=thickness, read_options=b.read(), **b.writing(1)), {}, None


def _require_exr(b: _Shared, what: str) -> None:
    if b.output is not None:
        from ..io.image import require_exr

        require_exr(b.output, what)  # before the work, not after


def _holdout(b: _Shared, *, frontier: bool = False, flatten: bool = False):
    _count(b, 2, at_least=True, usage="holdout needs the image to hold out and at least one holdout: A B...")
    if not flatten:
        _require_exr(b, "a deep image")
    return {}, dict(frontier=bool(frontier), flatten=bool(flatten), read_options=b.read(),
                    **b.writing(len(b.inputs))), {}, None


def _recolor(b: _Shared, *, target_alpha: bool = False):
    _count(b, 2, usage=f"recolor takes DEEP and FLAT, got {len(b.inputs)} inputs")
    _require_exr(b, "a deep image")
    return {}, dict(target_alpha=bool(target_alpha), read_options=b.read(), **b.writing(2)), {}, None


def _blur(b: _Shared, *, subframes=None, times=None, shape: str = "box", shutter_angle: float | None = None,
          shutter_offset: str = "centre", open: float | None = None, close: float | None = None,
          static=None, static_op: str = "auto", vectors: str | None = None, samples: int = 16,
          vector_scale: float = 1.0, vector_y_up: bool = False, vector_direction: str = "forward",
          fill: bool = True, strobe_check: bool = True, as_json: bool = False, report=None, progress=None,
          channels="all", data_channels=None, colour_channels=None, input_colorspace="auto"):
    from ..ops.blur import make_shutter

    if as_json and b.output == "-":
        raise UsageError("--json prints to stdout, which -o - already uses: give --report FILE instead")
    from ..io.atomic import same_output

    report = _spec(report, "--report")
    if same_output(report, b.output):
        raise UsageError(f"--report {report} and -o {b.output} name the same file")
    shutter = make_shutter(shape, angle=shutter_angle, offset=shutter_offset, open=open, close=close)
    if isinstance(times, Sequence) and not isinstance(times, str):
        times = ",".join(repr(float(t)) for t in times)
    options = dict(shutter=shutter, times=times, static_op=static_op, vectors=vectors, samples=samples,
                   vector_scale=vector_scale, vector_y_up=vector_y_up, vector_direction=vector_direction,
                   no_fill=not fill, no_strobe_check=not strobe_check, as_json=as_json,
                   read_options=b.read(channels=channels, data_channels=data_channels,
                                       colour_channels=colour_channels, input_colorspace=input_colorspace),
                   **b.writing(None))
    if progress is not None:
        options["progress"] = progress
    return dict(static=_spec(static, "--static")), options, dict(report=report), \
        str(subframes) if subframes is not None else None


def _thickness(value):
    if value in ("none", "mirror"):
        return value
    try:
        return float(value)
    except (TypeError, ValueError):
        raise UsageError(f"--thickness is none, mirror or a depth (a number), not {value!r}") from None


def make_shadow_options(shadow_options=None, **given):
    """:class:`~rgbaz.ops.shadow.ShadowOptions` from its fields, as keywords (numbers as ``"X,Y,Z"``
    texts or sequences), or as a ready one; checked."""
    from ..ops.shadow import ShadowOptions

    if shadow_options is not None:
        if given:
            raise UsageError("give the shadow's settings as shadow_options or as keywords, not both")
        opts = shadow_options
    else:
        fields = dict(given)
        for name, n in (("plane", 4), ("light_dir", 3), ("light_pos", 3), ("color", 3), ("camera_matrix", 16)):
            if name in fields:
                fields[name] = _floats(fields[name], n, "--" + name.replace("_", "-"))
        if "thickness" in fields:
            fields["thickness"] = _thickness(fields["thickness"])
        try:
            opts = ShadowOptions(**fields)
        except TypeError as e:
            raise UsageError(f"shadow: {e}") from None
    opts.validate()
    return opts


_SHADOW_FIELDS = ("method", "thickness", "plane", "light_dir", "light_pos", "opacity", "softness", "color",
                  "samples", "receiver_tolerance", "z_filter", "camera_fov", "camera_matrix")


def _shadow(b: _Shared, *, shadow_options=None, light_view=None, receiver=None, onto=None, progress=None,
            method=None, thickness=None, plane=None, light_dir=None, light_pos=None, opacity=None, softness=None,
            color=None, samples=None, receiver_tolerance=None, z_filter=None, camera_fov=None, camera_matrix=None,
            channels="all", data_channels=None, colour_channels=None, input_colorspace="auto"):
    given = {k: v for k, v in locals().items() if k in _SHADOW_FIELDS and v is not None}
    options = dict(shadow_options=make_shadow_options(shadow_options, **given),
                   read_options=b.read(channels=channels, data_channels=data_channels,
                                       colour_channels=colour_channels, input_colorspace=input_colorspace),
                   **b.writing(len(b.inputs)))
    if progress is not None:
        options["progress"] = progress
    files = {k: _spec(v, "--" + k.replace("_", "-"))
             for k, v in (("light_view", light_view), ("receiver", receiver), ("onto", onto))}
    return files, options, {}, None


def diff_limits(limits=None, **given):
    """diff's verdict limits (:class:`~rgbaz.ops.metrics.DiffLimits`): ``limits`` (one, a dict of its
    keywords or None: idiff's defaults) with the ``given`` keywords (``fail``, ``warn``...) replaced."""
    from dataclasses import replace

    from ..ops.metrics import DiffLimits

    try:
        lim = limits if isinstance(limits, DiffLimits) else DiffLimits(**(limits or {}))
        return replace(lim, **{k: v for k, v in given.items() if v is not None})
    except TypeError as e:
        raise UsageError(f"diff limits: {e}") from None


def _diff(b: _Shared, *, channels=None, mask=None, mask_channel: str = "A", tolerance: float = 0.0,
          peak: float = 1.0, limits=None, fail=None, warn=None, fail_percent=None, warn_percent=None,
          hard_fail=None, hard_warn=None, fail_rmse=None, as_json: bool = False):
    _count(b, 2, usage=f"diff compares two inputs, got {len(b.inputs)}")
    if isinstance(channels, str):
        channels = channels.split(",")
    lim = diff_limits(limits, fail=fail, warn=warn, fail_percent=fail_percent, warn_percent=warn_percent,
                      hard_fail=hard_fail, hard_warn=hard_warn, fail_rmse=fail_rmse)  # checked before any read
    options = dict(channels=list(channels) if channels else None, mask_channel=mask_channel, tolerance=tolerance,
                   peak=peak, limits=lim.as_dict(), as_json=bool(as_json), read_options=b.read())
    return dict(mask=_spec(mask, "--mask")), options, {}, None


def _cards_request(b: _Shared, specs: list, lists: list, like, time, subframes, quality, deep, camera_fov,
                   camera_matrix):
    from ..ops.cards import Quality

    if b.inputs:
        raise UsageError(f"{b.command} takes no inputs: its images are its cards'")
    if like is None:
        raise UsageError(f"{b.command} needs like, the reference layer (--like)")
    write_options = dict(b.write_options)
    write_options["colour_type"] = write_options.get("colour_type") or "half"  # a card's colour is half unless --float
    options = dict(specs=specs, time=time, subframes=subframes, deep=bool(deep), quality=Quality.named(quality),
                   camera_fov=camera_fov, camera_matrix=_floats(camera_matrix, 16, "--camera-matrix"),
                   write_options=write_options, metadata=dict(command_line=b.command_line))
    return dict(like=_spec(like, "--like"), lists=[_spec(p, "card list") for p in lists]), options, {}, None


def _card(b: _Shared, *, image=None, like=None, at=None, path=None, size="1", anchor: str = "center",
          facing: str = "camera", normal=None, up="0,1,0", roll: float = 0.0, color="1,1,1", opacity: float = 1.0,
          loop=None, loop_offset: int = 0, texture_colorspace: str = "auto", time: float | None = None,
          subframes: int | None = None, quality: str = "normal", deep: bool = False, camera_fov=None,
          camera_matrix=None):
    from ..ops.cardspec import CardSpec, Keyframes, parse_size

    image, loop, path = _spec(image, "image"), _spec(loop, "--loop"), _spec(path, "--path")
    if not isinstance(size, str):
        size = ",".join(repr(float(s)) for s in (size if isinstance(size, Sequence) else (size,)) if s is not None)
    spec = CardSpec(
        image=image, loop=loop, loop_offset=loop_offset, at=_floats(at, 3, "--at"),
        path=Keyframes.read(path) if path else None, size=parse_size(size), anchor=anchor, facing=facing,
        normal=_floats(normal, 3, "--normal"), up=_floats(up, 3, "--up"), roll=roll,
        color=_floats(color, 3, "--color"), opacity=opacity, colorspace=texture_colorspace, label=image or loop)
    spec.validate()
    return _cards_request(b, [spec], [path] if path else [], like, time, subframes, quality, deep, camera_fov,
                          camera_matrix)


def _cards(b: _Shared, *, card_list=None, like=None, texture_colorspace: str = "auto", time: float | None = None,
           subframes: int | None = None, quality: str = "normal", deep: bool = False, camera_fov=None,
           camera_matrix=None):
    from ..ops.cardspec import read_card_list

    if card_list is None:
        raise UsageError("cards needs card_list, the card list file (LIST.json)")
    card_list = _spec(card_list, "card list")
    specs = read_card_list(card_list)
    if texture_colorspace != "auto":
        for s in specs:
            if s.colorspace == "auto":
                s.colorspace = texture_colorspace
    # what the shot reads besides the reference and the textures (no output may overwrite them)
    lists = [card_list] + sorted({s.path.source for s in specs if s.path is not None and os.path.isfile(s.path.source)})
    return _cards_request(b, specs, lists, like, time, subframes, quality, deep, camera_fov, camera_matrix)


#: command -> its builder
BUILDERS = {"over": _composite, "zmin": _composite, "comp": _composite, "merge": _merge, "flatten": _flatten,
            "deepen": _deepen, "holdout": _holdout, "recolor": _recolor, "blur": _blur, "shadow": _shadow,
            "diff": _diff, "card": _card, "cards": _cards}
#: the commands :func:`build_request` builds
COMMANDS = tuple(BUILDERS)


def options_of(command: str) -> tuple[str, ...]:
    """The keywords the builder of ``command`` takes (its own options)."""
    code = BUILDERS[command].__code__
    return code.co_varnames[code.co_argcount:code.co_argcount + code.co_kwonlyargcount]


def build_request(command: str, inputs: Sequence = (), output=None, *, frames: str | None = None,
                  missing: str = "error", skip_existing: bool = False, no_clobber: bool = False,
                  compression: str | None = None, compression_level: int | None = None,
                  colour_type: str | None = None, display: str | None = None, view: str | None = None,
                  metadata_from: int | None = None, command_line: str | None = None, zero_is_inf: bool = False,
                  unpremultiplied: bool = False, **options) -> ShotRequest:
    """The :class:`~rgbaz.shot.plan.ShotRequest` of ``command`` on ``inputs`` (paths or frame patterns)
    writing ``output``, every value checked before any work; ``options`` are the command's own
    (:func:`options_of`).

    >>> build_request("over", ["fg.exr", "bg.exr"], "out.exr", mattes={2: "m.exr"})
    Traceback (most recent call last):
    ...
    rgbaz.core.errors.UsageError: --matte 2=m.exr: input index 2 out of range (0..1)
    >>> build_request("zmin", ["a.exr", "b.exr"], "out.exr", cull=0.5)
    Traceback (most recent call last):
    ...
    rgbaz.core.errors.UsageError: zmin takes no option 'cull' (its options: mattes, offsets, ...)
    """
    builder = BUILDERS.get(command)
    if builder is None:
        raise UsageError(f"no command {command!r} to run (the commands: {', '.join(COMMANDS)})")
    if isinstance(inputs, (str, os.PathLike)) or not isinstance(inputs, Sequence):
        raise UsageError(f"{command} takes a list of inputs, got {type(inputs).__name__}")
    known = options_of(command)
    for name in options:
        if name not in known:
            shown = ", ".join(known[:2]) + ", ..." if len(known) > 3 else ", ".join(known)
            raise UsageError(f"{command} takes no option {name!r} (its options: {shown})")
    specs = [_spec(x, f"{command} input {k}") for k, x in enumerate(inputs)]
    out = _spec(output, "-o")
    from ..io.exrencode import set_compression_level

    set_compression_level(compression_level, export=True)  # every writer of the run (workers: the env)
    if out is not None:  # an output nothing can write fails before the work
        from ..io.atomic import resolve_output
        from ..io.clash import check_folder
        from ..io.image import check_output

        check_output(out, display, view)
        check_folder(out)  # a missing folder is bad usage (exit 2), said before any work
        resolve_output(out, no_clobber)  # refused before any work, not after it
    if compression is None:
        compression = "zips" if command in DEEP_OUTPUTS else "zip"
    shared = _Shared(command=command, inputs=specs, output=out,
                     write_options=dict(compression=compression, colour_type=colour_type, no_clobber=no_clobber,
                                        display=display, view=view),
                     metadata_from=metadata_from, command_line=command_line, zero_is_inf=zero_is_inf,
                     unpremultiplied=unpremultiplied)
    files, opts, side, subframes = builder(shared, **options)
    return ShotRequest(command, specs, out, files=files, side_outputs=side, options=opts, frames=frames,
                       missing=missing, skip_existing=skip_existing, subframes=subframes)
