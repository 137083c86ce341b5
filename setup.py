"""The optional compiled build: `HUMAQ_COMPILE=1 pip install .` compiles the hot path.

The project itself is declared in pyproject.toml; this file only adds extension modules, and
only when asked. mypyc compiles these modules from their type annotations into C: the same
source, the same runs bit for bit (tests/integration/test_compiled_build.py), 1.6-2.2x the
campaign throughput of plain Python on the same CPython (bench/bench_throughput.py).
Everything else stays Python, and without HUMAQ_COMPILE the install is pure Python.
"""

from __future__ import annotations

import sys
from pathlib import Path

from setuptools import setup

sys.path.insert(0, str(Path(__file__).parent / "_build_backend"))
from humaq_build import COMPILED, extensions_wanted

# C compilers may fuse a*b+c into one rounding (FMA, e.g. on aarch64); CPython never does
NO_FMA = "-ffp-contract=off"


def extensions() -> list:
    if not extensions_wanted():
        return []
    from mypyc.build import mypycify

    exts = mypycify(COMPILED, opt_level="3", group_name="humaq_native")
    for ext in exts:
        ext.extra_compile_args.append(NO_FMA)
    return exts


setup(ext_modules=extensions())
