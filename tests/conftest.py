"""Shared test setup: float64 on (fpic_jax does it at import), the repo root importable (tests/
is a package: what several modules share is imported as ``tests.helpers``), and one persistent
XLA compilation cache for the session.

The cache is shared with pytest-xdist's workers and with the CLI subprocesses the tests start
(through the environment): many tests build the same closed loop or objective anew, and the
second compilation of the same program is then a load from disk. Results are unchanged (the
cache is keyed by the program, its devices and the compiler's flags). It is a fresh folder per
session, removed at its end, unless ``FPIC_TEST_XLA_CACHE`` names one; the ``fpic`` commands'
own default cache (``~/.cache/fpic-jax``) is never touched by the tests.
"""

import os
import pathlib
import shutil
import sys
import tempfile

_CACHE = os.environ.get("FPIC_TEST_XLA_CACHE")
_OWN_CACHE = not _CACHE
if _OWN_CACHE:
    _CACHE = tempfile.mkdtemp(prefix="fpic-test-xla-")
    os.environ["FPIC_TEST_XLA_CACHE"] = _CACHE  # the workers inherit it
os.environ["JAX_COMPILATION_CACHE_DIR"] = _CACHE  # read by JAX in every process it starts
os.environ["FPIC_CACHE_DIR"] = _CACHE  # what the fpic commands would use otherwise

import jax  # noqa: E402

import fpic_jax  # noqa: E402,F401  (switches float64 on)

jax.config.update("jax_compilation_cache_dir", _CACHE)

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def pytest_unconfigure(config):
    if _OWN_CACHE and not hasattr(config, "workerinput"):
        shutil.rmtree(_CACHE, ignore_errors=True)
