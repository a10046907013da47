"""Imports point one way: kernels <- core <- io, plot <- cli (DESIGN.md section 1)."""

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "collapsecli"

FORBIDDEN = {
    "kernels": {"collapsecli.core", "collapsecli.cli", "collapsecli.io", "collapsecli.plot", "typer", "rich",
                "matplotlib", "mpmath", "scipy"},
    "core": {"collapsecli.cli", "collapsecli.io", "collapsecli.plot", "typer", "rich", "matplotlib", "click"},
}


def _imports(path: Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module


def _violations(layer: str):
    bad = []
    for path in sorted((PACKAGE / layer).rglob("*.py")):
        for name in _imports(path):
            for forbidden in FORBIDDEN[layer]:
                if name == forbidden or name.startswith(forbidden + "."):
                    bad.append(f"{path.relative_to(PACKAGE)} imports {name}")
    return bad


def test_kernels_import_nothing_above_them():
    assert _violations("kernels") == []


def test_core_imports_no_cli_plot_or_ui_libraries():
    assert _violations("core") == []


def test_importing_every_core_module_loads_no_ui_library():
    modules = sorted(f"collapsecli.{p.parent.name}.{p.stem}" for layer in ("core", "kernels")
                     for p in (PACKAGE / layer).glob("*.py") if p.stem != "__init__")
    code = (
        "import sys, importlib\n"
        f"for m in {modules!r}: importlib.import_module(m)\n"
        "bad = [m for m in ('typer', 'rich', 'matplotlib', 'click', 'collapsecli.cli', 'collapsecli.plot') "
        "if m in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
