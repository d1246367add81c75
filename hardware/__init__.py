"""The motor rig over a serial line: protocol, parameter table, emulator, host client, CLI.

``hardware/PROTOCOL.md`` specifies the link. Modules: :mod:`.crc`, :mod:`.cobs`,
:mod:`.frames` (framing), :mod:`.messages` (payloads), :mod:`.params_table` (the rig's
parameter schema), :mod:`.storage` (two-slot EEPROM), :mod:`.rig_model` (the core's motor loop
stepped in chunks), :mod:`.emulator` (the board on a pty), :mod:`.client` (pyserial host),
:mod:`.gains` (gains JSON → rig table), :mod:`.telemetry` (experiments, telemetry CSV, metrics,
plots), :mod:`.cli` (``fpic rig``), :mod:`.demo` (``fpic demo``).
"""
