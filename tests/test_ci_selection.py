"""The NUMBA_DISABLE_JIT=1 pass runs the modules listed in conftest.KERNEL_MODULES: the list names real modules and
holds every test module that imports a kernel module to call it."""

from __future__ import annotations

import ast
import re
from pathlib import Path

TESTS = Path(__file__).resolve().parent


def _kernel_modules() -> frozenset:
    """conftest.KERNEL_MODULES, read from the file (``import conftest`` may find tests/reliability's)."""
    for node in ast.parse((TESTS / "conftest.py").read_text()).body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "KERNEL_MODULES":
            return frozenset(ast.literal_eval(node.value.args[0]))
    raise AssertionError("tests/conftest.py defines no KERNEL_MODULES")


KERNEL_MODULES = _kernel_modules()
#: Modules that import collapsecli.kernels without running kernels in the test process: the layering check reads
#: import statements; the install checks read the compile notice's text and run kernels in child processes.
IMPORT_ONLY = {"test_layering", "test_install"}


def test_kernel_modules_exist():
    assert KERNEL_MODULES <= {p.stem for p in TESTS.glob("test_*.py")}


def test_every_module_that_imports_kernels_is_in_the_no_jit_pass():
    importers = {p.stem for p in TESTS.glob("test_*.py")
                 if re.search(r"^\s*(from|import) collapsecli\.kernels", p.read_text(), re.MULTILINE)}
    missing = importers - KERNEL_MODULES - IMPORT_ONLY
    assert not missing, f"add to tests/conftest.py KERNEL_MODULES (or IMPORT_ONLY here): {sorted(missing)}"

