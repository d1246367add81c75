"""Shared test setup: float64 on (fpic_jax does it at import), the repo root importable (tests/
is a package: what several modules share is imported as ``tests.helpers``)."""

import pathlib
import sys

import fpic_jax  # noqa: F401  (switches float64 on)

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# One persistent XLA compilation cache for the session, shared with pytest-xdist's workers and
# the CLI subprocesses the tests start (through the environment): many tests build the same
# closed loop or objective anew, and the second compilation of the same program is then a load
# from disk. Results are unchanged (the cache is keyed by the program and the compiler's flags).
# A fresh folder per session, removed at its end, unless FPIC_TEST_XLA_CACHE names one.
import os  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402

import jax  # noqa: E402

_CACHE = os.environ.get("FPIC_TEST_XLA_CACHE")
_OWN_CACHE = not _CACHE
if _OWN_CACHE:
    _CACHE = tempfile.mkdtemp(prefix="fpic-test-xla-")
    os.environ["FPIC_TEST_XLA_CACHE"] = _CACHE  # the workers inherit it
os.environ["JAX_COMPILATION_CACHE_DIR"] = _CACHE
os.environ.setdefault("FPIC_CACHE_DIR", _CACHE)
jax.config.update("jax_compilation_cache_dir", _CACHE)


def pytest_unconfigure(config):
    if _OWN_CACHE and not hasattr(config, "workerinput"):
        shutil.rmtree(_CACHE, ignore_errors=True)
