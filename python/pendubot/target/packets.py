"""The UDP packets between the real-time target and the plant (version 1, and the
version 2 sensor packet with the two angles only): the Python twin of
runtime_c/target/pdb_packet.h (little-endian, fixed size, CRC-32 as zlib.crc32
over every byte before the checksum)."""
from __future__ import annotations

import math
import struct
import zlib

VERSION = 1
SENSOR_MAGIC = 0x53424450      # "PDBS", plant -> target
ACTUATOR_MAGIC = 0x41424450    # "PDBA", target -> plant
HELLO_SEQ = 0xFFFFFFFF         # the target's start-up call for the measurement of sample 0
CMD_TIMEOUT = 1                # sensor flag: the plant zeroed a command it had held too long

_SENSOR = struct.Struct("<IHHII4d")     # 48 bytes, then the crc
_ACTUATOR = struct.Struct("<IHHIId")    # 24 bytes, then the crc
SENSOR_LEN = _SENSOR.size + 4
ACTUATOR_LEN = _ACTUATOR.size + 4
SENSOR_V2 = 2
_SENSOR_V2 = struct.Struct("<IHHII2d")  # 32 bytes, then the crc: q1, q2 only
SENSOR_V2_LEN = _SENSOR_V2.size + 4


def _seal(body: bytes) -> bytes:
    return body + struct.pack("<I", zlib.crc32(body))


def encode_sensor(seq: int, y, flags: int = 0) -> bytes:
    return _seal(_SENSOR.pack(SENSOR_MAGIC, VERSION, SENSOR_LEN, seq, flags, *map(float, y)))


def encode_sensor_v2(seq: int, q, flags: int = 0) -> bytes:
    """Version 2: the two measured angles (q1, q2) only, as the paper's rig has them."""
    return _seal(_SENSOR_V2.pack(SENSOR_MAGIC, SENSOR_V2, SENSOR_V2_LEN, seq, flags, *map(float, q)))


def encode_actuator(seq: int, u: float, flags: int = 0) -> bytes:
    return _seal(_ACTUATOR.pack(ACTUATOR_MAGIC, VERSION, ACTUATOR_LEN, seq, flags, float(u)))


def _check(data: bytes, magic: int, length: int, fmt: struct.Struct, version: int = VERSION):
    if len(data) != length:
        return None
    fields = fmt.unpack_from(data)
    (crc,) = struct.unpack_from("<I", data, length - 4)
    if fields[0] != magic or fields[1] != version or fields[2] != length:
        return None
    if crc != zlib.crc32(data[: length - 4]):
        return None
    return fields


def decode_actuator(data: bytes):
    """(seq, flags, u), or None for a malformed packet."""
    f = _check(data, ACTUATOR_MAGIC, ACTUATOR_LEN, _ACTUATOR)
    if f is None or not math.isfinite(f[5]):
        return None
    return f[3], f[4], f[5]


def decode_sensor(data: bytes):
    """(seq, flags, y), or None for a malformed packet; version 2 gives
    y = [q1, nan, q2, nan] (angles only)."""
    if len(data) == SENSOR_V2_LEN:
        f = _check(data, SENSOR_MAGIC, SENSOR_V2_LEN, _SENSOR_V2, SENSOR_V2)
        if f is None or not all(math.isfinite(v) for v in f[5:7]):
            return None
        return f[3], f[4], [f[5], math.nan, f[6], math.nan]
    f = _check(data, SENSOR_MAGIC, SENSOR_LEN, _SENSOR)
    if f is None or not all(math.isfinite(v) for v in f[5:9]):
        return None
    return f[3], f[4], list(f[5:9])
