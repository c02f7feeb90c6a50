"""Import direction: core, metrics and perturb stay free of heavy libraries; the CLI starts fast."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("torch", "gtsam", "cv2", "matplotlib", "dask")


@pytest.mark.parametrize("module", ["vio_bench.core", "vio_bench.metrics", "vio_bench.perturb"])
def test_light_modules_do_not_import_heavy_libraries(module):
    code = (
        f"import sys, importlib; importlib.import_module('{module}'); "
        f"print([m for m in {HEAVY!r} if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_core_imports_nothing_else_of_the_project():
    code = (
        "import sys, vio_bench.core; "
        "print(sorted(m for m in sys.modules if m.startswith('vio_bench') "
        "and not m.startswith('vio_bench.core') and m != 'vio_bench'))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_import_contracts_hold():
    """The contracts of pyproject.toml's [tool.importlinter]: no cycle between modules or
    packages, and none of the directions docs/architecture.md forbids (core imports nothing
    above it; data knows no harness; the estimator families never import each other; reports
    read the store)."""
    lint = Path(sys.executable).with_name("lint-imports")
    if not lint.exists():
        pytest.fail("lint-imports is not installed (the dev extra has import-linter)")
    out = subprocess.run([str(lint), "--no-cache"], capture_output=True, text=True,
                         cwd=REPO_ROOT)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
    assert "0 broken" in out.stdout
