"""The floors of the package: every import, at module level or inside a function, goes down or sideways.

The chain is ``cli -> apps -> shot -> ops -> io -> kernels -> core``: a module
may import its own floor and any floor below it, never one above. The library
(everything but ``rgbaz.cli``) never imports click. The walk reads the source
with :mod:`ast`, so lazy imports inside functions count as much as the ones
at the top of a file.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent / "rgbaz"

#: floor name -> its rank (higher may import lower); a module's floor is its first sub-package
FLOORS = {"core": 0, "kernels": 1, "io": 2, "ops": 3, "shot": 4, "apps": 5, "cli": 6}
#: modules outside the floors: the package's face, which may reach every floor (lazily)
#: (rgbaz.api is the public API's functions: each imports the floor it runs, lazily, as the package does)
FACE = {"rgbaz", "rgbaz.__main__", "rgbaz.api"}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path):
    """(line, imported module) for every import in ``path``, relative ones resolved."""
    return _imports_of(_module_name(path), path.name == "__init__.py", path.read_text(encoding="utf-8"))


def _imports_of(name: str, is_package: bool, source: str):
    package = name if is_package else name.rsplit(".", 1)[0]
    tree = ast.parse(source)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if node.module is None or mod in ("rgbaz",) or not node.level and mod == "rgbaz":
                # ``from . import x`` / ``from rgbaz import x``: each name may be a sub-module
                for alias in node.names:
                    yield node.lineno, f"{mod}.{alias.name}"
            else:
                yield node.lineno, mod


def _floor(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] != "rgbaz" or module in FACE or len(parts) < 2:
        return None
    return parts[1]


def _modules():
    return sorted(p for p in ROOT.rglob("*.py") if "__pycache__" not in p.parts)


def test_every_module_is_on_a_floor():
    stray = [_module_name(p) for p in _modules()
             if _module_name(p) not in FACE and _floor(_module_name(p)) not in FLOORS]
    assert not stray, f"modules outside the floors {sorted(FLOORS)}: {stray}"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: _module_name(p))
def test_imports_go_down(path):
    me = _module_name(path)
    mine = _floor(me)
    bad = []
    for line, target in _imports(path):
        if mine != "cli" and (target == "click" or target.startswith("click.")):
            bad.append(f"line {line}: imports click (only rgbaz.cli may)")
        theirs = _floor(target)
        if mine is None or theirs is None or theirs not in FLOORS or mine not in FLOORS:
            continue
        if FLOORS[theirs] > FLOORS[mine]:
            bad.append(f"line {line}: {me} ({mine}) imports {target} ({theirs}), a floor above")
    assert not bad, "\n".join(bad)


def test_the_walk_sees_lazy_imports():
    """The walk itself: imports inside functions, relative ones, ``from . import x``, are found and resolved."""
    src = "import os\ndef f():\n    from ..cli.main import main\n    from . import deep\n    import click\n"
    found = list(_imports_of("rgbaz.ops.probe", False, src))
    assert (3, "rgbaz.cli.main") in found and (4, "rgbaz.ops.deep") in found and (5, "click") in found
