"""The rig's table, the ctypes bindings and the firmware's generated header agree with the
parameter registry fpic_jax.PARAMS (no compiler needed)."""

import ctypes

import pytest

import fpic_jax as fj
from hardware import gains
from hardware.firmware import bindings, generate
from hardware.params_table import SCHEMA, decode_schema, encode_schema


def test_generated_header_is_fresh():
    assert generate.check() is None, generate.check()
    assert generate.main(["--check"]) == 0


def test_generated_header_is_what_the_generator_writes():
    assert generate.OUTPUT.read_bytes().decode("utf-8") == generate.render()


def test_check_refuses_a_hand_edited_header(tmp_path):
    edited = tmp_path / "params_generated.hpp"
    edited.write_text(generate.render().replace("kP_H,", "kP_H = 3,"), encoding="utf-8")
    problem = generate.check(edited)
    assert problem is not None and "do not edit" in problem and generate.COMMAND in problem
    assert "line" in problem
    assert generate.check(tmp_path / "missing.hpp") is not None


def test_check_cli_exits_1_when_stale(monkeypatch, tmp_path, capsys):
    stale = tmp_path / "params_generated.hpp"
    stale.write_text("// hand-written\n", encoding="utf-8")
    monkeypatch.setattr(generate, "OUTPUT", stale)
    assert generate.main(["--check"]) == 1
    assert generate.COMMAND in capsys.readouterr().err


def test_schema_follows_the_registry():
    rig = fj.PARAMS.rig_table()
    assert [p.name for p in SCHEMA] == [p.name for p in rig]
    assert [p.rig_index for p in rig] == list(range(len(SCHEMA)))
    for entry, p in zip(SCHEMA, rig, strict=True):
        assert entry.default == p.default_for("dc-motor"), p.name
        assert entry.unit == (p.rig_unit or p.unit), p.name
        if p.rig_choices:
            assert entry.kind == "choice" and entry.choices == p.rig_choices
            assert (entry.lo, entry.hi) == (min(p.rig_choices), max(p.rig_choices))
        elif p.kind == "enum":
            assert entry.kind == "enum" and entry.choices == p.choices
        else:
            hi = (p.hi, p.hi_inc) if p.rig_hi is None else (p.rig_hi, True)
            assert (entry.lo, entry.lo_inc, entry.hi, entry.hi_inc) == (p.lo, p.lo_inc, *hi)
            assert entry.kind == {"real": "float", "integer": "int"}[p.kind]


def test_schema_bytes_round_trip():
    # The derived table was the hand-written one of firmware 1.0 byte for byte when the registry
    # took over (schema hash 4a0e2c0eaf1fae68); a registry change is a new schema, on both sides
    # (the header is generated), so the hash is not pinned here.
    assert decode_schema(encode_schema(SCHEMA)) == SCHEMA


@pytest.mark.parametrize(
    "name, default",
    [
        ("Lambda", 25.0),
        ("dt", 0.004),
        ("H", 350.0),
        ("f_c", 15.0),
        ("controller", 2.0),
        ("deformation", 0.0),
        ("pwm_limit", 255.0),
    ],
)
def test_rig_defaults(name, default):
    assert {p.name: p.default for p in SCHEMA}[name] == default


def test_bindings_scalars_are_the_firmware_reals():
    reals = [p.name for p in fj.PARAMS.firmware_reals()]
    assert list(bindings._SCALARS) == reals
    fields = [name for name, _ in bindings.Params._fields_]
    assert fields == ["block", "deformation", "H", "reserved", *reals]
    assert ctypes.sizeof(bindings.Params) == 16 + 8 * len(reals)


def test_header_lists_the_firmware_reals_and_indices():
    text = generate.render()
    reals = fj.PARAMS.firmware_reals()
    for p in reals:
        assert f"X({p.name})" in text
    for p in fj.PARAMS.rig_table():
        assert f"kP_{p.name}" in text
    table = text.split("FPIC_FIRMWARE_TABLE_REALS(X)")[1].split("namespace fpic")[0]
    assert [p.name for p in reals if f"X({p.name})" in table] == [
        p.name for p in reals if p.rig_index is not None
    ]


def test_number_literals_round_trip():
    for x in (0.0015, 1e-12, 1e6, 255.0, 2.0 * 3.141592653589793 / 2096.0):
        assert float(generate._number(x)) == x
    assert generate._number(float("inf")) == "kInf"


def test_rig_sensing_is_the_sensing_in_the_table():
    assert gains.RIG_SENSING == ("f_c",)
