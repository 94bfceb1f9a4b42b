"""Write tests/slow_tests.txt from a ``pytest --durations=0`` log: every test whose setup, call and teardown
took ``--over`` seconds or more (conftest.py marks them slow, so ``make test-fast`` leaves them out).

    make slow-list      # runs the suite with durations and rewrites tests/slow_tests.txt
"""
from __future__ import annotations

import argparse
import collections
import re
import sys
from pathlib import Path

LINE = re.compile(r"\s*([\d.]+)s (?:call|setup|teardown)\s+(\S+::\S+)")
HEADER = """\
# Tests marked slow by conftest.py (make test-fast leaves them out), one pytest node id a line:
# those whose setup + call + teardown took {over} s or more in `make slow-list` (the whole suite with
# durations). Regenerate after adding tests that start processes or read the shared real files.
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", type=Path, help="the output of pytest --durations=0")
    ap.add_argument("--over", type=float, default=0.5, help="seconds [default: 0.5]")
    ap.add_argument("-o", "--output", type=Path, default=Path(__file__).with_name("slow_tests.txt"))
    args = ap.parse_args(argv)
    seconds: dict[str, float] = collections.defaultdict(float)
    for line in args.log.read_text(encoding="utf-8", errors="replace").splitlines():
        m = LINE.match(line)
        if m:
            seconds[m.group(2)] += float(m.group(1))
    if not seconds:
        print(f"{args.log}: no durations (run pytest with --durations=0)", file=sys.stderr)
        return 1
    slow = sorted(n for n, s in seconds.items() if s >= args.over)
    args.output.write_text(HEADER.format(over=args.over) + "".join(n + "\n" for n in slow), encoding="utf-8")
    print(f"{args.output}: {len(slow)} of the {len(seconds)} timed tests take {args.over} s or more")
    return 0


if __name__ == "__main__":
    sys.exit(main())
