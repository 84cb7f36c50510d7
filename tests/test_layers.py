"""The package's layers (DESIGN.md): model -> optimize -> io/sim/profile -> control ->
session -> cli/tui. A module imports only from its own layer or the layers below it; this
reads every ``import`` in ``exoapp/`` (also the ones inside functions) and fails on one
that points upward. Controller plugins (``plugins/``) sit in the control layer and muscle
profiles (``profiles/``) in the profile layer: neither may reach the session or a front
end (a plugin that drove the session could go around the safety supervisor)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import exoapp

PACKAGE = Path(exoapp.__file__).parent
REPO = PACKAGE.parent

# lower number = lower layer; ``errors`` is shared by all
RANK = {
    "errors": 0, "__init__": 0, "fastinit": 0, "shipped": 0,
    "model": 1,
    "optimize": 2,
    "io": 3, "sim": 3, "profile": 3,    # the simulator is a backend; io.sim_backend wraps it
    "control": 4,
    "session": 5,
    "cli": 6, "tui": 6, "__main__": 6,
}


def _layer_of(path: Path, package_root: Path = PACKAGE) -> str:
    return path.relative_to(package_root).parts[0].removesuffix(".py")


def _imports(path: Path, package_root: Path = PACKAGE):
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                # relative: resolve against the module's package
                base = path.relative_to(package_root.parent).with_suffix("").parts
                base = base[:len(base) - node.level]
                yield node.lineno, ".".join(base + ((node.module,) if node.module else ()))
            elif node.module:
                yield node.lineno, node.module


def _violations(root: Path = PACKAGE, layer: str | None = None) -> list[str]:
    """Upward imports under ``root`` (the package, each file's layer its top-level part;
    or a plugin directory, every file of ``layer``)."""
    bad = []
    for path in sorted(root.rglob("*.py")):
        here = layer or _layer_of(path, root)
        for line, module in _imports(path, root):
            parts = module.split(".")
            if parts[0] != "exoapp" or len(parts) < 2:
                continue
            there = parts[1]
            if there not in RANK:
                bad.append(f"{path.relative_to(root)}:{line}: {module} (unknown layer)")
            elif RANK[there] > RANK[here]:
                bad.append(f"{path.relative_to(root)}:{line}: {here} imports {module}")
    return bad


def test_every_top_level_part_of_the_package_has_a_layer():
    parts = {_layer_of(p) for p in PACKAGE.rglob("*.py")}
    assert parts - RANK.keys() == set()


def test_no_module_imports_a_higher_layer():
    assert _violations() == []


@pytest.mark.parametrize("directory, layer", [("plugins", "control"),
                                              ("profiles", "profile")])
def test_plugins_import_no_higher_than_their_layer(directory, layer):
    assert _violations(REPO / directory, layer) == []


@pytest.mark.parametrize("layer, source, upward", [
    ("model", "from exoapp.control.loop import ControlLoop\n", True),
    ("optimize", "def f():\n    import exoapp.session.engine\n", True),
    ("control", "from exoapp.model.leg import LegModel\n", False),
    ("sim", "from exoapp.io.channels import ChannelMap\n", False),
])
def test_the_check_catches_an_upward_import(tmp_path, layer, source, upward):
    pkg = tmp_path / "exoapp"
    (pkg / layer).mkdir(parents=True)
    (pkg / layer / "mod.py").write_text(source, encoding="utf-8")
    assert bool(_violations(pkg)) is upward


def test_the_check_catches_a_plugin_that_imports_the_session(tmp_path):
    (tmp_path / "rogue.py").write_text("from exoapp.session.engine import SessionEngine\n",
                                       encoding="utf-8")
    assert _violations(tmp_path, "control") == [
        "rogue.py:1: control imports exoapp.session.engine"]
