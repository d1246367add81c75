"""Plain JSON data from the project's results (numbers, arrays, NamedTuples, mappings)."""

from __future__ import annotations

import contextlib
import json
import math
import os
import pathlib
import shutil
import tempfile
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["atomic_folder", "atomic_open", "check_output_path", "read_json", "to_json",
           "write_json"]


def to_json(obj: Any) -> Any:
    """Plain JSON data from numbers, arrays, NamedTuples, mappings and sequences.

    NaN and ±inf become ``null`` (strict JSON has no such numbers); other objects their
    ``str``.
    """
    if obj is None or isinstance(obj, (str, bool)):
        return obj
    if isinstance(obj, Mapping):
        return {str(k): to_json(v) for k, v in obj.items()}
    if hasattr(obj, "_asdict"):
        return {k: to_json(v) for k, v in obj._asdict().items()}
    if isinstance(obj, (list, tuple)):
        return [to_json(v) for v in obj]
    arr = np.asarray(obj)
    if arr.dtype.kind in "iub":
        return arr.tolist()
    if arr.dtype.kind == "f":
        if arr.ndim == 0:
            x = float(arr)
            return x if math.isfinite(x) else None
        return [to_json(v) for v in arr]
    return str(obj)


class _NotStrict(ValueError):
    """A document that parses but is not strict JSON (a key twice, NaN or ±Infinity)."""


def _unique_keys(pairs) -> dict[str, Any]:
    """``object_pairs_hook``: a key given twice is an error, not "the last one wins"."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _NotStrict(f"key {key!r} appears twice in one object")
        out[key] = value
    return out


def _no_constant(name: str):
    raise _NotStrict(f"holds {name}, which is not a JSON number")


def read_json(path: str, what: str = "file") -> Any:
    """The strict JSON document in ``path``: no key twice in an object, no NaN or ±Infinity.

    Anything unreadable is a ``ValueError`` that starts ``"{what} {path}: "``.
    """
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{what} {path}: cannot be read ({getattr(exc, 'strerror', None) or exc})"
                         ) from None
    try:
        return json.loads(text, object_pairs_hook=_unique_keys, parse_constant=_no_constant)
    except _NotStrict as exc:
        raise ValueError(f"{what} {path}: {exc}") from None
    except RecursionError:
        raise ValueError(f"{what} {path}: nested too deeply to read") from None
    except ValueError as exc:  # JSONDecodeError, an integer of more than 4300 digits
        raise ValueError(f"{what} {path}: not valid JSON ({exc})") from None


def write_json(path: str, data: Any) -> None:
    """Write ``to_json(data)`` to ``path`` as indented strict JSON, atomically
    (:func:`atomic_open`: never a half-written file)."""
    text = json.dumps(to_json(data), indent=2, allow_nan=False) + "\n"
    with atomic_open(path, "w", encoding="utf-8") as f:
        f.write(text)


def _umask() -> int:
    mask = os.umask(0o22)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_open(path: str, mode: str = "wb", **kwargs):
    """``open`` for writing ``path`` atomically: the file object of a temporary file in the same
    folder, flushed to disk (fsync) and renamed onto ``path`` when the block ends without an
    exception (removed when it raises). Readers see the old file or the new one, never half of
    one (JSON, NPZ, CSV, PNG, ...). The new file's mode follows the umask like any newly created
    file's (``0o666 & ~umask``). The project's one atomic writer (:func:`write_json`,
    ``write_log``, ``save_gains``, ``save_model`` use it). An ``OSError`` without a file name
    (a full disk: ``[Errno 28] No space left on device``) is raised again naming ``path``."""
    if not any(c in mode for c in "wx") or "+" in mode:
        raise ValueError(f"atomic_open writes a new file: mode 'w' or 'wb'; got {mode!r}")
    folder = os.path.dirname(os.path.abspath(path))
    suffix = os.path.splitext(path)[1]
    try:
        fd, tmp = tempfile.mkstemp(prefix=TEMP_PREFIX, suffix=suffix, dir=folder)
    except OSError as exc:
        raise _naming(exc, path) from exc
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp's 0600 would make outputs private
        with os.fdopen(fd, mode.replace("x", "w"), **kwargs) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename is None:
            raise _naming(exc, path) from exc
        raise


#: Prefix of :func:`atomic_open`'s temporary files (then 8 random characters and the suffix).
TEMP_PREFIX = ".tmp-"
#: Bytes an output's file system must have free before a command starts its work.
MIN_FREE_BYTES = 1 << 20


def _naming(exc: OSError, path) -> OSError:
    """``exc`` again (the same ``OSError`` subclass) with ``path`` as its file name."""
    if exc.errno is None:
        return OSError(f"{path}: {exc}")
    return OSError(exc.errno, exc.strerror or os.strerror(exc.errno), os.fspath(path))


@contextlib.contextmanager
def atomic_folder(out):
    """A new empty folder next to ``out`` to write into (a ``pathlib.Path``); when the block
    ends without an exception it takes ``out``'s place (an old ``out`` is renamed aside, then
    removed), when it raises (Ctrl-C included) it is removed and ``out`` is left as it was.
    Readers of ``out`` see the old results or the new ones, never a mixture (between the two
    renames ``out`` is briefly absent; a crash there leaves the old results in
    ``.NAME.old-*``). The folder counterpart of :func:`atomic_open`."""
    out = pathlib.Path(out)
    parent = out.absolute().parent
    stage = pathlib.Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=parent))
    os.chmod(stage, 0o777 & ~_umask())  # mkdtemp's 0700 would make the results private
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    old = None
    if out.exists():
        old = pathlib.Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=parent))
        os.replace(out, old / out.name)
    os.replace(stage, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def check_output_path(path, option: str = "--out", *, directory: bool = False) -> None:
    """Refuse (``ValueError`` naming ``option``), before any work, an output path that cannot be
    written: a missing or unwritable folder (tried: a file is created and removed), a folder
    where a file is expected (or a file where a folder is, ``directory=True``: that folder may
    exist or not, its parent must), a name longer than the file system allows (its temporary
    name included), a file system with less than :data:`MIN_FREE_BYTES` free."""
    path = os.fspath(path)
    if not path:
        raise ValueError(f"{option}: empty path")
    target = os.path.abspath(path)
    parent = os.path.dirname(target)
    if directory and os.path.exists(target):
        if not os.path.isdir(target):
            raise ValueError(f"{option} {path}: exists and is not a folder")
        if not os.access(target, os.W_OK | os.X_OK):
            raise ValueError(f"{option} {path}: the folder is not writable")
    if not directory and os.path.isdir(target):
        raise ValueError(f"{option} {path}: is a folder; give a file name")
    if not os.path.isdir(parent):
        raise ValueError(f"{option} {path}: the folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{option} {path}: the folder {parent} is not writable")
    if not directory and os.path.exists(target) and not os.access(target, os.W_OK):
        # replaced by a rename, but a read-only file is a sign the user does not want that
        raise ValueError(f"{option} {path}: the file is read-only")
    _check_names(path, option, target, parent, directory)
    _check_writable(path, option, target if directory and os.path.isdir(target) else parent)


def _check_names(path, option, target, parent, directory) -> None:
    """The file name (and :func:`atomic_open`'s temporary name for it) within the file system's
    ``NAME_MAX``, the whole path within ``PATH_MAX``."""
    def limit(name, default):
        try:
            return os.pathconf(parent, name)
        except (OSError, ValueError):
            return default

    name_max, path_max = limit("PC_NAME_MAX", 255), limit("PC_PATH_MAX", 4096)
    name = os.path.basename(target)
    # the temporary name next to it: atomic_open's file, atomic_folder's staging folder
    temporary = (f".{name}.partial-" + "x" * 8 if directory
                 else TEMP_PREFIX + "x" * 8 + os.path.splitext(name)[1])
    longest = max(name, temporary, key=lambda n: len(os.fsencode(n)))
    n = len(os.fsencode(longest))
    if n > name_max:
        raise ValueError(f"{option} {path}: the name is too long ({n} bytes"
                         + ("" if longest == name else " with its temporary name's additions")
                         + f"; this file system allows at most {name_max})")
    if len(os.fsencode(target)) >= path_max:
        raise ValueError(f"{option} {path}: the path is too long ({len(os.fsencode(target))} "
                         f"bytes; at most {path_max - 1})")


def _check_writable(path, option, parent) -> None:
    """A file can really be created in ``parent`` (a read-only file system or an ACL fools
    ``os.access``; root passes it everywhere) and its file system has
    :data:`MIN_FREE_BYTES` free."""
    try:
        fd, probe = tempfile.mkstemp(prefix=TEMP_PREFIX, dir=parent)
    except OSError as exc:
        raise ValueError(f"{option} {path}: cannot create a file in {parent} "
                         f"({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(probe)
    try:
        st = os.statvfs(parent)
    except OSError:  # no statistics (some network file systems): not refused for that
        return
    free = st.f_bavail * st.f_frsize
    if free < MIN_FREE_BYTES:
        raise ValueError(f"{option} {path}: the file system of {parent} has {free} bytes free "
                         f"(No space left on device; at least {MIN_FREE_BYTES} needed)")
