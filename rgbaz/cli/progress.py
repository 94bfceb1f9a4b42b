"""Progress of long work in one frame (shadow, blur): a bar on a terminal, otherwise a line per step with ``-v``.

The library reports progress through a ``progress(done, total)`` callback;
this draws it.  The bar goes to stderr and only when stderr is a terminal
(never with ``-q``); ``-v`` without a terminal prints one line per step, so
a farm log shows that a 20-second soft shadow is moving.  A shot of frames
(``-o`` a pattern) has the shot's own bar over frames instead: the callback
is not made, and the options sent to worker processes stay picklable.
"""
from __future__ import annotations

import click


class Progress:
    """The ``progress(done, total)`` callback for one command; :meth:`close` ends the bar."""

    def __init__(self, run, label: str, unit: str):
        self.run, self.label, self.unit = run, label, unit
        self.bar = None
        self.done = 0

    def __call__(self, done: int, total: int):
        if self.run.progress():
            if self.bar is None:
                if total < 2:  # one step: a bar would appear full and vanish
                    return
                self.bar = click.progressbar(length=total, label=f"rgbaz {self.label}",
                                             file=click.get_text_stream("stderr"))
                self.bar.__enter__()
            self.bar.update(done - self.done)
        else:
            self.run.log(f"{self.label}: {done}/{total} {self.unit}")
        self.done = done

    def close(self):
        if self.bar is not None:
            self.bar.__exit__(None, None, None)
            self.bar = None


def progress_for(run, label: str, unit: str) -> Progress | None:
    """A :class:`Progress` when it would show something (a terminal, or -v), for a single output frame."""
    from rgbaz.core.sequence import is_pattern

    if run.quiet or (not run.progress() and run.verbose < 1):
        return None
    if run.output and is_pattern(run.output):
        return None
    return Progress(run, label, unit)
