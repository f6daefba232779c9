"""Reading the header of a terramem partial bank (``.tmpart``).

A partial file is laid out as::

    bytes 0..8    magic  b"TMPART\\x00\\x00"
    bytes 8..12   u32 LE format version (1)
    bytes 12..16  u32 LE header length H
    next H bytes  UTF-8 JSON header
    rest          binary rows (not read here)

Only the header is read, for the build's summary. Missing or oddly typed keys
read as 0 / empty; unknown keys are ignored. Only a file that is not a partial
at all (bad magic, truncated, header not JSON) is an error.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass, field
from typing import Any, List, Mapping

MAGIC = b"TMPART\x00\x00"
"""The eight bytes every partial file starts with."""

_PREAMBLE = struct.Struct("<8sII")
_MAX_HEADER_BYTES = 64 * 1024 * 1024


class PartialFormatError(ValueError):
    """The bytes are not a terramem partial file (or are cut short)."""


def _as_int(value: Any) -> int:
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, int):
        return value
    if isinstance(value, float) and math.isfinite(value):
        return int(value)
    return 0


def _as_float(value: Any) -> float:
    if isinstance(value, bool):
        return float(value)
    if isinstance(value, (int, float)) and math.isfinite(float(value)):
        return float(value)
    return 0.0


@dataclass(frozen=True)
class DriveInfo:
    """One drive's entry in a partial header's ``drives`` list."""

    log: str = ""
    seconds: float = 0.0
    frames: int = 0
    chips_labelled: int = 0

    @classmethod
    def from_json(cls, value: Any) -> "DriveInfo":
        """Read one ``drives`` entry; anything that is not an object reads as empty."""
        if not isinstance(value, Mapping):
            return cls()
        log = value.get("log", "")
        return cls(
            log=log if isinstance(log, str) else str(log),
            seconds=_as_float(value.get("seconds")),
            frames=_as_int(value.get("frames")),
            chips_labelled=_as_int(value.get("chips_labelled")),
        )


@dataclass(frozen=True)
class PartialHeader:
    """The parts of a partial's JSON header that the fleet summary uses."""

    format_version: int = 0
    """The version in the binary preamble (the JSON's own copy is not checked)."""
    chips_seen: int = 0
    """Labelled chips seen across all the partial's drives."""
    rows: int = 0
    """Chips kept in the partial's sample."""
    drives: List[DriveInfo] = field(default_factory=list)

    @property
    def seconds(self) -> float:
        """Seconds of log over all drives in the partial."""
        return sum(d.seconds for d in self.drives)

    @classmethod
    def from_json(cls, format_version: int, value: Any) -> "PartialHeader":
        """Build from a decoded JSON header; a non-object reads as empty."""
        if not isinstance(value, Mapping):
            return cls(format_version=format_version)
        drives = value.get("drives")
        return cls(
            format_version=format_version,
            chips_seen=_as_int(value.get("chips_seen")),
            rows=_as_int(value.get("rows")),
            drives=[DriveInfo.from_json(d) for d in drives] if isinstance(drives, list) else [],
        )


def parse_header(data: bytes) -> PartialHeader:
    """Parse the header at the start of ``data`` (the whole file or its first bytes).

    Raises :class:`PartialFormatError` if ``data`` is not a partial.
    """
    if len(data) < _PREAMBLE.size:
        raise PartialFormatError(f"{len(data)} bytes is too short for a partial header")
    magic, version, header_len = _PREAMBLE.unpack_from(data, 0)
    if magic != MAGIC:
        raise PartialFormatError(f"bad magic {magic!r} (expected {MAGIC!r})")
    if header_len > _MAX_HEADER_BYTES:
        raise PartialFormatError(f"header length {header_len} is implausibly large")
    end = _PREAMBLE.size + header_len
    if len(data) < end:
        raise PartialFormatError(
            f"header says {header_len} bytes but only {len(data) - _PREAMBLE.size} follow"
        )
    raw = bytes(data[_PREAMBLE.size:end])
    try:
        value = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise PartialFormatError(f"header is not UTF-8 JSON: {err}") from err
    return PartialHeader.from_json(version, value)


def read_header(path: str) -> PartialHeader:
    """Read and parse the header of the partial file at ``path``."""
    with open(path, "rb") as f:
        preamble = f.read(_PREAMBLE.size)
        if len(preamble) == _PREAMBLE.size and preamble[:8] == MAGIC:
            _, _, header_len = _PREAMBLE.unpack(preamble)
            if header_len <= _MAX_HEADER_BYTES:
                return parse_header(preamble + f.read(header_len))
        return parse_header(preamble)


def encode(header: Mapping[str, Any], rows: bytes = b"", version: int = 1) -> bytes:
    """Build partial bytes from a JSON header and row bytes (for tests and tools)."""
    body = json.dumps(header, sort_keys=True).encode("utf-8")
    return _PREAMBLE.pack(MAGIC, version, len(body)) + body + rows
