"""Progress of long work (shadow, blur): a bar on a terminal, otherwise a line per step with ``-v``.

The library reports progress through a ``progress(done, total)`` callback;
this draws it.  The bar goes to stderr and only when stderr is a terminal
(never with ``-q``); ``-v`` without a terminal prints one line per step, so
a farm log shows that a 20-second soft shadow is moving.
"""
from __future__ import annotations

import click


class Progress:
    """``with Progress(run, "shadow", "rows") as progress: op(..., progress=progress)``."""

    def __init__(self, run, label: str, unit: str):
        self.run, self.label, self.unit = run, label, unit
        self.bar = None
        self.done = 0

    def __enter__(self):
        return self

    def __call__(self, done: int, total: int):
        if self.run.progress():
            if self.bar is None:
                self.bar = click.progressbar(length=total, label=f"rgbaz {self.label}",
                                             file=click.get_text_stream("stderr"))
                self.bar.__enter__()
            self.bar.update(done - self.done)
        else:
            self.run.log(f"{self.label}: {done}/{total} {self.unit}")
        self.done = done

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.__exit__(*exc)
        return False
