"""The C++ firmware's application layer (hardware/firmware/core: params_table.hpp, storage.hpp,
app.hpp, ...) against the Python rig (hardware/params_table.py, storage.py, emulator.py),
through the host build's C ABI: number formatting and validation messages, the schema bytes
and hashes, whole request sessions answered byte for byte as the emulator's handler answers
them, storage images shared both ways and cut at every byte of a save, experiments (telemetry,
END reasons, limits, watchdog) and fuzzed frames. Skipped when there is no host ``g++``.
"""

from __future__ import annotations

import ctypes
import functools
import math
import random
import shutil
import struct
import tempfile
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hardware import frames, messages
from hardware.emulator import RigEmulator
from hardware.frames import Frame, FrameType
from hardware.messages import ErrorCode, Flag
from hardware.params_table import (
    SCHEMA,
    ParamError,
    ParamTable,
    check_all,
    encode_schema,
    index_of,
    schema_hash,
    values_hash,
)
from hardware.storage import SlotStorage, pack_slot, slot_size, unpack_slot
from tests.helpers import bad_payloads
from tests.helpers_firmware import (
    App,
    commit_msg,
    load_app,
    read_frames,
    request_bytes,
    set_msg,
    start_run,
    telemetry_samples,
)

# slow: each module builds its own host library of the firmware (a few s of g++)
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(shutil.which("g++") is None, reason="no host g++")]

T = FrameType
N = len(SCHEMA)
DEFAULTS = tuple(float(p.default) for p in SCHEMA)
RESOLUTION = 2 * math.pi / 2096  # the rig's encoder [rad/count]


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    from hardware.firmware.build import build_host_library

    return load_app(build_host_library(tmp_path_factory.mktemp("firmware_app")))


@pytest.fixture(scope="module")
def lib_float(tmp_path_factory):
    """The build in the DUE's scalar type (-DFPIC_SCALAR=float)."""
    from hardware.firmware.build import build_host_library

    return load_app(build_host_library(tmp_path_factory.mktemp("firmware_app_f"), scalar="float"))


@pytest.fixture(params=["double", "float"])
def both(request):
    """Each build: the protocol side must not depend on the controller's scalar type."""
    return request.getfixturevalue("lib" if request.param == "double" else "lib_float")


def _doubles(values):
    return (ctypes.c_double * len(values))(*values)


def _emulator(path):
    return RigEmulator(str(path))  # no pty: frames go through its reader and handler


def _emu_feed(emu, data: bytes) -> bytes:
    for f in emu.reader.feed(data):
        emu.handle(f)
    out = bytes(emu._out)
    emu._out.clear()
    return out


# -- formatting, schema, hashes --------------------------------------------------------------


def _fmt(lib, v: float) -> str:
    buf = ctypes.create_string_buffer(64)
    lib.fpic_format_g(v, buf, len(buf))
    return buf.value.decode()


SPECIAL = [
    0.0,
    -0.0,
    1.0,
    400.0,
    1e6,
    1e-12,
    0.5,
    0.0015,
    1234565.0,
    999999.5,
    9999995.0,
    0.1,
    1e300,
    5e-324,
    2.2250738585072014e-308,
    1.7976931348623157e308,
    1e-4,
    1e-5,
    123456.0,
    1234567.0,
    -3.5,
    math.inf,
    -math.inf,
    math.nan,
    125.0 / 3,
]


def test_format_g_is_pythons(lib):
    rng = random.Random(7)
    values = list(SPECIAL)
    for _ in range(3000):
        values.append(struct.unpack("<d", rng.getrandbits(64).to_bytes(8, "little"))[0])
        values.append(rng.uniform(-1e4, 1e4))
        values.append(round(rng.uniform(-1000, 1000), rng.randint(0, 8)))
        values.append(rng.randint(-(10**8), 10**8) / rng.choice([1, 2, 8, 10, 1000, 1e6]))
    bad = [(v, _fmt(lib, v), format(v, "g")) for v in values if _fmt(lib, v) != format(v, "g")]
    assert not bad, bad[:5]


def test_schema_bytes_and_hashes_are_pythons(lib):
    buf = ctypes.create_string_buffer(2048)
    n = lib.fpic_schema(buf, len(buf))
    assert buf.raw[:n] == encode_schema(SCHEMA) and n == len(encode_schema(SCHEMA))
    h = ctypes.create_string_buffer(8)
    lib.fpic_schema_hash(h)
    assert h.raw == schema_hash(SCHEMA)
    rng = random.Random(3)
    for _ in range(50):
        values = [rng.uniform(-1e3, 1e3) for _ in range(N)]
        lib.fpic_values_hash(_doubles(values), h)
        assert h.raw == values_hash(SCHEMA, values)
    lib.fpic_values_hash(_doubles(DEFAULTS), h)
    assert h.raw == ParamTable().hash()


# -- validation: the same messages and indices as ParamError --------------------------------


def _candidates(p) -> list[float]:
    lo, hi = float(p.lo), float(p.hi)
    c = [
        math.nan,
        math.inf,
        -math.inf,
        -0.0,
        0.0,
        -1.0,
        1.5,
        0.999,
        1e300,
        -1e300,
        2.5e-7,
        float(p.default),
        float(p.default) + 0.5,
        float(p.default) * 3,
    ]
    for x in (lo, hi):
        if math.isfinite(x):
            c += [
                x,
                math.nextafter(x, -math.inf),
                math.nextafter(x, math.inf),
                x - 1,
                x + 1,
                x * 2,
                x / 2,
            ]
    c += [float(x) for x in p.choices if not isinstance(x, str)]
    c += [len(p.choices), len(p.choices) - 1, len(p.choices) - 0.5]
    return c


def _stage_c(lib, index, value):
    idx = ctypes.c_int(-1)
    buf = ctypes.create_string_buffer(256)
    code = lib.fpic_param_stage(index, value, ctypes.byref(idx), buf, len(buf))
    return code, idx.value, buf.value.decode()


def test_validation_messages_for_every_parameter(lib):
    rng = random.Random(11)
    checked = refused = 0
    for i, p in enumerate(SCHEMA):
        values = _candidates(p) + [
            rng.uniform(
                -2 * abs(p.hi) if math.isfinite(p.hi) else -1e6,
                2 * abs(p.hi) if math.isfinite(p.hi) else 1e6,
            )
            for _ in range(40)
        ]
        for v in values:
            table = ParamTable()
            try:
                table.stage(i, v)
                expect = (0, -1, "")
            except ParamError as exc:
                expect = (ErrorCode.BAD_PARAM, exc.index, str(exc))
                refused += 1
            got = _stage_c(lib, i, v)
            assert got if expect[0] else got[0] == 0, (p.name, v)
            if expect[0]:
                assert got == expect, (p.name, v)
            checked += 1
    assert refused > 10 * N and checked - refused > 3 * N  # both outcomes, every parameter
    for index in (N, N + 1, 200, 255):
        with pytest.raises(ParamError) as exc:
            ParamTable().stage(index, 1.0)
        assert _stage_c(lib, index, 1.0) == (ErrorCode.BAD_PARAM, 0xFF, str(exc.value))


def _check_all_c(lib, values):
    idx = ctypes.c_int(-1)
    buf = ctypes.create_string_buffer(256)
    code = lib.fpic_param_check_all(_doubles(values), ctypes.byref(idx), buf, len(buf))
    return code, idx.value, buf.value.decode()


def test_cross_checks_and_check_all(lib):
    R, qmax, f_c, dt = (index_of(SCHEMA, k) for k in ("R", "qdd_max", "f_c", "dt"))
    cases = []
    for r, q in [(255.0, 255.0), (100.0, 255.0), (255.0000001, 255.0), (1e6, 1e6 + 1)]:
        v = list(DEFAULTS)
        v[R], v[qmax] = r, q
        cases.append(v)
    for d in (0.001, 0.0015, 0.002, 0.004):
        for fc in (0.5 / d, 0.5 / d - 1e-9, 0.5 / d + 1, 1e9, 124.99):
            v = list(DEFAULTS)
            v[dt], v[f_c] = d, fc
            cases.append(v)
    rng = random.Random(5)
    for _ in range(200):  # several bad values: the first one is reported
        v = list(DEFAULTS)
        for k in rng.sample(range(N), 3):
            v[k] = rng.choice([math.nan, -1.0, 1e9, 0.5, 7.0, 0.0])
        cases.append(v)
    cross = 0
    for v in cases:
        try:
            check_all(SCHEMA, v)
            expect = (0, -1, "")
        except ParamError as exc:
            code = ErrorCode.CROSS_CHECK if "/" in exc.name else ErrorCode.BAD_PARAM
            cross += code == ErrorCode.CROSS_CHECK
            expect = (code, exc.index, str(exc))
        got = _check_all_c(lib, v)
        assert (got == expect) if expect[0] else got[0] == 0, v
    assert cross >= 10


# -- sessions: the same request frames answered byte for byte --------------------------------


def _kernel(kind, n, offset, values=(), count=None):
    """A KERNEL payload: kind (0 paper, 1 soe, 2 taps), n, offset, then the values (soe:
    (rate, weight) pairs as f64, taps as f32); ``count`` overrides the header's count."""
    fmt = {1: "<dd", 2: "<f"}.get(kind, "")
    data = b"".join(struct.pack(fmt, *(v if isinstance(v, tuple) else (v,))) for v in values)
    return struct.pack("<BHHB", kind, n, offset, len(values) if count is None else count) + data


def _kernel_script():
    """KERNEL and KERNEL_GET (protocol 3) in a session of their own: bad lengths, kinds, n,
    offsets and values; a soe set staged in two chunks and committed with it, read back,
    hashed, saved; taps beyond H and the board's cycle refused at COMMIT; LOAD of the saved
    kernel; back to the paper kernel."""
    H = SCHEMA[index_of(SCHEMA, "H")].default
    taps300 = [1.0 - 0.0033 * k for k in range(300)]
    return [
        (59, T.HELLO, b""),  # session 5
        (60, T.KERNEL, b"\x01\x03"),  # shorter than the header
        (61, T.KERNEL, _kernel(1, 3, 0, [(0.9, 1.0)], count=2)),  # a value missing
        (62, T.KERNEL, _kernel(7, 0, 0)),  # no such kind
        (63, T.KERNEL, _kernel(0, 2, 0)),  # the paper kernel has no values
        (64, T.KERNEL, _kernel(1, 70, 0, [(0.9, 1.0)])),  # K > 64
        (65, T.KERNEL, _kernel(1, 3, 0, [(0.9, 1.0), (1.5, 1.0)])),  # a rate > 1
        (66, T.KERNEL, _kernel(1, 3, 0, [(0.9, 1.0), (0.99, 2.0)])),  # staged 1
        (67, T.KERNEL, _kernel(1, 3, 1, [(0.5, 1.0)])),  # not the next offset
        (68, T.COMMIT, commit_msg(1, 5)),  # incomplete: CROSS_CHECK
        (69, T.KERNEL, _kernel(1, 3, 2, [(0.5, 1.0), (0.5, 1.0)])),  # passes n
        (70, T.KERNEL, _kernel(1, 3, 2, [(1.0, math.nan)])),  # a weight not finite
        (71, T.KERNEL, _kernel(1, 3, 2, [(1.0, 0.5)])),  # staged 2
        (72, T.COMMIT, commit_msg(2, 5)),
        (73, T.KERNEL_GET, struct.pack("<H", 0)),
        (74, T.KERNEL_GET, struct.pack("<H", 4)),  # beyond n
        (75, T.KERNEL_GET, b""),
        (76, T.HASH, b""),
        (77, T.SAVE, b""),
        (78, T.KERNEL, _kernel(2, 5, 0, [1.0, 2.0, 0.0, -1.0, 1.0])),  # a negative tap
        (79, T.KERNEL, _kernel(2, int(H) + 50, 0, [1.0] * 200)),
        (80, T.KERNEL, _kernel(2, int(H) + 50, 200, [0.5] * int(H - 150))),
        (81, T.COMMIT, commit_msg(2, 5)),  # M > H: CROSS_CHECK
        (82, T.KERNEL, _kernel(2, 300, 0, taps300[:254])),
        (83, T.KERNEL, _kernel(2, 300, 254, taps300[254:])),
        (84, T.COMMIT, commit_msg(4, 5)),
        (85, T.KERNEL_GET, struct.pack("<H", 0)),
        (86, T.KERNEL_GET, struct.pack("<H", 254)),
        (87, T.SET, set_msg(index_of(SCHEMA, "dt"), 0.001)),
        (88, T.KERNEL, _kernel(1, 32, 0, [(0.5 + 0.01 * k, 1.0) for k in range(32)])),
        (89, T.COMMIT, commit_msg(2, 5)),  # the board's cycle: CROSS_CHECK naming the limit
        (90, T.KERNEL, _kernel(2, 3, 0, [0.0, 0.0, 0.0])),
        (91, T.COMMIT, commit_msg(3, 5)),  # taps summing to 0
        (92, T.LOAD, b""),  # the saved soe set
        (93, T.KERNEL_GET, struct.pack("<H", 0)),
        (94, T.HASH, b""),
        (95, T.HELLO, b""),  # session 6
        (96, T.KERNEL, _kernel(0, 0, 0)),
        (97, T.COMMIT, commit_msg(1, 6)),
        (98, T.KERNEL_GET, struct.pack("<H", 0)),
        (99, T.HASH, b""),
    ]


def _session_script():
    """(seq, type, payload[, version]) of a scripted host session (no valid START: that would
    compile the emulator's JAX loop; experiments are checked on the C++ side below)."""
    i = {p.name: k for k, p in enumerate(SCHEMA)}
    s = [
        (1, T.HELLO, b""),
        (2, T.GET, b""),
        (3, T.HASH, b""),
        (4, T.SET, set_msg(i["Lambda"], 30.0)),
        (5, T.SET, set_msg(i["H"], 2400.0)),
        (6, T.SET, set_msg(i["H"], 12.5)),
        (7, T.SET, set_msg(i["controller"], 7.0)),
        (8, T.SET, set_msg(i["dt"], 0.003)),
        (9, T.SET, set_msg(i["Lambda"], math.nan)),
        (10, T.SET, set_msg(i["eps"], -math.inf)),
        (11, T.SET, set_msg(99, 1.0)),
        (12, T.SET, b"\x04\x00"),
        (13, T.COMMIT, commit_msg(1, 1)),  # session 1 staged one value (Lambda)
        (13, T.COMMIT, commit_msg(1, 1)),  # a retry: the cached reply
        (13, T.SET, set_msg(i["lam"], 50.0)),  # same seq, other type: answered afresh
        (14, T.GET, b""),
        (15, T.SET, set_msg(i["R"], 100.0)),
        (16, T.COMMIT, commit_msg(2, 1)),  # R ≤ qdd_max: CROSS_CHECK
        (17, T.SET, set_msg(i["R"], 1e6)),
        (18, T.SET, set_msg(i["f_c"], 200.0)),
        (19, T.COMMIT, commit_msg(4, 1)),  # f_c above Nyquist at dt = 4 ms
        (20, T.HELLO, b""),  # discards the staged set
        (21, T.COMMIT, commit_msg(0, 2)),  # session 2, nothing staged
        (22, T.LOAD, b""),  # nothing stored yet
        (23, T.SAVE, b""),
        (24, T.SET, set_msg(i["lam"], 70.0)),
        (25, T.COMMIT, commit_msg(1, 2)),
        (26, T.SAVE, b""),
        (27, T.SAVE, b""),
        (28, T.SET, set_msg(i["lam"], 80.0)),
        (29, T.COMMIT, commit_msg(1, 2)),
        (30, T.LOAD, b""),  # back to lam = 70
        (31, T.GET, b""),
        (32, T.HEARTBEAT, b""),  # no reply
        (33, T.STOP, b""),
        (34, T.ESTOP, b""),
        (35, T.TELEMETRY, b"x"),
        (36, T.ACK, b""),
        (37, 0x7F, b""),
        (38, 0xFF, b"abc"),
        (39, T.GET, b"", 1),  # another protocol version (the old one)
        (40, T.START, b"\x00"),
        (41, T.START, struct.pack("<BfH", 9, 10.0, 1)),  # no such experiment
        (42, T.START, struct.pack("<BfH", 0, 0.0, 1)),
        (43, T.START, struct.pack("<BfH", 0, math.nan, 1)),
        (44, T.START, struct.pack("<BfH", 1, 4000.0, 1)),
        (45, T.START, struct.pack("<BfH", 1, 10.0, 0)),
        (46, T.HASH, b"", 0),
        (46, T.HASH, b""),  # same (seq, type): the cached BAD_VERSION reply
        (47, T.HELLO, b""),
        (47, T.HELLO, b""),  # HELLO is always answered afresh
        (48, T.SET, set_msg(i["watchdog_ms"], 19.0)),
        (49, T.SET, set_msg(i["pos_limit"], 1000.0)),
        (50, T.COMMIT, commit_msg(1, 4)),  # sessions 3 and 4: the two HELLOs
        (0xFFFF, T.HASH, b""),
        (0, T.GET, b""),
        # sessions (issue 13): a COMMIT applies its own session's whole staging or nothing
        (51, T.COMMIT, commit_msg(0, 3)),  # an old session: SESSION
        (52, T.SET, set_msg(i["lam"], 60.0)),
        (53, T.COMMIT, commit_msg(2, 4)),  # a count that is not the session's: SESSION
        (54, T.COMMIT, commit_msg(1, 5)),  # a session not yet opened: SESSION
        (55, T.COMMIT, commit_msg(1, 4)),
        (56, T.HEARTBEAT, b"\x01\x00"),  # no experiment: ignored
        (57, T.HEARTBEAT, b"\x01"),  # the wrong length: ignored too
        (58, T.ESTOP, b"\x00"),  # BAD_PAYLOAD (and the motor off, were it running)
    ]
    s += _kernel_script()
    s += [(100 + k, t, p) for k, (t, p, _) in enumerate(bad_payloads())]
    return s


def _boot(emu) -> bytes:
    """The emulator's boot HELLO, as its pty would carry it."""
    try:
        emu.open()
        return bytes(emu._out)
    finally:
        emu.close()


def test_boot_hello_is_the_emulators(lib, tmp_path):
    expected = _boot(_emulator(tmp_path / "e.bin"))
    with App(lib) as app:
        assert app.boot == expected
    hello = messages.Hello.unpack(frames.decode(expected[:-1]).payload)
    assert hello.schema_hash == schema_hash(SCHEMA) and hello.buffer == 2000
    assert (hello.session, hello.storage) == (0, messages.StorageState.BLANK)


def test_boot_hello_reports_the_storage_as_the_emulator(lib, tmp_path):
    """A valid set, a blank, a corrupt or another schema's storage: the same boot HELLO, and
    the same warning byte (issue 13: a corrupt storage booted on the defaults silently)."""
    S = messages.StorageState
    good = pack_slot(3, schema_hash(SCHEMA), _valid_set(Lambda=30.0)) + b"\xff" * slot_size(N)
    images = {
        S.OK: good,
        S.BLANK: b"\xff" * (2 * slot_size(N)),
        S.CORRUPT: bytes(range(256)) + bytes(2 * slot_size(N) - 256),
        S.OTHER_SCHEMA: pack_slot(5, b"\x01" * 8, DEFAULTS) + b"\xff" * slot_size(N),
    }
    for k, (state, image) in enumerate(images.items()):
        path = tmp_path / f"e{k}.bin"
        path.write_bytes(image)
        expected = _boot(_emulator(path))
        with App(lib, image) as app:
            assert app.boot == expected, state
        hello = messages.Hello.unpack(frames.decode(expected[:-1]).payload)
        assert hello.storage == state


def test_scripted_session_byte_for_byte(both, tmp_path):
    lib = both
    emu = _emulator(tmp_path / "e.bin")
    replies = 0
    with App(lib) as app:
        for step in _session_script():
            wire = request_bytes(*step)
            want, got = _emu_feed(emu, wire), app.feed(wire)
            assert got == want, (step, read_frames(got), read_frames(want))
            replies += len(read_frames(want))
        assert app.flash() == (tmp_path / "e.bin").read_bytes()  # the same two saved slots
        assert app.applied() == emu.table.applied
    assert replies == sum(step[1] != T.HEARTBEAT for step in _session_script())


def test_every_request_checks_its_payload_length(both):
    """Issue 13: HELLO, GET, HASH, COMMIT, SAVE, LOAD, STOP, ESTOP with extra bytes were ACKed
    (SAVE + 1 byte wrote the flash); now each type's exact length, as in the emulator."""
    with App(both) as app:
        flash, applied = app.flash(), app.applied()
        for seq, (t, payload, message) in enumerate(bad_payloads()):
            (r,) = app.request(seq, t, payload)
            err = messages.ErrorReply.unpack(r.payload)
            assert (r.type, err.code, err.request_type) == (T.ERROR, ErrorCode.BAD_PAYLOAD, t)
            assert err.message == message
        assert app.flash() == flash and app.applied() == applied


def test_commit_needs_its_sessions_whole_staging(lib):
    """Issue 13: another client's HELLO discarded the staging and the next COMMIT applied a mix;
    now a COMMIT names its session and how many values it staged, or nothing is applied."""
    lam = index_of(SCHEMA, "lam")
    with App(lib) as app:
        (a,) = app.request(1, T.HELLO)
        a = messages.Hello.unpack(a.payload).session
        app.request(2, T.SET, set_msg(index_of(SCHEMA, "f_c"), 20.0))
        (b,) = app.request(3, T.HELLO)  # another client
        b = messages.Hello.unpack(b.payload).session
        app.request(4, T.SET, set_msg(lam, 70.0))  # a's next value
        for seq, payload in ((5, commit_msg(2, a)), (6, commit_msg(0, b))):
            (r,) = app.request(seq, T.COMMIT, payload)
            err = messages.ErrorReply.unpack(r.payload)
            assert err.code == ErrorCode.SESSION and "nothing applied" in err.message
        assert app.applied() == DEFAULTS and (a, b) == (1, 2)
        (r,) = app.request(7, T.COMMIT, commit_msg(1, b))
        assert r.type == T.ACK and app.applied() == _valid_set(lam=70.0)


def _same_replies(lib, emu, script) -> dict:
    """``script`` fed to the emulator and to app.hpp: the same replies and the same frame types
    (telemetry's samples aside: the emulator computes its first chunk at START, the C++ board
    ran no tick); returns each step's first reply, by seq."""
    replies = {}
    with App(lib) as app:
        for step in script:
            wire = request_bytes(*step)
            want, got = read_frames(_emu_feed(emu, wire)), read_frames(app.feed(wire))
            answers = [f for f in got if f.type != T.TELEMETRY]
            assert answers == [f for f in want if f.type != T.TELEMETRY], step
            assert [f.type for f in got] == [f.type for f in want], step
            if answers:
                replies[step[0]] = answers[0]
    return replies


def test_a_run_byte_for_byte(lib, tmp_path, monkeypatch):
    """START and its run token (a retry gets the same), BUSY while it runs, the owner's and a
    stranger's HEARTBEATs, an ESTOP with a bad payload: answered alike by the emulator (with its
    firmware controller: no JAX compile) and the C++, telemetry aside (the emulator's END
    repeats its first computed sample, the C++ board's ran no tick)."""
    from hardware.firmware import bindings

    monkeypatch.setenv(bindings.CACHE_ENV, str(tmp_path / "cache"))
    emu = RigEmulator(str(tmp_path / "e.bin"), controller="firmware")
    start = struct.pack("<BfH", 0, 1.0, 50)
    script = [
        (1, T.HELLO, b""),  # session 1
        (2, T.START, start),  # run 2
        (2, T.START, start),  # a retry: the same token, no second start
        (3, T.COMMIT, commit_msg(0, 1)),  # BUSY
        (4, T.HEARTBEAT, struct.pack("<H", 1)),  # the session's token is not the run's
        (5, T.HEARTBEAT, struct.pack("<H", 2)),
        (6, T.START, start),  # BUSY
        (7, T.ESTOP, b"\x00"),  # the motor off, then BAD_PAYLOAD
        (8, T.HASH, b""),
    ]
    try:
        _same_replies(lib, emu, script)
        assert emu.experiment is None and emu.ended == [Flag.ESTOP | Flag.END]
    finally:
        emu.close()


def test_messages_name_the_parameter_and_range(lib):
    with App(lib) as app:
        (r,) = app.request(5, T.SET, set_msg(3, 2400.0))
    assert r.seq == 5 and r.type == T.ERROR
    err = messages.ErrorReply.unpack(r.payload)
    assert (err.code, err.request_type, err.index) == (ErrorCode.BAD_PARAM, T.SET, 3)
    assert err.message == "H must be in [1, 2000] steps, got 2400"


# -- storage ---------------------------------------------------------------------------------


def _valid_set(**changes):
    v = list(DEFAULTS)
    for k, x in changes.items():
        v[index_of(SCHEMA, k)] = x
    return tuple(v)


def test_python_image_boots_in_cpp_and_back(lib, tmp_path):
    path = tmp_path / "e.bin"
    store = SlotStorage(path, N)
    a, b = _valid_set(Lambda=30.0, H=100.0), _valid_set(lam=50.0, dt=0.0015, f_c=20.0)
    store.save(schema_hash(SCHEMA), a)
    store.save(schema_hash(SCHEMA), b)
    with App(lib, path.read_bytes()) as app:
        assert app.applied() == b  # booted on the newest slot
        (r,) = app.request(1, T.SET, set_msg(index_of(SCHEMA, "Lambda"), 40.0))
        (r,) = app.request(2, T.COMMIT, commit_msg(1))
        (r,) = app.request(3, T.SAVE)
        gen, h = messages.STORED.unpack(r.payload[1:])
        image = app.flash()
    assert gen == 2 and h == values_hash(
        SCHEMA, _valid_set(lam=50.0, dt=0.0015, f_c=20.0, Lambda=40.0)
    )
    path.write_bytes(image)
    got = SlotStorage(path, N).load()
    assert got.generation == 2 and got.values[index_of(SCHEMA, "Lambda")] == 40.0
    assert unpack_slot(image[: slot_size(N)]).values == got.values  # slot 0 overwritten (gen 0)
    # A set for another schema, or a blank image: boot on the defaults, LOAD refused.
    other = pack_slot(5, b"\x01" * 8, b) + b"\xff" * slot_size(N)
    for flash in (other, b"\xff" * (2 * slot_size(N)), b"\x00" * (2 * slot_size(N))):
        with App(lib, flash) as app:
            assert app.applied() == DEFAULTS
            (r,) = app.request(1, T.LOAD)
            err = messages.ErrorReply.unpack(r.payload)
            assert err.code == ErrorCode.STORAGE
            assert err.message in (
                "the stored set was written for another parameter schema",
                "nothing valid is stored (SAVE first)",
            )


def test_cut_at_every_byte_of_a_save(both, tmp_path):
    lib = both
    path = tmp_path / "e.bin"
    store = SlotStorage(path, N)
    h = schema_hash(SCHEMA)
    first, second = _valid_set(Lambda=30.0), _valid_set(Lambda=31.0)
    store.save(h, first)
    store.save(h, second)  # the next save overwrites first's slot (0)
    good = path.read_bytes()
    third = _valid_set(Lambda=32.0)
    size = slot_size(N)
    used = 20 + 8 * N + 3 + 4  # head, values, the paper kernel (kind, n), CRC: then 0xFF
    for k in [*range(used), used, used + 1, size - 1]:
        done = k >= used  # a cut in the 0xFF padding: the new slot is whole already
        with App(lib, good) as app:
            assert app.applied() == second
            app.request(1, T.SET, set_msg(index_of(SCHEMA, "Lambda"), 32.0))
            app.request(2, T.COMMIT, commit_msg(1))
            app.lib.fpic_app_flash_cut(app.h, k)
            (r,) = app.request(3, T.SAVE)
            assert r.type == T.ERROR and r.payload[0] == ErrorCode.STORAGE, k
            cut = app.flash()
            (r,) = app.request(4, T.LOAD)
            assert r.type == T.ACK and messages.STORED.unpack(r.payload[1:])[0] == 1 + done, k
            assert app.applied() == (third if done else second), k
        path.write_bytes(good)  # the same cut on the Python side: the same bytes
        store.write_limit = k
        with pytest.raises(OSError):
            store.save(h, third)
        assert path.read_bytes() == cut, k
        with App(lib, cut) as app:  # and a reboot on the cut image takes the last good set
            assert app.applied() == (third if done else second), k
    with App(lib, good) as app:
        app.request(1, T.SET, set_msg(index_of(SCHEMA, "Lambda"), 32.0))
        app.request(2, T.COMMIT, commit_msg(1))
        (r,) = app.request(3, T.SAVE)
        assert messages.STORED.unpack(r.payload[1:])[0] == 2
        path.write_bytes(app.flash())
    assert SlotStorage(path, N).load().values == third


def test_page_aligned_slots(lib):
    """A board with 256-byte flash pages puts slot 1 at the next whole page (the DUE: 33 pages
    a slot): a save never touches the other slot's pages; the slots are the emulator's."""
    size = slot_size(N)
    stride = -(-size // 256) * 256
    with App(lib, b"\xff" * (2 * stride), stride=stride) as app:
        for seq, lam in ((1, 50.0), (4, 60.0), (7, 70.0)):
            app.request(seq, T.SET, set_msg(index_of(SCHEMA, "lam"), lam))
            app.request(seq + 1, T.COMMIT, commit_msg(1))
            app.request(seq + 2, T.SAVE)
        image = app.flash()
    assert image[size:stride] == b"\xff" * (stride - size)
    assert image[stride + size :] == b"\xff" * (len(image) - stride - size)
    s0, s1 = unpack_slot(image[:size]), unpack_slot(image[stride : stride + size])
    assert (s0.generation, s1.generation) == (2, 1)
    assert s0.values == _valid_set(lam=70.0) and s1.values == _valid_set(lam=60.0)
    with App(lib, image, stride=stride) as app:
        assert app.applied() == _valid_set(lam=70.0)
    with App(lib, b"\xff" * 200, stride=stride) as app:  # too small for the stride: STORAGE
        (r,) = app.request(1, T.SAVE)
        assert r.type == T.ERROR and r.payload[0] == ErrorCode.STORAGE


def test_bts7960_split(lib):
    rpwm, lpwm = ctypes.c_uint(), ctypes.c_uint()

    def split(duty, full=255):
        lib.fpic_bts7960_split(ctypes.c_double(duty), full, ctypes.byref(rpwm), ctypes.byref(lpwm))
        return rpwm.value, lpwm.value

    assert split(100.0) == (100, 0) and split(-100.0) == (0, 100) and split(0.0) == (0, 0)
    assert split(300.0) == (255, 0) and split(-1e9) == (0, 255)  # clamped to full scale
    assert split(math.nan) == (0, 0) and split(-0.0) == (0, 0)
    assert split(255.0, 4095) == (4095, 0) and split(-127.5, 4095) == (0, 2048)
    assert split(0.4) == (0, 0) and split(0.6) == (1, 0)  # rounded to the nearest count


# -- experiments (C++ side) ------------------------------------------------------------------


def _track(t):
    """Encoder count of a shaft exactly on the trajectory 4π·cos(0.2πt), relative to START."""
    return round(4 * math.pi * math.cos(0.2 * math.pi * t) / RESOLUTION) - 4192


def _run_token(replies) -> int:
    """The run token of START's ACK (HEARTBEATs must carry it)."""
    (ack,) = replies
    assert ack.type == T.ACK and ack.payload[0] == T.START and len(ack.payload) == 3
    return struct.unpack("<H", ack.payload[1:])[0]


def test_experiment_telemetry_and_end(lib):
    with App(lib) as app:
        (ack,) = start_run(app, 1, duration=0.2, decimation=5)  # 50 steps at dt = 4 ms
        assert ack.type == T.ACK and ack.payload == bytes([T.START]) + struct.pack("<H", 1)
        for cmd in (T.COMMIT, T.LOAD, T.START):
            payload = {T.COMMIT: commit_msg(0), T.START: struct.pack("<BfH", 0, 1.0, 1)}
            (r,) = app.request(2, cmd, payload.get(cmd, b""))
            assert r.type == T.ERROR and r.payload[0] == ErrorCode.BUSY
        out = []
        for i in range(60):
            running, pwm = app.tick(_track(i * 0.004))
            out += read_frames(app.take())
            assert abs(pwm) <= 255
            if not running:
                break
        samples = telemetry_samples(out)
        assert [s.step for s in samples] == list(range(0, 50, 5)) + [49]
        assert [s.flags & Flag.END for s in samples] == [0] * 10 + [Flag.END]
        assert samples[-1].flags & messages.FAULTS == 0
        assert [f.seq for f in out] == list(range(11))  # the rig's own counter
        assert samples[3].t == pytest.approx(0.06) and abs(samples[3].e) < 2 * RESOLUTION
        assert app.tick(0) == (0, 0.0)  # after the end: motor off


@pytest.mark.parametrize("reason", ["stop", "estop", "watchdog"])
def test_stop_estop_watchdog_repeat_the_last_sample(both, reason):
    lib = both
    with App(lib) as app:
        run = _run_token(start_run(app, 1, duration=10.0, decimation=1))
        for i in range(20):
            app.time(i * 4000)
            app.tick(_track(i * 0.004))
            if i % 5 == 0:
                app.feed(request_bytes(100 + i, T.HEARTBEAT, struct.pack("<H", run)))
        sent = telemetry_samples(read_frames(app.take()))
        assert sent[-1].step == 19 and all(s.flags & Flag.END == 0 for s in sent)
        if reason == "watchdog":
            app.time(19 * 4000 + 500_001)  # watchdog_ms = 500 since the last frame (step 15)
            app.tick(_track(0.08))
            out = read_frames(app.take())
            flag = Flag.WATCHDOG
        else:
            out = app.request(9, T.STOP if reason == "stop" else T.ESTOP)
            assert out[-1].type == T.ACK and out[-1].seq == 9
            flag = Flag.STOPPED if reason == "stop" else Flag.ESTOP
        (end,) = telemetry_samples(out)
        assert end.step == 19 and end.flags & (Flag.END | flag) == Flag.END | flag
        assert end._replace(flags=0) == sent[-1]._replace(flags=0)
        assert app.tick(0) == (0, 0.0)


def test_watchdog_is_fed_only_by_the_run_owner(lib):
    """Issue 13: another process's HEARTBEATs kept the motor running after the run client was
    killed; only those carrying START's run token feed the watchdog now."""
    with App(lib) as app:
        run = _run_token(start_run(app, 1, duration=10.0, decimation=50))
        out = b""
        for k, payload in enumerate([b"", struct.pack("<H", run + 1), b"\x00" * 3] * 40):
            app.time(k * 20_000)  # 20 ms apart: 2.4 s of foreign heartbeats
            out += app.feed(request_bytes(50 + k, T.HEARTBEAT, payload))
            app.tick(_track(k * 0.004))
            if not app.lib.fpic_app_running(app.h):
                break
        assert k * 20_000 == 520_000  # 500 ms after START, whatever arrived meanwhile
        end = telemetry_samples(read_frames(out + app.take()))[-1]
        assert end.flags & (Flag.END | Flag.WATCHDOG) == Flag.END | Flag.WATCHDOG
        run = _run_token(start_run(app, 2, duration=10.0, decimation=50))
        for k in range(120):  # the owner's heartbeats keep it running
            app.time(600_000 + k * 20_000)
            app.feed(request_bytes(200 + k, T.HEARTBEAT, struct.pack("<H", run)))
            app.tick(_track(k * 0.004))
        assert app.lib.fpic_app_running(app.h) == 1


def test_limits_cut_the_drive(both):
    lib = both
    i = {p.name: k for k, p in enumerate(SCHEMA)}
    with App(lib) as app:
        app.request(1, T.SET, set_msg(i["pwm_limit"], 50.0))
        app.request(2, T.SET, set_msg(i["pos_limit"], 13.0))
        app.request(3, T.COMMIT, commit_msg(2))
        start_run(app, 4, duration=5.0, decimation=1)
        # the shaft 0.5 rad behind the trajectory: a large push, limited to 50
        _, pwm = app.tick(_track(0.0) - round(0.5 / RESOLUTION))
        (s,) = telemetry_samples(read_frames(app.take()))
        assert pwm == pytest.approx(50.0) and s.pwm == pytest.approx(50.0)
        assert s.flags & Flag.PWM_LIMITED and abs(s.qdd_def) > 50
        # the shaft beyond pos_limit (13 rad > 4π): END | POS_LIMIT, motor off
        running, pwm = app.tick(_track(0.004) + round(1.0 / RESOLUTION))
        (s,) = telemetry_samples(read_frames(app.take()))
        assert (running, pwm) == (0, 0.0)
        assert s.flags & (Flag.END | Flag.POS_LIMIT) == Flag.END | Flag.POS_LIMIT and s.step == 1


def test_slow_link_keeps_replies_whole_and_the_end_frame(lib):
    with App(lib) as app:
        lib.fpic_app_set_tx_room(app.h, 7)  # the link takes 7 bytes per write
        first = app.feed(request_bytes(1, T.HELLO))
        assert 0 < len(first) < 30  # three polls of 7 bytes
        (r,) = read_frames(first + b"".join(app.take() for _ in range(200)))
        assert r.type == T.HELLO and r.payload == messages.Hello.unpack(r.payload).pack()
        lib.fpic_app_set_tx_room(app.h, 0)  # blocked: telemetry fills the buffer, then drops
        start_run(app, 2, duration=5.0, decimation=1)
        for i in range(500):
            app.tick(_track(i * 0.004))
        app.request(3, T.STOP)
        lib.fpic_app_set_tx_room(app.h, 1 << 20)
        out = read_frames(app.take())
        samples = telemetry_samples(out)
        assert lib.fpic_app_tx_dropped(app.h) > 0 and 50 < len(samples) < 500
        assert samples[-1].flags & Flag.STOPPED and samples[-1].step == 499
        assert [s.step for s in samples[:-1]] == list(range(len(samples) - 1))
        assert out[-1].type == T.ACK and out[-1].seq == 3


def test_stop_before_the_first_step_reports_step_zero_at_rest(lib):
    with App(lib) as app:
        start_run(app, 1)
        out = app.request(2, T.STOP)
        (end,) = telemetry_samples(out)
        assert end == messages.Sample(0, *([0.0] * 10), int(Flag.END | Flag.STOPPED))


def test_unsupported_controller_is_refused_at_start(lib):
    with App(lib) as app:
        app.request(1, T.SET, set_msg(0, 1.0))  # ws
        app.request(2, T.COMMIT, commit_msg(1))
        (r,) = start_run(app, 3)
        err = messages.ErrorReply.unpack(r.payload)
        assert err.code == ErrorCode.BAD_PARAM and "controller ws" in err.message


# -- fuzz: random and mutated frames --------------------------------------------------------

REQUESTS = [
    T.HELLO,
    T.SET,
    T.COMMIT,
    T.GET,
    T.SAVE,
    T.LOAD,
    T.HASH,
    T.STOP,
    T.ESTOP,
    T.RESET,
    T.HEARTBEAT,
    T.TELEMETRY,
    T.ACK,
    0x00,
    0x42,
]

_V = frames.PROTOCOL_VERSION
_frame = st.tuples(
    st.integers(0, 6),  # seq (small: repeats hit the reply cache)
    st.sampled_from(REQUESTS),
    st.one_of(
        st.binary(max_size=12),
        st.builds(set_msg, st.integers(0, 25), st.floats(allow_nan=True, allow_infinity=True)),
        st.builds(
            set_msg,
            st.integers(0, N - 1),
            st.sampled_from([0.0, 1.0, 2.0, 350.0, 0.004, 1e6, 255.0, 500.0]),
        ),
        st.builds(commit_msg, st.integers(0, 3), st.integers(0, 3)),  # sessions 0-3
    ),
    st.sampled_from([_V, _V, _V, _V, 0, _V - 1]),  # version
    st.binary(max_size=3),  # garbage before it
)


@given(st.lists(_frame, max_size=25))
@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_fuzzed_sessions_answered_as_the_emulator(lib, script):
    with tempfile.TemporaryDirectory() as d:
        emu = _emulator(f"{d}/e.bin")
        with App(lib) as app:
            for seq, type_, payload, version, garbage in script:
                wire = garbage + request_bytes(seq, type_, payload, version)
                want, got = _emu_feed(emu, wire), app.feed(wire)
                assert got == want
            assert app.applied() == emu.table.applied


_start_payload = st.one_of(
    st.binary(min_size=1, max_size=80),
    st.builds(
        lambda k, d, n: struct.pack("<BfH", k, d, n),
        st.integers(0, 2),
        st.floats(width=32, allow_nan=True, allow_infinity=True),
        st.integers(0, 3),
    ),
)


@given(st.binary(max_size=2000), st.lists(_start_payload, max_size=10))
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_random_bytes_never_crash_and_replies_are_valid(lib, noise, chunks):
    with App(lib) as app:
        data = noise + b"".join(b"\x00" + frames.encode(Frame(7, T.START, c)) for c in chunks)
        reader = frames.FrameReader()
        replies = list(reader.feed(app.feed(data)))
        for k in range(30):
            app.tick(k)
            replies += list(reader.feed(app.take()))
        assert not any(reader.errors.values())
        assert all(f.type in (T.ACK, T.ERROR, T.HELLO, T.TELEMETRY) for f in replies)
        assert all(f.version == frames.PROTOCOL_VERSION for f in replies)
        app.request(1, T.STOP)
        (r,) = app.request(2, T.HASH)
        assert r.payload == bytes([T.HASH]) + values_hash(SCHEMA, app.applied())


# -- the C++ experiment replayed on the emulator's encoder readings -------------------------


REPLAYS = {  # whole runs of the paper's experiments on the emulator's rig (Load 1)
    # name: (table changes, experiment, duration [s], flags that must occur in the run)
    "wspd-trajectory-limited": (
        {"pwm_limit": 120.0, "vel_limit": 3.0},
        "trajectory",
        45.0,
        Flag.PWM_LIMITED | Flag.VEL_LIMITED,
    ),
    "pid-trajectory": ({"controller": 0.0, "dt": 0.0015, "Lambda": 30.0}, "trajectory", 45.0, 0),
    "pid-none-setpoints": (
        {"controller": 0.0, "deformation": 2.0, "dt": 0.0015, "Lambda": 30.0},
        "setpoints",
        15.0,
        Flag.PWM_LIMITED,
    ),
}


@functools.cache
def _emulator_run(name):
    """The emulator's samples of one whole experiment (``rig_model.Experiment``)."""
    from hardware.rig_model import Experiment

    changes, experiment, duration, _ = REPLAYS[name]
    values = _valid_set(**changes)
    names = [p.name for p in SCHEMA]
    exp = Experiment(dict(zip(names, values, strict=True)), experiment, duration, "1")
    want = []
    while not exp.done:
        want += exp.advance()
    assert len(want) == exp.n_steps
    return values, want


@pytest.mark.parametrize("name", sorted(REPLAYS))
@pytest.mark.parametrize("scalar,tol", [("double", 1e-6), ("float", 1e-3)])
def test_experiment_replays_the_emulators_rig(request, name, scalar, tol):
    """The emulator's rig runs a whole experiment (45 s trajectory, 15 s set-points); the C++
    firmware, fed each step's encoder count, sends the same telemetry: step and flags identical
    at every step, the f32 fields within tol of each signal's largest value (measured: double
    ≤ 6e-8, i.e. the f32 rounding; float ≤ 4.4e-4, PID's PWM over 45 s)."""
    import fpic_jax

    assert fpic_jax.SensingParams().resolution == RESOLUTION  # app.hpp's kResolution
    lib = request.getfixturevalue("lib" if scalar == "double" else "lib_float")
    values, want = _emulator_run(name)
    _, experiment, duration, occur = REPLAYS[name]
    kind = messages.EXPERIMENTS.index(experiment)
    q0 = 4192 if experiment == "trajectory" else 0
    with App(lib) as app:
        for k, x in enumerate(values):
            app.request(k, T.SET, set_msg(k, x))
        assert app.request(N, T.COMMIT, commit_msg(N))[0].type == T.ACK
        start_run(app, N + 1, kind=kind, duration=duration, decimation=1)
        got = []
        for s in want:
            running, _ = app.tick(round(s.q / RESOLUTION) - q0)
            got += telemetry_samples(read_frames(app.take()))
        assert running == 0
    assert [s.step for s in got] == [s.step for s in want]
    end = [s.flags for s in want]
    end[-1] |= Flag.END
    assert [s.flags for s in got] == end
    for flag in Flag:
        if flag & occur:
            assert any(s.flags & flag for s in want), flag  # the limits do act
    for field in messages.Sample._fields[1:-1]:
        a = [getattr(s, field) for s in got]
        b = [getattr(s, field) for s in want]
        scale = max(1e-9, max(abs(x) for x in b))
        err = max(abs(x - y) for x, y in zip(a, b, strict=True))
        assert err <= tol * scale, (field, err / scale)


# -- the real host client over a pty ----------------------------------------------------------


class PtyBridge:
    """The C++ firmware behind a pseudo-terminal, served from a thread: bytes in and out, the
    clock (µs of the wall clock), and while an experiment runs `chunk` control steps per turn
    with the shaft on the nominal trajectory."""

    def __init__(self, lib, chunk=25):
        import os
        import threading
        import tty

        self.os, self.app, self.chunk = os, App(lib), chunk
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.t0 = time.monotonic()
        self.steps = 0
        self.shaft = _track  # encoder count at t [s] of the experiment
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.serve, daemon=True)

    def serve(self):
        import select

        os, app = self.os, self.app
        pending = bytearray(app.boot)
        while not self.stop.is_set():
            app.time(int((time.monotonic() - self.t0) * 1e6))
            wl = [self.master] if pending else []
            r, w, _ = select.select([self.master], wl, [], 0.002)
            if r:
                try:
                    pending += app.feed(os.read(self.master, 4096))
                except OSError:
                    pass
            if self.app.lib.fpic_app_running(app.h) == 1:
                for _ in range(self.chunk):
                    running, _ = app.tick(self.shaft(self.steps * 0.004))
                    self.steps += 1
                    if not running:
                        self.steps = 0
                        break
            pending += app.take()
            if pending and (w or not wl):
                try:
                    del pending[: os.write(self.master, bytes(pending[:4096]))]
                except OSError:
                    pass

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(5)
        self.app.close()
        for fd in (self.master, self.slave):
            self.os.close(fd)


def test_host_client_drives_the_cpp_firmware_over_a_pty(lib):
    from hardware.client import RigClient, RigRefused

    with PtyBridge(lib) as bridge, RigClient(bridge.path, timeout=2.0) as rig:
        assert rig.hello.schema_hash == schema_hash(SCHEMA) and rig.schema == SCHEMA
        rig.set("Lambda", 30.0)
        rig.set("lam", 60.0)
        assert rig.commit() == values_hash(SCHEMA, _valid_set(Lambda=30.0, lam=60.0))
        assert rig.get() == dict(
            zip([p.name for p in SCHEMA], _valid_set(Lambda=30.0, lam=60.0), strict=True)
        )
        with pytest.raises(RigRefused) as exc:
            rig.set("H", 2400)
        assert exc.value.param == "H"
        assert exc.value.reason == "H must be in [1, 2000] steps, got 2400"
        assert (rig.save(), rig.save(), rig.load()) == (0, 1, 1)
        rig.start("trajectory", 0.4, decimation=10)  # 100 steps
        samples = list(rig.telemetry())
        assert [s.step for s in samples] == list(range(0, 100, 10)) + [99]
        assert samples[-1].flags & messages.FAULTS == 0 and samples[-1].flags & Flag.END
        assert max(abs(s.e) for s in samples) < 2 * RESOLUTION
        bridge.shaft = lambda t: 0  # held at 0: 45° off the first set-point, no fault
        rig.start("setpoints", 100.0, decimation=50)
        first = next(rig.telemetry())
        rig.estop()
        end = [s for s in rig.telemetry()][-1]
        assert end.flags & Flag.ESTOP and end.step >= first.step


# -- issue 23, items 1-4: generations that wrap, stored sets that pass the wire's checks, -----
# -- slot choice by usability, kernels whose derived sums are finite ---------------------------


def _slot(gen, values=None, kernel=None, shash=None, corrupt=False):
    """One slot image (``corrupt``: a value byte flipped, the CRC then fails)."""
    from hardware.params_table import RigKernel

    image = bytearray(pack_slot(gen, schema_hash(SCHEMA) if shash is None else shash,
                                DEFAULTS if values is None else values,
                                kernel if kernel is not None else RigKernel()))
    if corrupt:
        image[30] ^= 0x01
    return bytes(image)


def _storage_images():
    """(name, flash image, storage state at boot, the applied set) of issue 23's faults, and
    neighbours: the other values a hidden test may use."""
    from hardware.params_table import RigKernel

    S, blank = messages.StorageState, b"\xff" * slot_size(N)
    good, older = _valid_set(Lambda=30.0), _valid_set(Lambda=29.0)
    taps = RigKernel.make("taps", [(1.0,), (-1.0,), (0.5,)])
    soe_big = RigKernel.make("soe", [(0.9, 1e308), (0.5, 1e308)])
    soe_k = RigKernel.make("soe", [(0.5, 1.0)] * 100)  # K > 64: would overflow the board's table
    bad_h = list(good)
    bad_h[index_of(SCHEMA, "H")] = 5000.0
    return [
        ("gen 0xFFFFFFFF", _slot(0xFFFFFFFF, good) + blank, S.OK, good),
        ("gens wrap", _slot(0xFFFFFFFE, older) + _slot(0xFFFFFFFF, good), S.OK, good),
        ("wrapped", _slot(0, good) + _slot(0xFFFFFFFF, older), S.OK, good),
        ("bad taps", _slot(3, good, taps) + blank, S.CORRUPT, DEFAULTS),
        ("soe overflow", _slot(3, good, soe_big) + blank, S.CORRUPT, DEFAULTS),
        ("soe K > 64", _slot(3, good, soe_k) + blank, S.CORRUPT, DEFAULTS),
        ("bad taps newer", _slot(4, older) + _slot(5, good, taps), S.PREVIOUS, older),
        ("other schema newer", _slot(5, good) + _slot(6, shash=b"\x01" * 8), S.PREVIOUS, good),
        ("out of range newer", _slot(6, tuple(bad_h)) + _slot(5, good), S.PREVIOUS, good),
        ("crc newest", _slot(5, good) + _slot(6, older, corrupt=True), S.PREVIOUS, good),
        ("crc older", _slot(5, older, corrupt=True) + _slot(6, good), S.OK, good),
        ("other schema only", _slot(2, shash=b"\x01" * 8) + blank, S.OTHER_SCHEMA, DEFAULTS),
    ]


@pytest.mark.parametrize("case", _storage_images(), ids=lambda c: c[0])
def test_storage_faults_boot_load_save_as_the_emulator(lib, tmp_path, case):
    """Issue 23 items 1-3: the same boot HELLO (storage state), LOAD, GET and SAVE replies and
    the same flash in the emulator and app.hpp; the SAVE never overwrites the last good set,
    its generation is the next mod 2^32 (the emulator died on 0xFFFFFFFF + 1) and a reboot
    takes it."""
    name, image, state, applied = case
    path = tmp_path / "e.bin"
    path.write_bytes(image)
    emu = _emulator(path)
    try:
        emu.open()
        want_boot = bytes(emu._out)
        emu._out.clear()
        with App(lib, image) as app:
            assert app.boot == want_boot, name
            assert emu.storage_state == state and app.applied() == applied == emu.table.applied
            replies = []
            for seq, t in enumerate((T.HELLO, T.LOAD, T.GET, T.SAVE, T.HELLO), 1):
                wire = request_bytes(seq, t)
                want, got = _emu_feed(emu, wire), app.feed(wire)
                assert got == want, (name, t, read_frames(got), read_frames(want))
                replies.append(read_frames(got)[0])
            flash = app.flash()
    finally:
        emu.close()
    assert flash == path.read_bytes(), name
    hello = messages.Hello.unpack(replies[0].payload)
    assert hello.storage == state
    assert messages.Hello.unpack(replies[-1].payload).storage == messages.StorageState.OK
    gen = messages.STORED.unpack(replies[3].payload[1:])[0]
    kept = SlotStorage(path, N).choose(schema_hash(SCHEMA), SCHEMA)
    assert kept.stored.generation == gen and kept.stored.values == applied
    if applied != DEFAULTS:  # the last good set is still in the other slot
        other = unpack_slot(flash[(1 - kept.slot) * slot_size(N):(2 - kept.slot) * slot_size(N)])
        assert other is not None and other.values == applied
    with App(lib, flash) as app:  # a reboot takes the new save
        assert app.applied() == applied
        assert messages.Hello.unpack(frames.decode(app.boot[:-1]).payload).storage == 0


def test_load_refuses_a_stored_set_that_fails_the_wires_checks(lib, tmp_path):
    """Issue 23 item 2: LOAD names the check the stored set fails, in both."""
    from hardware.params_table import RigKernel

    image = _slot(3, None, RigKernel.make("taps", [(1.0,), (-1.0,), (0.5,)]))
    image += b"\xff" * slot_size(N)
    with App(lib, image) as app:
        (r,) = app.request(1, T.LOAD)
    err = messages.ErrorReply.unpack(r.payload)
    assert err.code == ErrorCode.STORAGE
    assert err.message == ("the stored set fails the rig's checks: kernel tap[1] must be finite "
                           "and ≥ 0, got -1")


@pytest.mark.parametrize("values", [
    [(0.9, 1e308), (0.5, 1e308)],  # Σ w G overflows
    [(1.0, 1.7e308)],  # one w·G overflows (G = H = 350)
    [(0.99, -1e308), (0.5, 1e308)],  # a negative term's overflow, not caught by Z ≤ 0
], ids=["overflow", "one", "mixed"])
def test_commit_refuses_soe_weights_whose_normaliser_is_not_finite(lib, tmp_path, values):
    """Issue 23 item 4: each weight finite, the normaliser not (the run ended at step 0
    NONFINITE): COMMIT refuses it, CROSS_CHECK, in both."""
    emu = _emulator(tmp_path / "e.bin")
    script = [(1, T.HELLO, b""), (2, T.KERNEL, _kernel(1, len(values), 0, values)),
              (3, T.COMMIT, commit_msg(1, 1)), (4, T.KERNEL, _kernel(2, 2, 0, [3e38, 3e38])),
              (5, T.COMMIT, commit_msg(2, 1)), (6, T.HASH, b"")]
    try:
        with App(lib) as app:
            for step in script:
                wire = request_bytes(*step)
                want, got = _emu_feed(emu, wire), app.feed(wire)
                assert got == want, (step, read_frames(got), read_frames(want))
                if step[1] == T.COMMIT:
                    err = messages.ErrorReply.unpack(read_frames(got)[0].payload)
                    assert err.code == ErrorCode.CROSS_CHECK and "kernel" in err.message
            assert app.applied() == DEFAULTS
    finally:
        emu.close()


# -- issue 23, item 6: the ESTOP latch ------------------------------------------------------------


def test_estop_latches_until_reset_byte_for_byte(lib, tmp_path, monkeypatch):
    """An ESTOP while no run is active (a `fpic rig run` still starting up) was forgotten and
    the run then started the motor. Now every ESTOP latches: START is refused (ESTOPPED) until
    RESET, HELLO shows the latch; the emulator and app.hpp alike (the emulator with its firmware
    controller: no JAX compile)."""
    from hardware.firmware import bindings

    monkeypatch.setenv(bindings.CACHE_ENV, str(tmp_path / "cache"))
    emu = RigEmulator(str(tmp_path / "e.bin"), controller="firmware")
    start = struct.pack("<BfH", 1, 1.0, 50)
    script = [
        (1, T.HELLO, b""),  # latch clear
        (2, T.ESTOP, b""),  # no run: latched all the same
        (3, T.HELLO, b""),  # shows the latch
        (4, T.START, start),  # ESTOPPED
        (4, T.START, start),  # a retry: the same refusal
        (5, T.RESET, b"\x00"),  # BAD_PAYLOAD: nothing cleared
        (6, T.START, start),  # still ESTOPPED
        (7, T.RESET, b""),  # cleared (it was set)
        (8, T.RESET, b""),  # (it was not)
        (9, T.HELLO, b""),
        (10, T.START, start),  # runs
        (11, T.ESTOP, b"\x00"),  # stops it (bad payload and all) and latches
        (12, T.START, start),  # ESTOPPED
        (13, T.HELLO, b""),
        (14, T.RESET, b""),
        (15, T.HELLO, b""),
    ]
    try:
        replies = _same_replies(lib, emu, script)
    finally:
        emu.close()
    latch = {k: messages.Hello.unpack(replies[k].payload).estop for k in (1, 3, 9, 13, 15)}
    assert latch == {1: 0, 3: 1, 9: 0, 13: 1, 15: 0}
    for k in (4, 6, 12):
        err = messages.ErrorReply.unpack(replies[k].payload)
        assert err.code == ErrorCode.ESTOPPED and "fpic rig reset" in err.message, k
    assert messages.ErrorReply.unpack(replies[5].payload).code == ErrorCode.BAD_PAYLOAD
    assert [replies[k].payload for k in (7, 8, 14)] == [b"\x0e\x01", b"\x0e\x00", b"\x0e\x01"]
    assert replies[10].type == T.ACK and emu.ended == [Flag.ESTOP | Flag.END]
