"""A pty master this process holds, as a pyserial port (``ptymaster://FD``): the drive's end of
the emulated RS-485 line (``hal.modbus.emulator._PtyLine``).

pymodbus's serial server opens its port with ``serial.serial_for_url``; pyserial finds a URL
scheme's handler as the module ``protocol_<scheme>`` of a package in
``serial.protocol_handler_packages`` (its documented extension point), which
``register_pty_master`` adds this package to.  A master has no path of its own to open (opening
``/dev/ptmx`` makes a new pair), so the port duplicates the descriptor instead.  The line's
settings (baud rate, parity, stop bits) belong to the host's end, the slave tty; a master has
none, so they are kept, not applied.
"""

from __future__ import annotations

import os

import serial
from serial.serialposix import Serial as PosixSerial

PTY_MASTER_SCHEME = "ptymaster"
PACKAGE = __name__.rpartition(".")[0]


def register_pty_master() -> None:
    """Make ``ptymaster://FD`` a URL ``serial.serial_for_url`` opens."""
    if PACKAGE not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(PACKAGE)


class Serial(PosixSerial):
    """The pty master ``ptymaster://FD`` (a descriptor of this process), non-blocking."""

    def open(self) -> None:
        scheme, _, fd = self.portstr.partition("://")
        if scheme.lower() != PTY_MASTER_SCHEME or not fd.isdigit():
            raise serial.SerialException(f"not a {PTY_MASTER_SCHEME}://FD URL: {self.portstr!r}")
        self.fd = os.dup(int(fd))
        os.set_blocking(self.fd, False)
        self.pipe_abort_read_r, self.pipe_abort_read_w = os.pipe()
        self.pipe_abort_write_r, self.pipe_abort_write_w = os.pipe()
        os.set_blocking(self.pipe_abort_read_r, False)
        os.set_blocking(self.pipe_abort_write_r, False)
        self.is_open = True

    def _reconfigure_port(self, force_update: bool = False) -> None:
        """The line's settings are the host's, on its tty (see the module's docstring)."""
