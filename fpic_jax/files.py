"""Files and provenance: what the commands and records use to write their outputs.

Public home of the file plumbing (not in the top-level ``fpic_jax`` namespace):

* :func:`to_json` (a JSON-ready copy of arrays, NaN and infinities as strings),
  :func:`write_json` (atomic, fsynced), :func:`atomic_open` (a file that appears whole or not at
  all), :func:`atomic_folder` (the same for a folder), :func:`check_output_path` (refuse a path
  that cannot be written, before any work);
* :func:`git_commit`, :func:`package_version`, :func:`utc_timestamp`: the provenance fields of
  the fpic-gains/1, fpic-model/1 and log records.
"""

from ._json import atomic_folder, atomic_open, check_output_path, to_json, write_json
from ._provenance import git_commit, package_version, utc_timestamp

__all__ = ["atomic_folder", "atomic_open", "check_output_path", "git_commit", "package_version",
           "to_json", "utc_timestamp", "write_json"]
