"""protocol.framing, the one framing rule, against pymavlink (the reference codec): the length and header of
MAVLink 1, MAVLink 2 and signed MAVLink 2 frames, in Python and compiled (protocol.wirekernel)."""

from __future__ import annotations

import numpy as np

from protocol import framing, wirekernel
from protocol.mav import dialect


def _frames() -> list[tuple[bytes, int, int, int, int]]:
    """pymavlink's frames: (bytes, msgid, sysid, compid, seq)."""
    out = []
    mav = dialect.MAVLink(None, srcSystem=7, srcComponent=8)
    signer = dialect.MAVLink(None, srcSystem=9, srcComponent=10)
    signer.signing.secret_key = bytes(range(32))
    signer.signing.sign_outgoing = True
    signer.signing.link_id = 1
    hb = dialect.MAVLink_heartbeat_message(2, 12, 0, 0x030000, 3, 3)
    ct = dialect.MAVLink_controller_status_message(123, [1, 2, 3], [0] * 3, [0] * 3, [0] * 6, [0] * 3, [0] * 3,
                                                   [5, 0, 0, 0], 1, 2)  # fmt: skip
    for seq, (msg, m, v1) in enumerate([(hb, mav, True), (hb, mav, False), (ct, mav, False), (ct, signer, False)]):
        m.seq = seq + 40
        out.append((msg.pack(m, force_mavlink1=v1), msg.get_msgId(), m.srcSystem, m.srcComponent, seq + 40))
    return out


def test_length_and_header_are_pymavlinks_in_python_and_compiled():
    kinds = set()
    for data, msgid, sysid, compid, seq in _frames():
        buf = b"\x00\x00" + data + b"\x55"  # not at the start of the buffer, something after it
        assert framing.frame_length(buf, 2) == len(data)
        assert framing.header_at(buf, 2) == (msgid, sysid, compid, seq)
        arr = np.frombuffer(buf, np.uint8)
        assert wirekernel.frame_length(arr, 2) == len(data)
        kinds.add((data[0], bool(data[0] == framing.MAGIC_V2 and data[2] & framing.IFLAG_SIGNED)))
    assert kinds == {(framing.MAGIC_V1, False), (framing.MAGIC_V2, False), (framing.MAGIC_V2, True)}


def test_the_ground_cli_path_imports_no_numba():
    import subprocess
    import sys

    code = "import sys, protocol.framing; print('numba' in sys.modules)"
    got = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert got == "False"
