"""The drive side of a USB-CAN adapter that speaks SLCAN (the Lawicel ASCII protocol) on a pty.

Cheap USB-CAN adapters (CANable, USBtin, CANUSB) show up as a serial port and speak SLCAN:
``O`` opens the channel, ``C`` closes it, ``S0``..``S8`` set the bit rate, ``V``/``v``/``N`` ask
for versions and serial number, ``F`` for status flags; ``tIIILDD..`` / ``TIIIIIIIILDD..`` (and
``r``/``R``) carry standard / extended (remote) frames in both directions; every command is
ended by ``\\r``, answered by ``\\r`` (``z\\r`` / ``Z\\r`` after a transmit) or ``\\a`` (error).

``SlcanPtyAdapter`` is such an adapter on a pseudo-terminal: the host opens its path with
python-can's ``slcan`` interface (``can.Bus(interface="slcan", channel=path)``) from any
process; frames are bridged to and from a python-can bus in this process (``virtual``, where the
emulated drives are).  No kernel support (vcan) needed.

Fault hook: ``garble = True`` replaces every frame to the host with line noise (a frame whose
identifier is not hex), as a broken serial line would.
"""

from __future__ import annotations

import os
import select
import threading
import tty

import can

SLCAN_BITRATES = {0: 10_000, 1: 20_000, 2: 50_000, 3: 100_000, 4: 125_000, 5: 250_000, 6: 500_000}
SLCAN_BITRATES.update({7: 800_000, 8: 1_000_000})


def encode(msg: can.Message) -> bytes:
    """One frame in SLCAN: ``t``/``T``/``r``/``R``, identifier, length, data in hex, ``\\r``."""
    if msg.is_extended_id:
        head = f"{'R' if msg.is_remote_frame else 'T'}{msg.arbitration_id:08X}{msg.dlc:d}"
    else:
        head = f"{'r' if msg.is_remote_frame else 't'}{msg.arbitration_id:03X}{msg.dlc:d}"
    data = "" if msg.is_remote_frame else bytes(msg.data).hex().upper()
    return (head + data + "\r").encode()


def decode(line: str) -> can.Message:
    """A transmit command (``t``, ``T``, ``r``, ``R``) -> the frame; ValueError if malformed."""
    kind = line[0]
    ext = kind in "TR"
    n = 8 if ext else 3
    can_id = int(line[1 : 1 + n], 16)
    dlc = int(line[1 + n])
    if not 0 <= dlc <= 8:
        raise ValueError(f"bad length in {line!r}")
    remote = kind in "rR"
    hexdata = line[2 + n : 2 + n + 2 * dlc]
    if not remote and len(hexdata) != 2 * dlc:
        raise ValueError(f"short data in {line!r}")
    return can.Message(
        arbitration_id=can_id,
        is_extended_id=ext,
        is_remote_frame=remote,
        dlc=dlc,
        data=b"" if remote else bytes.fromhex(hexdata),
    )


class SlcanPtyAdapter:
    """An SLCAN adapter on a pty, bridged to the python-can ``interface``/``channel`` here."""

    def __init__(self, channel: str, interface: str = "virtual") -> None:
        self.channel, self.interface = channel, interface
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line discipline
        self.path = os.ttyname(self._slave)  # the host opens this one
        self.bus: can.BusABC | None = None
        self.is_open = False
        self.bitrate: int | None = None
        self.garble = False
        self.to_host = self.from_host = self.rejected = 0
        self._stop = threading.Event()
        self._lock = threading.Lock()  # writes to the master
        self._threads: list[threading.Thread] = []

    def start(self) -> SlcanPtyAdapter:
        self.bus = can.Bus(interface=self.interface, channel=self.channel)
        for target, name in ((self._from_host, "slcan-rx"), (self._to_host, "slcan-tx")):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        return self

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2)
        if self.bus is not None:
            self.bus.shutdown()
            self.bus = None
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> SlcanPtyAdapter:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _write(self, data: bytes) -> None:
        with self._lock:
            os.write(self.master, data)

    def _command(self, line: str) -> bytes:
        c = line[:1]
        if c in "tTrR" and c:
            if not self.is_open:
                return b"\a"
            try:
                msg = decode(line)
            except (ValueError, IndexError):
                self.rejected += 1
                return b"\a"
            self.from_host += 1
            if self.bus is not None:
                self.bus.send(msg)
            return b"z\r" if c in "tr" else b"Z\r"
        if c in ("O", "L"):
            self.is_open = True
            return b"\r"
        if c == "C":
            self.is_open = False
            return b"\r"
        if c == "S" and line[1:2].isdigit() and int(line[1:2]) in SLCAN_BITRATES:
            self.bitrate = SLCAN_BITRATES[int(line[1:2])]
            return b"\r"
        if c in ("s", "M", "m", "X", "Z", "W", "Q"):
            return b"\r"
        if c == "V":
            return b"V1013\r"
        if c == "v":
            return b"vSCARA\r"
        if c == "N":
            return b"NSC01\r"
        if c == "F":
            return b"F00\r"
        return b"\a"

    def _from_host(self) -> None:
        buf = b""
        while not self._stop.is_set():
            ready, _, _ = select.select([self.master], [], [], 0.05)
            if not ready:
                continue
            try:
                data = os.read(self.master, 4096)
            except OSError:
                continue
            buf += data
            while b"\r" in buf:
                raw, buf = buf.split(b"\r", 1)
                line = raw.decode("ascii", "replace").strip("\n")
                if line:
                    self._write(self._command(line))

    def _to_host(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(0.05) if self.bus is not None else None
            if msg is None or msg.is_error_frame or not self.is_open:
                continue
            frame = encode(msg)
            if self.garble:
                frame = b"tXYZ" + frame[4:]  # an identifier that is not hex: noise on the line
            self.to_host += 1
            try:
                self._write(frame)
            except OSError:
                pass
