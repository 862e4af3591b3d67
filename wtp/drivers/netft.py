"""ATI Net F/T: RDT over UDP, with the HTTP XML configuration read at connect.

RDT (all big-endian): requests of 8 bytes (u16 0x1234, u16 command, u32
sample count; 0 = endless) and records of 36 bytes (u32 rdt_sequence, u32
ft_sequence, u32 status, i32 Fx Fy Fz Tx Ty Tz in counts). The box streams
to the address the start request came from; a new start takes the stream
over. RDT has no checksum: the driver checks the length (exactly one
36-byte record per datagram, as in real-time mode) and the sequence.

At connect, :func:`read_netft_config` reads ``/netftapi2.xml`` (``cfgcpf``,
``cfgcpt``: counts per force/torque unit; ``scfgfu``, ``scfgtu``: the units;
``prodname``) and ``/netftcalapi.xml`` (``calsn``) and the driver converts
counts to N and N·m. Other units (lbf, lbf-in, kgf, N-mm, ...) are
converted; an unknown unit is refused.
"""

from __future__ import annotations

import math
import struct
import urllib.error
import urllib.request
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from wtp.drivers.base import DatagramDriver, SequenceTracker
from wtp.errors import DriverError, ProtocolError

__all__ = [
    "RDT_PORT",
    "RDT_HEADER",
    "CMD_STOP",
    "CMD_START_REALTIME",
    "CMD_START_BUFFERED",
    "CMD_SET_BIAS",
    "RECORD_SIZE",
    "STATUS_ERROR",
    "FORCE_UNITS",
    "TORQUE_UNITS",
    "NetFTConfig",
    "FTSample",
    "read_netft_config",
    "encode_request",
    "decode_request",
    "encode_record",
    "decode_record",
    "NetFTDriver",
]

RDT_PORT = 49152
RDT_HEADER = 0x1234
CMD_STOP = 0x0000
CMD_START_REALTIME = 0x0002
CMD_START_BUFFERED = 0x0003
CMD_SET_BIAS = 0x0042
STATUS_ERROR = 1 << 31

_REQUEST = struct.Struct(">HHI")
_RECORD = struct.Struct(">III6i")
_HEAD = struct.Struct(">III")     # rdt_sequence, ft_sequence, status
REQUEST_SIZE = _REQUEST.size  # 8
RECORD_SIZE = _RECORD.size    # 36

#: Force units → N (keys compared case-insensitively).
FORCE_UNITS = {"n": 1.0, "kn": 1000.0, "lbf": 4.4482216152605, "klbf": 4448.2216152605,
               "kgf": 9.80665, "gf": 0.00980665}
#: Torque units → N·m (keys compared case-insensitively, "·" and " " ignored).
TORQUE_UNITS = {"n-m": 1.0, "nm": 1.0, "n-mm": 1e-3, "nmm": 1e-3, "kn-m": 1e3,
                "lbf-in": 0.1129848290276167, "lbf-ft": 1.3558179483314004,
                "kgf-cm": 0.0980665, "kgf-m": 9.80665}


def _unit_scale(table: dict, unit: str, what: str) -> float:
    key = unit.strip().lower().replace("·", "-").replace(" ", "")
    if key not in table:
        raise DriverError(f"Net F/T reports {what} unit {unit!r}, which wtp does not know "
                          f"(known: {', '.join(sorted(table))}); set the box to N and N-m")
    return table[key]


@dataclass(frozen=True)
class NetFTConfig:
    """What the Net F/T's XML pages say (or what the caller states).

    Attributes:
        counts_per_force: counts per ``force_unit``; counts_per_torque:
            counts per ``torque_unit``.
        force_unit, torque_unit: unit strings as reported (e.g. "N", "N-m").
        prodname: product name; serial: calibration serial (may be "").
    """

    counts_per_force: float
    counts_per_torque: float
    force_unit: str = "N"
    torque_unit: str = "N-m"
    prodname: str = ""
    serial: str = ""

    def __post_init__(self):
        for name in ("counts_per_force", "counts_per_torque"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise DriverError(f"Net F/T configuration: {name} must be > 0, got {value}")
        _unit_scale(FORCE_UNITS, self.force_unit, "force")
        _unit_scale(TORQUE_UNITS, self.torque_unit, "torque")

    @property
    def si_per_count(self) -> np.ndarray:
        """(6,) N per count (forces) and N·m per count (torques)."""
        f = _unit_scale(FORCE_UNITS, self.force_unit, "force") / self.counts_per_force
        t = _unit_scale(TORQUE_UNITS, self.torque_unit, "torque") / self.counts_per_torque
        return np.array([f, f, f, t, t, t])


@dataclass(slots=True)
class FTSample:
    """One RDT record, converted (a value: do not modify; not frozen, as
    a frozen dataclass costs four times as much to build, once per cycle).

    Attributes:
        rdt_seq: RDT sequence number (one per record sent).
        ft_seq: the sensor's internal sample number.
        status: status word (0 OK; bit 31 error: saturation, gauge fault...).
        wrench: 6 floats [Fx Fy Fz N, Tx Ty Tz N·m] in the sensor's raw
            axes (load convention, as measured; bias not removed), a tuple.
        counts: 6 raw counts, a tuple of ints.
        recv_time: ``time.monotonic()`` at reception [s].
    """

    rdt_seq: int
    ft_seq: int
    status: int
    wrench: tuple
    counts: tuple
    recv_time: float = 0.0

    @property
    def ok(self) -> bool:
        """True when the status word has no error bit."""
        return not self.status & STATUS_ERROR


def _fetch_xml(host: str, http_port: int, path: str, timeout: float) -> ET.Element:
    url = f"http://{host}:{http_port}{path}"
    try:
        with urllib.request.urlopen(url, timeout=timeout) as response:  # noqa: S310 - http only
            body = response.read(1 << 20)
    except (urllib.error.URLError, OSError, ValueError) as exc:
        raise DriverError(f"cannot read the Net F/T configuration {url}: {exc} "
                          "(is the sensor on / is the address right?)") from exc
    try:
        return ET.fromstring(body)
    except ET.ParseError as exc:
        raise DriverError(f"{url} is not valid XML: {exc}") from exc


def _text(root: ET.Element, tag: str, url: str, required: bool = True) -> str:
    element = root.find(f".//{tag}") if root.tag != tag else root
    if element is None or element.text is None or not element.text.strip():
        if required:
            raise DriverError(f"{url}: element <{tag}> missing or empty")
        return ""
    return element.text.strip()


def read_netft_config(host: str, http_port: int = 80, timeout: float = 1.0) -> NetFTConfig:
    """Read counts per unit, units, product name and serial over HTTP.

    Raises:
        DriverError: the box does not answer (with a hint), the XML lacks
            a field, or a unit is unknown.
    """
    api = f"http://{host}:{http_port}/netftapi2.xml"
    root = _fetch_xml(host, http_port, "/netftapi2.xml", timeout)
    try:
        cpf = float(_text(root, "cfgcpf", api))
        cpt = float(_text(root, "cfgcpt", api))
    except ValueError as exc:
        raise DriverError(f"{api}: cfgcpf/cfgcpt is not a number ({exc})") from exc
    force_unit = _text(root, "scfgfu", api)
    torque_unit = _text(root, "scfgtu", api)
    prodname = _text(root, "prodname", api, required=False)
    try:
        cal = _fetch_xml(host, http_port, "/netftcalapi.xml", timeout)
        serial = _text(cal, "calsn", f"http://{host}:{http_port}/netftcalapi.xml", required=False)
    except DriverError:
        serial = ""  # older firmware: no calibration page; the serial is optional
    return NetFTConfig(cpf, cpt, force_unit, torque_unit, prodname, serial)


def encode_request(command: int, sample_count: int = 0) -> bytes:
    """An 8-byte RDT request."""
    return _REQUEST.pack(RDT_HEADER, command, sample_count)


def decode_request(data, nbytes: int | None = None) -> tuple[int, int]:
    """(command, sample_count) of an RDT request (sensor side).

    Raises:
        ProtocolError: wrong length or header.
    """
    n = len(data) if nbytes is None else nbytes
    if n != REQUEST_SIZE:
        raise ProtocolError(f"RDT request: length {n}, expected {REQUEST_SIZE}")
    header, command, count = _REQUEST.unpack_from(data, 0)
    if header != RDT_HEADER:
        raise ProtocolError(f"RDT request: header 0x{header:04x}")
    return command, count


def encode_record(rdt_seq: int, ft_seq: int, status: int, counts, out: bytearray | None = None):
    """A 36-byte RDT record (sensor side); counts must fit int32."""
    if out is None:
        return _RECORD.pack(rdt_seq & 0xFFFFFFFF, ft_seq & 0xFFFFFFFF, status & 0xFFFFFFFF, *counts)
    _RECORD.pack_into(out, 0, rdt_seq & 0xFFFFFFFF, ft_seq & 0xFFFFFFFF, status & 0xFFFFFFFF,
                      *counts)
    return out


def decode_record(data, nbytes: int | None = None, si_per_count=None,
                  recv_time: float = 0.0) -> FTSample:
    """Decode one RDT record (PC side).

    Args:
        si_per_count: 6 scale factors (default 1: the wrench is in counts).

    Raises:
        ProtocolError: the datagram is not exactly one record.
    """
    n = len(data) if nbytes is None else nbytes
    if n != RECORD_SIZE:
        raise ProtocolError(f"RDT record: length {n}, expected {RECORD_SIZE}")
    rdt_seq, ft_seq, status, c0, c1, c2, c3, c4, c5 = _RECORD.unpack_from(data, 0)
    if si_per_count is None:
        wrench = (float(c0), float(c1), float(c2), float(c3), float(c4), float(c5))
    else:
        s0, s1, s2, s3, s4, s5 = si_per_count
        wrench = (c0 * s0, c1 * s1, c2 * s2, c3 * s3, c4 * s4, c5 * s5)
    return FTSample(rdt_seq, ft_seq, status, wrench, (c0, c1, c2, c3, c4, c5), recv_time)


class NetFTDriver(DatagramDriver):
    """PC side of a Net F/T box.

    Args:
        host: the box's address (requests go there; records accepted only
            from it).
        port: its RDT port (49152 on real boxes).
        http_port: its HTTP port (80), for the XML configuration.
        local_host, local_port: address the PC binds (port 0: any).
        timeout: HTTP timeout [s].
        config: skip HTTP and use this configuration instead.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = RDT_PORT, http_port: int = 80,
                 local_host: str = "127.0.0.1", local_port: int = 0, timeout: float = 1.0,
                 config: NetFTConfig | None = None):
        if config is None:
            config = read_netft_config(host, http_port, timeout)
        self.config = config
        self._scale = tuple(float(x) for x in config.si_per_count)
        super().__init__(local_host, local_port, host, port, buffer_size=2048)
        self._tracker = SequenceTracker(self.stats)
        self.status_errors = 0
        self.streaming = False

    def _parse(self, view, nbytes, recv_time):
        return decode_record(view, nbytes, self._scale, recv_time)

    # The sensor streams faster than the control loop runs, so each receive
    # drains several records: older ones only need their header (sequence,
    # status) for the counters; only the newest is converted.
    _lazy = True

    def _check(self, view, nbytes) -> bool:
        if nbytes != RECORD_SIZE:
            raise ProtocolError(f"RDT record: length {nbytes}, expected {RECORD_SIZE}")
        rdt_seq, _, status = _HEAD.unpack_from(view, 0)
        if not self._tracker.accept(rdt_seq):
            return False
        if status & STATUS_ERROR:
            self.status_errors += 1
        return True

    def receive(self, deadline: float) -> FTSample | None:
        """The newest valid record before ``deadline`` (monotonic [s]), or None."""
        return super().receive(deadline)

    def start(self, sample_count: int = 0) -> None:
        """Ask the box to stream (0x0002) ``sample_count`` records (0: endless)."""
        self._send(encode_request(CMD_START_REALTIME, sample_count))
        self.streaming = True

    def stop(self) -> None:
        """Ask the box to stop streaming (0x0000)."""
        self._send(encode_request(CMD_STOP, 0))
        self.streaming = False

    def bias(self) -> None:
        """Ask the box to subtract its current reading from what it streams (0x0042)."""
        self._send(encode_request(CMD_SET_BIAS, 0))

    def close(self) -> None:
        """Stop the stream (best effort) and close the socket (idempotent)."""
        if not self.closed and self.streaming:
            try:
                self.stop()
            except DriverError:
                pass
        super().close()
