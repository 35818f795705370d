"""Mission runs go through the real processes (scripts/launch_sitl.py, as start_sitl.sh), each worker on its
own instance so that simultaneous runs never share a port; metrics from `log analyze` of their sim.tlog."""

from __future__ import annotations

import json
import math
import subprocess
import sys

from ground.campaign.engine import run_campaign
from ground.campaign.store import RESULTS_CSV, load_table
from tests.campaign.helpers import load

SPEC = """\
[campaign]
name = "mission"
mission = "ground/missions/contact_task.plan"
duration_s = 3.0
runs = 2
seed = 1

[vary]
"sim.body.mass_kg" = { uniform = [-0.10, 0.10], relative = true }

[metrics]
ez_rms_m = "tracking.axes.z.window.rms_m"
steps = "timing.steps"

[pass]
steps = { min = 3000 }
"""


def test_two_mission_runs_side_by_side(tmp_path):
    p = tmp_path / "mission.toml"
    p.write_text(SPEC)
    spec = load(str(p))
    out = tmp_path / "out"
    res = run_campaign(spec, str(out), workers=2, keep="all", progress=False)
    assert res["ran"] == 2 and res["passed"] == 2, [r["end"] for r in res["rows"]]
    t = load_table(str(out / RESULTS_CSV), spec)
    assert all(math.isfinite(v) for v in t["m.ez_rms_m"])
    runs = []
    for d in t["log"]:
        runs.append(json.loads((out / "logs" / d.rsplit("/", 1)[-1] / "run.json").read_text()))
        assert (out / "logs" / d.rsplit("/", 1)[-1] / "sim.tlog").stat().st_size > 0
    # the two workers ran at the same time, each on its own instance (ports 4560+N, 14540+N; 0 left to the user)
    a, b = runs
    assert a["started_unix_s"] < b["ended_unix_s"] and b["started_unix_s"] < a["ended_unix_s"]
    assert {a["instance"], b["instance"]} == {1, 2}
    # a mission run replays bit for bit through the real processes (ground campaign replay)
    r = subprocess.run([sys.executable, "-m", "ground", "campaign", "replay", str(out), str(t["run_id"][0])],
                       capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 0 and "identical to the bit" in r.stdout, (r.returncode, r.stdout, r.stderr)
