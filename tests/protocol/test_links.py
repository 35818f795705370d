"""protocol.links over real loopback sockets and a loopback-only zenoh pair."""

from __future__ import annotations

import json
import select
import socket
import threading
import time

import pytest

from protocol import codec
from protocol.links import (
    LinkClosed,
    LinkError,
    TcpServerLink,
    open_link,
    parse_url,
    zenoh_config,
)
from protocol.simlink import SimActuatorFrame, SimSensorFrame


def _free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _frames() -> bytes:
    ss = codec.SeqState(1, 51)
    f = SimSensorFrame(1000, accel_frd_m_s2=(0.0, 0.0, -9.81), pos_ned_m=(1.0, 2.0, -3.0)).rounded()
    return codec.encode_sensor_frame(f, ss) + codec.pack_heartbeat(ss, 2, 12, 0, 0, 3, 3)


def _read_exactly(link, n: int, timeout_s: float = 3.0) -> bytes:
    data = b""
    deadline = time.monotonic() + timeout_s
    while len(data) < n and time.monotonic() < deadline:
        data += link.recv(0.2)
    return data


@pytest.fixture
def tcp_pair():
    port = _free_port()
    events = []
    server = open_link(f"tcpin:127.0.0.1:{port}", on_peer=lambda ev, addr: events.append(ev))
    client = open_link(f"tcp:127.0.0.1:{port}", connect_timeout_s=2.0)
    assert server.wait_for_peer(2.0)
    yield server, client, events, port
    client.close()
    server.close()


def test_tcp_round_trip(tcp_pair):
    server, client, events, _ = tcp_pair
    assert server.peer_connected and client.peer_connected and events == ["connected"]
    for link in (server._peer, client._sock):
        assert link.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY)
    data = _frames()
    client.send(data)
    got = _read_exactly(server, len(data))
    assert got == data
    frames = codec.FrameParser().feed(got)
    assert codec.decode_sensor_frame(frames).pos_ned_m == (1.0, 2.0, -3.0)
    answer = codec.encode_actuator_frame(SimActuatorFrame(1000, (0.5,) * 16), codec.SeqState(1, 1))
    server.send(answer)
    assert _read_exactly(client, len(answer)) == answer
    assert server.stats()["bytes_in"] == len(data)


def test_tcp_recv_timeout_returns_empty(tcp_pair):
    server, client, _, _ = tcp_pair
    t0 = time.monotonic()
    assert client.recv(0.1) == b""
    assert server.recv(0.0) == b""
    assert 0.09 <= time.monotonic() - t0 < 1.0


def test_tcp_peer_close_detected_by_server_then_new_peer(tcp_pair):
    server, client, events, port = tcp_pair
    client.close()
    with pytest.raises(LinkClosed):
        for _ in range(20):
            server.recv(0.2)
    assert not server.peer_connected and events == ["connected", "disconnected"]
    server.send(b"nobody listens")  # dropped, no error
    client2 = open_link(f"tcp:127.0.0.1:{port}", connect_timeout_s=2.0)
    try:
        client2.send(b"again")
        assert _read_exactly(server, 5) == b"again"
        assert events[-1] == "connected"
    finally:
        client2.close()


def test_tcp_server_close_detected_by_client(tcp_pair):
    server, client, _, _ = tcp_pair
    server.disconnect_peer()
    with pytest.raises(LinkClosed):
        for _ in range(20):
            client.recv(0.2)
    assert not client.peer_connected
    with pytest.raises(LinkClosed):
        client.send(b"x")


def test_tcp_second_peer_is_refused(tcp_pair):
    server, client, _, port = tcp_pair
    intruder = open_link(f"tcp:127.0.0.1:{port}", connect_timeout_s=2.0)
    try:
        client.send(b"hello")
        assert _read_exactly(server, 5) == b"hello"
        assert server.recv(0.3) == b""  # while waiting for its peer, recv() refuses the intruder
        with pytest.raises(LinkClosed):
            for _ in range(20):
                intruder.recv(0.2)
        assert server.stats()["peers_refused"] == 1
    finally:
        intruder.close()


def test_tcpin_port_in_use_is_a_clear_error():
    port = _free_port()
    first = open_link(f"tcpin:127.0.0.1:{port}")
    try:
        with pytest.raises(LinkError, match=str(port)) as info:
            open_link(f"tcpin:127.0.0.1:{port}")
        assert "in use" in str(info.value)
    finally:
        first.close()
    open_link(f"tcpin:127.0.0.1:{port}").close()  # free again once closed


def test_tcp_connect_retries_until_the_server_is_up():
    port = _free_port()
    servers: list[TcpServerLink] = []

    def late_server():
        time.sleep(0.3)
        servers.append(open_link(f"tcpin:127.0.0.1:{port}"))

    t = threading.Thread(target=late_server)
    t.start()
    try:
        client = open_link(f"tcp:127.0.0.1:{port}", connect_timeout_s=5.0)
        t.join()
        assert servers[0].wait_for_peer(2.0)
        client.close()
    finally:
        t.join()
        for s in servers:
            s.close()


def test_tcp_connect_gives_up_with_a_clear_error():
    port = _free_port()
    t0 = time.monotonic()
    with pytest.raises(LinkError, match=f"127.0.0.1:{port}"):
        open_link(f"tcp:127.0.0.1:{port}", connect_timeout_s=0.3)
    assert time.monotonic() - t0 < 3.0


def test_udp_round_trip_and_peer_memory():
    port = _free_port(socket.SOCK_DGRAM)
    src1, src2 = _free_port(socket.SOCK_DGRAM), _free_port(socket.SOCK_DGRAM)
    server = open_link(f"udpin:127.0.0.1:{port}")
    a = open_link(f"udpout:127.0.0.1:{port}", source_port=src1)
    b = open_link(f"udpout:127.0.0.1:{port}?source_port={src2}")
    try:
        assert not server.peer_connected
        assert a.local_address == ("127.0.0.1", src1) and b.local_address[1] == src2
        data = _frames()
        a.send(data)
        assert server.recv(2.0) == data
        b.send(b"\xfdb")
        assert server.recv(2.0) == b"\xfdb"
        assert server.peer_connected and set(server.peers) == {("127.0.0.1", src1), ("127.0.0.1", src2)}
        server.send(b"to all")
        assert a.recv(2.0) == b"to all" and b.recv(2.0) == b"to all"
        assert a.last_sender == ("127.0.0.1", port)
        assert a.recv(0.05) == b""
        r, _, _ = select.select([server.fileno()], [], [], 0)
        assert not r
    finally:
        for link in (a, b, server):
            link.close()


def test_udp_ports_in_use_are_clear_errors():
    port = _free_port(socket.SOCK_DGRAM)
    server = open_link(f"udpin:127.0.0.1:{port}")
    try:
        with pytest.raises(LinkError, match=str(port)):
            open_link(f"udpin:127.0.0.1:{port}")
        with pytest.raises(LinkError, match=str(port)):
            open_link("udpout:127.0.0.1:9", source_port=port)
    finally:
        server.close()


def test_bad_urls():
    for url in ("serial:/dev/ttyS0", "tcpin:4560", "tcp:127.0.0.1:port", "udpin:127.0.0.1:70000", "zenoh:"):
        with pytest.raises(LinkError):
            open_link(url)
    with pytest.raises(LinkError, match="role"):
        open_link("zenoh:am/1/sim?role=bogus&listen=tcp/127.0.0.1:1")
    assert parse_url("zenoh:am/1/sim?connect=tcp/127.0.0.1:1,tcp/127.0.0.1:2&role=fs") == (
        "zenoh",
        "am/1/sim",
        {"connect": "tcp/127.0.0.1:1,tcp/127.0.0.1:2", "role": "fs"},
    )


def test_zenoh_config_has_no_multicast_scouting():
    conf = zenoh_config(["tcp/127.0.0.1:7447"], [])
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(zenoh_config().get_json("listen/endpoints")) == []


def test_zenoh_round_trip_between_two_sessions():
    port = _free_port()
    sim = open_link(f"zenoh:am/test{port}/sim?listen=tcp/127.0.0.1:{port}&role=sim")
    fs = open_link(f"zenoh:am/test{port}/sim?connect=tcp/127.0.0.1:{port}&role=fs")
    try:
        assert sim.pub_key.endswith("/out") and fs.pub_key.endswith("/in")
        assert sim.wait_for_peer(5.0) and fs.wait_for_peer(5.0)
        data = _frames()
        sim.send(data)
        assert _read_exactly(fs, len(data)) == data
        r, _, _ = select.select([fs.fileno()], [], [], 0)
        assert not r  # drained
        answer = codec.encode_actuator_frame(SimActuatorFrame(1000, (0.25,) * 16), codec.SeqState(1, 1))
        fs.send(answer)
        r, _, _ = select.select([sim.fileno()], [], [], 3.0)
        assert r  # the pipe signals data like a socket would
        assert _read_exactly(sim, len(answer)) == answer
        for k in range(50):  # several messages queue up and come out in order
            sim.send(bytes([k]))
        got = _read_exactly(fs, 50)
        assert got == bytes(range(50))
        assert fs.recv(0.05) == b""
    finally:
        fs.close()
        sim.close()
    with pytest.raises(LinkClosed):
        fs.recv(0.01)


def test_zenoh_listen_endpoint_in_use_is_a_clear_error():
    port = _free_port()
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", port))
        holder.listen(1)
        with pytest.raises(LinkError, match="in use"):
            open_link(f"zenoh:am/inuse/sim?listen=tcp/127.0.0.1:{port}&role=sim")


def test_zenoh_default_endpoints_are_a_loopback_rendezvous():
    port = _free_port()
    # one process's links share one session: the sim and fs sides here talk inside it
    sim = open_link(f"zenoh:am/dflt{port}/sim", role="sim", zenoh_port=port)
    fs = open_link(f"zenoh:am/dflt{port}/sim", role="fs", zenoh_port=port)
    try:
        assert sim.listen == [f"tcp/127.0.0.1:{port}"] and sim.connect == []
        assert fs._session is sim._session
        assert fs.wait_for_peer(5.0)
        fs.send(b"\xfd\x00")
        assert _read_exactly(sim, 2) == b"\xfd\x00"
        sim.send(b"\xfd\x01")
        assert _read_exactly(fs, 2) == b"\xfd\x01"
    finally:
        fs.close()
    sim.close()


def test_zenoh_rendezvous_port_taken_joins_it():
    """A second session (another process in real use) finds the rendezvous port taken and connects to it."""
    import zenoh

    port = _free_port()
    other = zenoh.open(zenoh_config([f"tcp/127.0.0.1:{port}"], []))  # stands in for another process
    got = []
    other.declare_subscriber(f"am/rv{port}/sim/out", lambda s: got.append(s.payload.to_bytes()))
    try:
        link = open_link(f"zenoh:am/rv{port}/sim?role=sim", zenoh_port=port)
        try:
            assert link.listen == ["tcp/127.0.0.1:0"] and link.connect == [f"tcp/127.0.0.1:{port}"]
            assert link.wait_for_peer(5.0)
            link.send(b"hello")
            deadline = time.monotonic() + 3.0
            while not got and time.monotonic() < deadline:
                time.sleep(0.01)
            assert got == [b"hello"]
        finally:
            link.close()
    finally:
        other.close()


_ECHO_CHILD = r"""
import sys
sys.path.insert(0, sys.argv[1])
from protocol.links import open_link
link = open_link(sys.argv[2], role="fs", zenoh_port=int(sys.argv[3]))
print("ready", flush=True)
n = 0
while n < int(sys.argv[4]):
    data = link.recv(5.0)
    if not data:
        break
    link.send(data)
    n += data.count(b"\xfd")
link.close()
"""


def test_zenoh_between_two_processes_over_the_loopback_rendezvous():
    import pathlib
    import subprocess
    import sys

    root = str(pathlib.Path(__file__).resolve().parents[2])
    port = _free_port()
    url = f"zenoh:am/proc{port}/sim"
    sim = open_link(url, role="sim", zenoh_port=port)  # takes the rendezvous port: listens there
    child = subprocess.Popen(
        [sys.executable, "-c", _ECHO_CHILD, root, url, str(port), "10"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout.readline().strip() == "ready"
        assert sim.wait_for_peer(10.0)
        ss = codec.SeqState(1, 51)
        parser = codec.FrameParser()
        got = []
        for k in range(10):
            sim.send(codec.pack_heartbeat(ss, 2, 12, 0, k, 3, 3))
            deadline = time.monotonic() + 5.0
            while len(got) <= k and time.monotonic() < deadline:
                got += parser.feed(sim.recv(0.5))
        assert [codec.decode(f[0], f[4])[3] for f in got] == list(range(10))
        assert child.wait(10.0) == 0
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        sim.close()


def test_use_after_close_raises_link_closed():
    port = _free_port()
    links = [
        open_link(f"tcpin:127.0.0.1:{port}"),
        open_link(f"udpin:127.0.0.1:{_free_port(socket.SOCK_DGRAM)}"),
        open_link(f"udpout:127.0.0.1:{_free_port(socket.SOCK_DGRAM)}"),
    ]
    client = open_link(f"tcp:127.0.0.1:{port}", connect_timeout_s=2.0)
    links.append(client)
    for link in links:
        link.close()
        link.close()  # twice is fine
        with pytest.raises(LinkClosed):
            link.recv(None)  # never blocks on a closed link
        with pytest.raises(LinkClosed):
            link.send(b"x")
