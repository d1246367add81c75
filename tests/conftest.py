"""Shared test setup: float64 on (fpic_jax does it at import), the repo root importable (tests/
is a package: what several modules share is imported as ``tests.helpers``)."""

import os
import pathlib
import sys

# The fpic commands cache compilations in ~/.cache/fpic-jax by default: not from the tests (a
# test that wants a cache names its folder).
os.environ.setdefault("FPIC_CACHE_DIR", "off")

import fpic_jax  # noqa: F401  (switches float64 on)

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
