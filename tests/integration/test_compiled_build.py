"""The optional compiled build (setup.py, HUMAQ_COMPILE=1) runs exactly as the plain Python.

A copy of the source tree is compiled in place with mypyc, as `pip install .` would compile
it; then bench/companion_equivalence.py runs the same campaign runs on the copy and on this
tree and compares every byte a run leaves: tlog packets, updates, Q-tables, run.json.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BUILD_FILES = ("setup.py", "pyproject.toml", "README.md")
PACKAGES = ("companion", "sitl", "mission", "_build_backend")
BUILD_TIMEOUT_S = 900  # mypyc + gcc -O3 of 14 modules: about 90 s on 2 shared cores
# a short run and the long one on which phototaxis is trapped (other controller paths)
CASES = ("indoor:1", "trap_slit:1")


def _backend():
    spec = importlib.util.spec_from_file_location(
        "humaq_build_under_test", REPO / "_build_backend" / "humaq_build.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _compiled_modules() -> list[str]:
    """The backend's COMPILED list, as module names."""
    return [p.removesuffix(".py").replace("/", ".") for p in _backend().COMPILED]


@pytest.fixture(scope="module")
def compiled_tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tree = tmp_path_factory.mktemp("compiled")
    for name in BUILD_FILES:
        shutil.copy2(REPO / name, tree / name)
    ignore = shutil.ignore_patterns("__pycache__", "*.so", "*.pyc")
    for name in PACKAGES:
        shutil.copytree(REPO / name, tree / name, ignore=ignore)
    done = subprocess.run(
        [sys.executable, "setup.py", "-q", "build_ext", "--inplace"],
        cwd=tree, env={**os.environ, "HUMAQ_COMPILE": "1"},
        capture_output=True, text=True, timeout=BUILD_TIMEOUT_S,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-4000:]
    return tree


@pytest.mark.slow
def test_every_listed_module_is_loaded_compiled(compiled_tree: Path) -> None:
    names = _compiled_modules()
    probe = (
        "import importlib, sys\n"
        "for n in sys.argv[1:]: print(n, importlib.import_module(n).__file__)"
    )
    done = subprocess.run(
        [sys.executable, "-c", probe, *names],
        env={**os.environ, "PYTHONPATH": str(compiled_tree)},
        cwd=compiled_tree.parent, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    files = dict(line.split(" ", 1) for line in done.stdout.splitlines())
    plain = [n for n in names if not files[n].endswith(".so")]
    assert not plain, f"not compiled: {plain}"
    assert all(files[n].startswith(str(compiled_tree)) for n in names)


@pytest.mark.slow
def test_compiled_runs_equal_plain_python_bit_for_bit(compiled_tree: Path) -> None:
    cmd = [sys.executable, str(REPO / "bench" / "companion_equivalence.py")]
    cmd += ["--base", str(compiled_tree), *(f"--case={c}" for c in CASES)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)
    assert done.returncode == 0, done.stdout + done.stderr[-3000:]
    lines = done.stdout.splitlines()
    assert lines[-1] == "all runs identical"
    assert sum("identical" in line for line in lines[:-1]) == len(CASES)


def test_build_switch_is_strict(monkeypatch: pytest.MonkeyPatch) -> None:
    backend = _backend()
    monkeypatch.delenv(backend.ENV, raising=False)
    assert backend.compiling() is False
    monkeypatch.setenv(backend.ENV, "1")
    assert backend.compiling() is True
    assert backend.extensions_wanted() is True
    monkeypatch.setenv(backend.ENV, "yes")
    with pytest.raises(ValueError, match=r"HUMAQ_COMPILE: expected 0 or 1, got 'yes'"):
        backend.compiling()


def test_compiled_editable_install_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    """Compiled modules in the source tree would shadow every later edit of the .py files."""
    backend = _backend()
    monkeypatch.setenv(backend.ENV, "1")
    with pytest.raises(ValueError, match=r"non-editable install: use 'pip install \.'"):
        backend.get_requires_for_build_editable()
