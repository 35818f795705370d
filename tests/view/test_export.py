"""`ground log export`: the MCAP file reads back with the `mcap` library and every message validates against
its channel's JSON Schema (Foxglove's PoseInFrame and FrameTransform for the poses); the CSV columns name their
units and hold the log's values; bad input is a clear error."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import jsonschema
import numpy as np
from mcap.reader import make_reader

from ground.logs.reader import read_tlog
from tests.system.procs import ROOT, env


def _ground(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ground", *args], cwd=ROOT, env=env(), capture_output=True,
                          text=True, timeout=300)


def test_mcap_reads_back_and_its_schemas_validate(recorded_run, tmp_path):
    out = tmp_path / "run.mcap"
    r = _ground("log", "export", str(recorded_run), "--format", "mcap", "--out", str(out))
    assert r.returncode == 0, r.stderr
    logd = read_tlog(recorded_run)
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        # every message type of the log, the poses, and the derived series and metrics
        for name, m in logd.messages.items():
            assert summary.statistics.channel_message_counts[topics[f"/mavlink/{name}"].id] == len(m), name
        for t in ("/vehicle/pose", "/tf", "/derived/tracking", "/derived/contact", "/derived/metrics"):
            assert t in topics, t
        assert summary.schemas[topics["/vehicle/pose"].schema_id].name == "foxglove.PoseInFrame"
        assert summary.schemas[topics["/tf"].schema_id].name == "foxglove.FrameTransform"
        validators = {}
        for sid, s in summary.schemas.items():
            assert s.encoding == "jsonschema"
            schema = json.loads(s.data)
            jsonschema.Draft202012Validator.check_schema(schema)
            validators[sid] = jsonschema.Draft202012Validator(schema)
        n = 0
        last_t = -1
        seen_pose = None
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert channel.message_encoding == "json"
            body = json.loads(message.data)
            validators[schema.id].validate(body)
            assert message.log_time >= last_t  # written in time order
            last_t = message.log_time
            if channel.topic == "/vehicle/pose" and seen_pose is None:
                seen_pose = body
            n += 1
        assert n == sum(summary.statistics.channel_message_counts.values())
    # the pose is ODOMETRY's in world NWU: y and z flipped from NED
    odo = logd["ODOMETRY"]
    p = seen_pose["pose"]["position"]
    assert (p["x"], p["y"], p["z"]) == (float(odo["x"][0]), -float(odo["y"][0]), -float(odo["z"][0]))
    assert seen_pose["frame_id"] == "world"


def test_csv_columns_name_their_units_and_hold_the_values(recorded_run, tmp_path):
    out = tmp_path / "csv"
    r = _ground("log", "export", str(recorded_run), "--format", "csv", "--out", str(out))
    assert r.returncode == 0, r.stderr
    logd = read_tlog(recorded_run)
    with open(out / "CONTACT_WRENCH.csv") as f:
        rows = list(csv.reader(f))
    head = rows[0]
    assert head[:4] == ["t_s [s]", "sysid", "compid", "time_usec [us]"]
    assert "force_ned[2] [N]" in head and "normal_force [N]" in head
    k = head.index("normal_force [N]")
    vals = np.array([float(r[k]) for r in rows[1:]])
    assert np.array_equal(vals, logd["CONTACT_WRENCH"]["normal_force"].astype(np.float64))
    with open(out / "derived_tracking.csv") as f:
        head = next(csv.reader(f))
    assert head[0] == "t_s [s]" and "e_nwu_x_m [m]" in head
    with open(out / "metrics.csv") as f:
        keys = [r[0] for r in csv.reader(f)]
    assert any(k.startswith("tracking.axes.x.") for k in keys)


def test_export_bad_input_is_a_clear_error(tmp_path):
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(b"not a tlog" * 100)
    for f in (tmp_path / "missing.tlog", empty, junk, tmp_path):
        r = _ground("log", "export", str(f), "--format", "mcap")
        assert r.returncode == 6, (f, r.returncode, r.stderr)
        assert r.stderr.startswith("ground log export: error:") and "Traceback" not in r.stderr
    r = _ground("log", "export", str(junk), "--format", "xml")
    assert r.returncode == 2 and "invalid choice" in r.stderr
