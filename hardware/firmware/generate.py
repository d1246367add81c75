"""Generate the firmware's parameter tables, ``core/params_generated.hpp``, from the registry.

``python -m hardware.firmware.generate`` writes the header; ``--check`` only compares it with
what :data:`fpic_jax.PARAMS` gives and exits 1, naming the fix, when they differ. The header
holds the rig table's indices (``kP_<name>``), its schema ``kSchema`` (the entries of
:func:`hardware.params_table.default_schema`, byte for byte the same wire encoding), the choice
arrays, the buffer size and the X-macros of the firmware law's reals: ``FPIC_FIRMWARE_REALS``
(``ControllerParams<T>``, ``fpic_params``) and ``FPIC_FIRMWARE_TABLE_REALS`` (those of them the
application copies from the table).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import fpic_jax as fj

from ..params_table import BUFFER, default_schema

#: The generated header.
OUTPUT = Path(__file__).resolve().parent / "core" / "params_generated.hpp"
#: The command that writes it (named in its header and in the ``--check`` message).
COMMAND = "python -m hardware.firmware.generate"

_KINDS = {"float": "kKindFloat", "int": "kKindInt", "enum": "kKindEnum", "choice": "kKindChoice"}


def _number(x: float) -> str:
    """A C++ double literal of ``x`` that reads back to the same double (``kInf`` for ∞)."""
    x = float(x)
    if math.isinf(x):
        return "kInf" if x > 0 else "-kInf"
    if math.isnan(x):
        raise ValueError("a schema entry is NaN")
    return repr(x)


def _string(s: str) -> str:
    """A C++ string literal of ``s`` (UTF-8, as the wire encodes it)."""
    if any(ord(c) < 0x20 for c in s):
        raise ValueError(f"control character in {s!r}")
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _camel(name: str) -> str:
    return "".join(w[:1].upper() + w[1:] for w in name.split("_"))


def _choices_array(p) -> str | None:
    """The ``schema::`` array of an enum's names (``kControllers``) or a choice's values
    (``kDtChoices``), or ``None``."""
    if p.kind == "enum":
        return f"k{_camel(p.name)}s"
    if p.kind == "choice":
        return f"k{_camel(p.name)}Choices"
    return None


def _arrays(schema) -> list[str]:
    lines = []
    for p in schema:
        array = _choices_array(p)
        if array is None:
            continue
        if p.kind == "enum":
            items, ctype = ", ".join(_string(c) for c in p.choices), "const char*"
        else:
            items, ctype = ", ".join(_number(c) for c in p.choices), "double"
        lines.append(f"inline constexpr {ctype} {array}[] = {{{items}}};")
    return lines


def _entry(p) -> str:
    array = _choices_array(p)
    names = f"schema::{array}" if p.kind == "enum" else "nullptr"
    values = f"schema::{array}" if p.kind == "choice" else "nullptr"
    fields = [
        _string(p.name),
        _KINDS[p.kind],
        _string(p.unit),
        _number(p.lo),
        "true" if p.lo_inc else "false",
        _number(p.hi),
        "true" if p.hi_inc else "false",
        _number(p.default),
        str(len(p.choices)),
        names,
        values,
    ]
    return "    {" + ", ".join(fields) + "},"


def _xmacro(name: str, params) -> list[str]:
    lines = [f"#define {name}(X) \\"]
    for i, p in enumerate(params):
        more = " \\" if i < len(params) - 1 else ""
        lines.append(f"    X({p.name}) /* {p.label} */{more}")
    return lines


def render() -> str:
    """The header's text, from :data:`fpic_jax.PARAMS`."""
    schema = default_schema()
    reals = fj.PARAMS.firmware_reals()
    table_reals = [p for p in reals if p.rig_index is not None]
    indices = [f"    kP_{p.name}{' = 0' if i == 0 else ''}," for i, p in enumerate(schema)]
    lines = [
        f"// Generated from the parameter registry fpic_jax.PARAMS by `{COMMAND}`:",
        "// do not edit (change fpic_jax/_spec.py and rerun it; `--check` tests it is fresh).",
        "#pragma once",
        "#include <cstddef>",
        "#include <cstdint>",
        "",
        '#include "param_spec.hpp"',
        "",
        "// The firmware law's real parameters (ControllerParams<T>, fpic_params), in this order.",
        *_xmacro("FPIC_FIRMWARE_REALS", reals),
        "",
        "// Those of them in the rig's table (index kP_<name>): what a START copies from it.",
        *_xmacro("FPIC_FIRMWARE_TABLE_REALS", table_reals),
        "",
        "namespace fpic {",
        "",
        f"constexpr std::size_t kBuffer = {BUFFER};  // history buffer of the board: the largest H",
        "",
        "namespace schema {",
        *_arrays(schema),
        "}  // namespace schema",
        "",
        "// Indices of the parameters in the rig's table (the wire order).",
        "enum ParamIndex : std::uint8_t {",
        *indices,
        "    kParamCount",
        "};",
        "",
        "// default_schema() of hardware/params_table.py: the rig's entries of fpic_jax.PARAMS.",
        "inline constexpr ParamSpec kSchema[kParamCount] = {",
        *[_entry(p) for p in schema],
        "};",
        "",
        "}  // namespace fpic",
    ]
    return "\n".join(lines) + "\n"


def check(path: Path | None = None) -> str | None:
    """Why the header at ``path`` (default: :data:`OUTPUT`) is not what the registry gives, or
    ``None`` (fresh)."""
    path = OUTPUT if path is None else path
    if not path.exists():
        return f"{path} is missing: run `{COMMAND}`"
    have, want = path.read_bytes().decode("utf-8", "replace"), render()
    if have == want:
        return None
    pairs = zip(have.splitlines(), want.splitlines(), strict=False)
    line = next((i for i, (a, b) in enumerate(pairs) if a != b), None)
    where = f" (first at line {line + 1})" if line is not None else " (in its length)"
    return (
        f"{path} differs from what fpic_jax.PARAMS gives{where}: it is generated, do not "
        f"edit it; run `{COMMAND}`"
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog=COMMAND, description=__doc__.splitlines()[0])
    parser.add_argument(
        "--check",
        action="store_true",
        help="only check that the checked-in header is fresh (exit 1 if not)",
    )
    args = parser.parse_args(argv)
    if args.check:
        problem = check()
        if problem:
            print(problem, file=sys.stderr)
            return 1
        return 0
    OUTPUT.write_text(render(), encoding="utf-8")
    print(f"wrote {OUTPUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
