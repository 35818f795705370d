"""Link URLs as pymavlink, MAVProxy and MAVSDK users write them (protocol.links.canonical_url), opened on real
sockets; the "did you mean" of unknown names; the compile-progress lines of a first start."""

from __future__ import annotations

import io
import socket

import pytest

from protocol.compile_progress import CompileProgress
from protocol.exitcodes import did_you_mean, nearest_names
from protocol.links import LinkError, canonical_url, open_link


@pytest.mark.parametrize(
    ("url", "canon"),
    [
        ("udp:127.0.0.1:14540", "udpin:127.0.0.1:14540"),  # pymavlink / MAVProxy: udp listens
        ("udpin://0.0.0.0:14540", "udpin:0.0.0.0:14540"),  # MAVSDK
        ("udp://:14540", "udpin:0.0.0.0:14540"),  # MAVSDK's classic listen-on-all
        ("udpin::14540", "udpin:0.0.0.0:14540"),
        ("127.0.0.1:14550", "udpin:127.0.0.1:14550"),  # pymavlink's bare HOST:PORT
        (":14550", "udpin:0.0.0.0:14550"),
        ("udpout://10.0.0.2:14550", "udpout:10.0.0.2:14550"),
        ("udpout:10.0.0.2:14550?bind=0.0.0.0:18570", "udpout:10.0.0.2:14550?bind=0.0.0.0:18570"),
        ("tcp://127.0.0.1:5760", "tcp:127.0.0.1:5760"),
        ("tcpout:127.0.0.1:5760", "tcp:127.0.0.1:5760"),
        ("tcpin://0.0.0.0:5760", "tcpin:0.0.0.0:5760"),
        ("zenoh:am/1/mavlink?connect=tcp/10.0.0.2:7447", "zenoh:am/1/mavlink?connect=tcp/10.0.0.2:7447"),
    ],
)
def test_spellings(url, canon):
    assert canonical_url(url) == canon


@pytest.mark.parametrize(
    ("url", "says"),
    [
        ("serial:/dev/ttyUSB0:57600", "serial links are not supported"),
        ("/dev/ttyACM0", "accepted:"),
        ("udpbcast:192.168.1.255:14550", "udpbcast links are not supported"),
        ("http://127.0.0.1:80", "unknown scheme"),
        ("udp:", "expected udpin:HOST:PORT"),
        ("udpout::14550", "needs the host"),
        ("tcp://:5760", "needs the host"),
        ("udpin:127.0.0.1:port", "is not a number"),
    ],
)
def test_refused_with_what_is_accepted(url, says):
    with pytest.raises(LinkError, match="bad link URL") as e:
        open_link(url)
    assert says in str(e.value)


def test_mavsdk_and_mavproxy_spellings_open_real_sockets():
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    try:
        lk = open_link(f"tcp://127.0.0.1:{port}", connect_timeout_s=2.0)
        conn, _ = srv.accept()
        lk.send(b"\xfd\x00")
        assert conn.recv(2) == b"\xfd\x00"
        conn.close()
        lk.close()
    finally:
        srv.close()
    rx = open_link("udp://:0")  # listens on every interface, an ephemeral port
    try:
        with socket.socket(fileno=socket.dup(rx.fileno())) as s:
            rport = s.getsockname()[1]
        tx = open_link(f"udpout://127.0.0.1:{rport}")
        tx.send(b"ping")
        assert rx.recv(2.0) == b"ping"
        tx.close()
    finally:
        rx.close()


def test_did_you_mean():
    known = ["NTSM_X_LAM", "NTSM_Z_LAM", "DOB_EN", "MAV_TYPE"]
    assert nearest_names("ntsm_x_lamm", known)[0] == "NTSM_X_LAM"
    assert did_you_mean("DOB_ENN", known) == " (did you mean DOB_EN?)"
    assert did_you_mean("ZZZZZZ", known) == ""


def test_compile_progress_lines():
    numba = pytest.importorskip("numba")

    @numba.njit(cache=False)
    def _progress_probe(x):  # a new function: compiled here, never loaded from a cache
        return x * 2.0 + 1.0

    _progress_probe.py_func.__module__ = "protocol._probe"  # counted as one of this project's kernels
    out = io.StringIO()
    with CompileProgress("probe", stream=out, total=1):
        assert _progress_probe(1.0) == 3.0
    lines = out.getvalue().splitlines()
    assert lines[0] == "[probe] compiling kernels (first start only; cached in __pycache__ afterwards) ..."
    assert lines[1].startswith("[probe] compiling kernels 1/1 ... (_probe.")
    assert lines[-1].startswith("[probe] compiled 1 kernels in ")
    out2 = io.StringIO()
    with CompileProgress("probe", stream=out2):
        _progress_probe(2.0)  # compiled already: nothing to say
    assert out2.getvalue() == ""
