"""hilsplc.ports.open_serial and open_error: the one way the serial plugins open a port, and say why not."""
from __future__ import annotations

import errno
import os
import pty

import pytest

from hilsplc.errors import DeviceError
from hilsplc.ports import open_error, open_serial


@pytest.mark.parametrize("code, text, says", [
    (errno.EBUSY, "busy", "is busy (opened by another program)"),
    (None, "Could not exclusively lock port /dev/x", "is busy"),
    (errno.ENOENT, "no", "does not exist (unplugged? see ls /dev/serial/by-id/)"),
    (errno.EACCES, "denied", "no permission to open port /dev/x (is the user in the dialout group?)"),
    (None, "odd", "cannot open port /dev/x: odd"),
])
def test_open_error_says_why_for_a_lab_engineer(code, text, says):
    exc = OSError(code, text) if code is not None else OSError(text)
    assert says in open_error("/dev/x", exc)


def test_open_serial_opens_exclusively_and_names_the_device_when_it_cannot(tmp_path):
    master, slave = pty.openpty()
    try:
        ser = open_serial(os.ttyname(slave), "scale", baudrate=9600, timeout=0)
        try:
            assert ser.is_open and ser.exclusive
            with pytest.raises(DeviceError, match=r"device 'second': port .* is busy"):
                open_serial(os.ttyname(slave), "second", baudrate=9600)
        finally:
            ser.close()
    finally:
        os.close(master)
        os.close(slave)
    with pytest.raises(DeviceError, match="does not exist"):
        open_serial(str(tmp_path / "ttyNONE"), "scale")
    with pytest.raises(DeviceError, match="cannot open port nosuchscheme://x"):
        open_serial("nosuchscheme://x", "scale")
    assert open_serial("loop://", "loop", timeout=0).is_open  # a URL handler without exclusive=
