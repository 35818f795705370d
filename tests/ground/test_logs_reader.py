"""The fast .tlog reader against pymavlink, and its tolerance of damaged logs."""

from __future__ import annotations

import hashlib
import json
import os
import struct
import subprocess
import sys

import numpy as np
import pytest

from ground.logs import crosscheck, synth
from ground.logs.reader import SCHEMAS, TlogError, read_tlog
from protocol.mav import dialect

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory):
    p = tmp_path_factory.mktemp("logs") / "sim.tlog"
    truth = synth.write_sim_tlog(p, synth.SynthSpec(duration_s=2.5, unknown_every=250))
    return p, truth


@pytest.fixture(scope="module")
def every_log(tmp_path_factory):
    p = tmp_path_factory.mktemp("logs") / "every.tlog"
    counts = synth.write_every_message_tlog(p, copies=3)
    return p, counts


def _records(n=300, seed=3):
    """A list of tlog records (timestamp + packet) of mixed messages."""
    rng = np.random.default_rng(seed)
    mav = dialect.MAVLink(None, 1, 1)
    out = []
    t = synth.T0_UNIX_US
    classes = [
        dialect.MAVLink_odometry_message,
        dialect.MAVLink_controller_status_message,
        dialect.MAVLink_heartbeat_message,
        dialect.MAVLink_statustext_message,
        dialect.MAVLink_contact_wrench_message,
        dialect.MAVLink_hil_sensor_message,
    ]
    for i in range(n):
        msg = synth.random_message(classes[i % len(classes)], rng)
        t += 1000
        out.append(struct.pack(">Q", t) + msg.pack(mav))
    return out


def test_every_message_type_matches_pymavlink(every_log):
    path, counts = every_log
    ours = read_tlog(path)
    ref = crosscheck.read_with_pymavlink(path)
    assert ref.bad == 0
    assert len(counts) == len(SCHEMAS)  # every message of common.xml + our dialect
    assert ours.stats.counts == counts
    assert ours.stats.clean
    assert ours.stats.mavlink1 > 0 and ours.stats.signed > 0
    assert crosscheck.compare(ours, ref) == []


def test_sim_log_matches_pymavlink_and_counts_unknown(sim_log):
    path, truth = sim_log
    ours = read_tlog(path)
    ref = crosscheck.read_with_pymavlink(path)
    assert crosscheck.compare(ours, ref) == []
    assert ours.stats.counts == truth.counts
    n_unknown = len(range(0, truth.n_steps, 250)) - 0
    assert ours.stats.unknown_records == n_unknown
    assert ours.stats.unknown_ids == {60001: n_unknown}
    assert ours.stats.garbage_bytes == 0 and ours.stats.bad_crc == 0
    # the sim-link messages are all there with their fields
    cs = ours["CONTROLLER_STATUS"]
    assert cs["pos_ref"].shape == (len(cs), 3) and cs["sliding"].shape == (len(cs), 6)
    assert ours["HIL_ACTUATOR_CONTROLS"]["controls"].shape[1] == 16


def test_short_mavlink1_packets_decode(tmp_path):
    # pymavlink's tlog reader mis-frames these (it reads ahead into the next timestamp); our reader does
    # not, and agrees with pymavlink's decoder applied to each packet on its own
    rng = np.random.default_rng(5)
    mav1 = dialect.MAVLink(None, 3, 4)
    pkts = []
    for cls in (
        dialect.MAVLink_mission_request_list_message,
        dialect.MAVLink_change_operator_control_ack_message,
        dialect.MAVLink_heartbeat_message,
    ):
        msg = synth.random_message(cls, rng)
        pkts.append(msg.pack(mav1, force_mavlink1=True))
    p = tmp_path / "v1.tlog"
    p.write_bytes(b"".join(struct.pack(">Q", synth.T0_UNIX_US + i) + b for i, b in enumerate(pkts)))
    ours = read_tlog(p)
    assert ours.stats.records == 3 and ours.stats.mavlink1 == 3 and ours.stats.clean
    for pkt in pkts:
        ref = dialect.MAVLink(None).decode(bytearray(pkt))
        cols = ours[ref.get_type()]
        for f in ref.get_fieldnames():
            assert cols[f][0].tolist() == getattr(ref, f), f


@pytest.mark.parametrize("cut", [1, 5, 9, 17, 40])
def test_truncated_last_record(tmp_path, cut):
    recs = _records(60)
    data = b"".join(recs)
    p = tmp_path / "t.tlog"
    p.write_bytes(data[: len(data) - len(recs[-1]) + cut])
    ours = read_tlog(p)
    assert ours.stats.records == 59
    assert ours.stats.truncated_bytes == cut
    assert ours.stats.garbage_bytes == 0
    assert sum(len(m) for m in ours.messages.values()) == 59


def test_garbage_between_records_is_skipped_and_counted(tmp_path):
    recs = _records(120)
    rng = np.random.default_rng(9)
    pieces, inserted, n_ins = [], 0, 0
    for i, r in enumerate(recs):
        pieces.append(r)
        if i % 17 == 5:
            g = rng.integers(0, 256, size=int(rng.integers(1, 80))).astype(np.uint8)
            g[::7] = 0xFD  # plenty of false magic bytes
            pieces.append(g.tobytes())
            inserted += g.size
            n_ins += 1
    p = tmp_path / "g.tlog"
    p.write_bytes(rng.integers(0, 256, 33).astype(np.uint8).tobytes() + b"".join(pieces))
    clean = tmp_path / "c.tlog"
    clean.write_bytes(b"".join(recs))
    ours, ref = read_tlog(p), read_tlog(clean)
    small = read_tlog(p, chunk_bytes=997)  # chunks alternate between the exact and the fast scan
    assert small.stats.to_dict() == ours.stats.to_dict()
    assert ours.stats.records == len(recs)
    assert ours.stats.garbage_bytes == inserted + 33
    assert ours.stats.resyncs == n_ins + 1
    for name, m in ref.messages.items():
        for f, v in m.fields.items():
            assert np.array_equal(ours[name][f], v, equal_nan=v.dtype.kind == "f"), (name, f)
            assert np.array_equal(small[name][f], v, equal_nan=v.dtype.kind == "f"), (name, f)


def test_bad_crc_record_is_dropped_and_counted(tmp_path):
    recs = _records(30)
    bad = bytearray(recs[10])
    bad[8 + 12] ^= 0x55  # a payload byte
    recs[10] = bytes(bad)
    p = tmp_path / "b.tlog"
    p.write_bytes(b"".join(recs))
    st = read_tlog(p).stats
    assert st.records == 29 and st.bad_crc == 1 and st.garbage_bytes == len(bad)


def test_small_chunks_give_identical_columns(sim_log):
    path, _ = sim_log
    whole = read_tlog(path)
    for chunk in (997, 4096):
        part = read_tlog(path, chunk_bytes=chunk)
        assert part.stats.to_dict() == whole.stats.to_dict()
        for name, m in whole.messages.items():
            assert np.array_equal(part[name].t_log_us, m.t_log_us)
            for f, v in m.fields.items():
                assert np.array_equal(part[name][f], v, equal_nan=v.dtype.kind == "f"), (chunk, name, f)


def test_selected_messages_and_columns(sim_log):
    path, truth = sim_log
    d = read_tlog(
        path,
        messages=["HIL_ACTUATOR_CONTROLS", "ODOMETRY"],
        columns={"HIL_ACTUATOR_CONTROLS": ["controls[0:4]"], "ODOMETRY": ["x", "q"]},
    )
    assert set(d.messages) == {"HIL_ACTUATOR_CONTROLS", "ODOMETRY"}
    assert d["HIL_ACTUATOR_CONTROLS"]["controls"].shape == (truth.counts["HIL_ACTUATOR_CONTROLS"], 4)
    assert set(d["ODOMETRY"].fields) == {"time_usec", "x", "q"}
    assert d.stats.counts == truth.counts  # everything is still counted
    with pytest.raises(KeyError):
        read_tlog(path, messages=["NOT_A_MESSAGE"])


def test_time_of_messages_without_own_clock(sim_log):
    path, _ = sim_log
    d = read_tlog(path)
    t_hb = d.time_s("HEARTBEAT")  # no own time: mapped from the tlog clock onto simulated time
    assert np.all(np.abs(t_hb - np.round(t_hb)) < 0.01)  # written once per simulated second
    assert np.allclose(d.time_s("ODOMETRY"), d["ODOMETRY"]["time_usec"] * 1e-6)


@pytest.mark.parametrize("content", [None, b"", b"hello, this is not a tlog\n" * 40, b"\x00" * 7])
def test_bad_files_raise_tlog_error(tmp_path, content):
    p = tmp_path / "bad.tlog"
    if content is not None:
        p.write_bytes(content)
    with pytest.raises(TlogError):
        read_tlog(p)
    with pytest.raises(TlogError):
        read_tlog(tmp_path)  # a directory


def test_pure_python_kernels_agree(tmp_path):
    """The numba kernels also run with NUMBA_DISABLE_JIT=1 and give the same result."""
    recs = _records(40)
    p = tmp_path / "j.tlog"
    p.write_bytes(b"\x01\x02garbage" + b"".join(recs) + b"\xfd\x10")
    code = "\n".join(
        [
            f"import sys, json, hashlib; sys.path.insert(0, {ROOT!r})",
            "from ground.logs.reader import read_tlog",
            f"d = read_tlog({str(p)!r})",
            "md5 = lambda v: hashlib.md5(v.tobytes()).hexdigest()",
            "h = {k: [md5(v) for v in m.fields.values()] for k, m in d.messages.items()}",
            "print(json.dumps([d.stats.to_dict(), h]))",
        ]
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out_py = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    d = read_tlog(p)  # compiled, in this process
    h = {k: [hashlib.md5(v.tobytes()).hexdigest() for v in m.fields.values()] for k, m in d.messages.items()}
    assert json.loads(out_py.stdout) == json.loads(json.dumps([d.stats.to_dict(), h]))
    assert d.stats.garbage_bytes == 9 and d.stats.truncated_bytes == 2


@pytest.mark.skipif(not os.environ.get("AM_TLOG"), reason="set AM_TLOG=path[:path...] to cross-check real run logs")
def test_real_logs_match_pymavlink():
    for path in os.environ["AM_TLOG"].split(":"):
        ours = read_tlog(path)
        assert crosscheck.compare(ours, crosscheck.read_with_pymavlink(path)) == [], path
