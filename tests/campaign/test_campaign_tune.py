"""`ground campaign tune`: scipy.optimize over Monte Carlo draws writes the gains as a NAME VALUE file."""

from __future__ import annotations

import subprocess

from ground.campaign.tune import TUNE_CSV, TUNED_PARAMS
from ground.commands import parse_param_file
from tests.campaign.helpers import GROUND, ROOT, env

SPEC = """\
[campaign]
name = "tiny-tune"
scenario = "paper-sim3"
duration_s = 2.5
seed = 4

[vary]
"sim.body.mass_kg" = { uniform = [-0.10, 0.10], relative = true }

[metrics]
force_rms_n = "contact.after_transient.rms_n"

[tune]
draws = 2
max_evals = 4
gains = { DOB_Z_K = [2.0, 40.0], ADM_DD = [10.0, 200.0] }
cost = { force_rms_n = 1.0 }
"""


def test_tune_writes_a_parameter_file(tmp_path):
    spec = tmp_path / "tune.toml"
    spec.write_text(SPEC)
    out = tmp_path / "out"
    r = subprocess.run([*GROUND, "campaign", "tune", str(spec), "--out", str(out), "--workers", "2"], cwd=ROOT,
                       env=env(), capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr
    params = {name: v for _, name, v in parse_param_file((out / TUNED_PARAMS).read_text())}
    assert set(params) == {"DOB_Z_K", "ADM_DD"}
    assert 2.0 <= params["DOB_Z_K"] <= 40.0 and 10.0 <= params["ADM_DD"] <= 200.0
    evals = (out / TUNE_CSV).read_text().splitlines()
    assert evals[0].split(",") == ["evaluation", "DOB_Z_K", "ADM_DD", "cost"]
    costs = [float(ln.split(",")[-1]) for ln in evals[1:]]
    assert 2 <= len(costs) <= 4 + 1
    assert all(0.0 < c < 10.0 for c in costs)  # every draw gave the metric (no penalty)
    assert f"cost {min(costs):.6g}" in r.stdout  # the best evaluation is the one written
    # the flight stack loads the file (start_sitl.sh --params)
    path = out / TUNED_PARAMS
    assert {n for _, n, _ in parse_param_file(path.read_text(), str(path))} == {"DOB_Z_K", "ADM_DD"}


def test_tune_without_tune_table_is_a_bad_spec(tmp_path):
    spec = tmp_path / "t.toml"
    spec.write_text(SPEC.split("[tune]")[0])
    r = subprocess.run([*GROUND, "campaign", "tune", str(spec), "--out", str(tmp_path / "o")], cwd=ROOT,
                       env=env(), capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 2 and "no [tune] table" in r.stderr
