"""Bad campaign specs are rejected before any run starts, with a message naming the file and line."""

from __future__ import annotations

import subprocess

import pytest

from ground.campaign.engine import run_campaign
from ground.campaign.spec import SpecError
from tests.campaign.helpers import GROUND, ROOT, SMALL, env, load

GOOD = SMALL.format(runs=2, duration=3.0, max_rms=0.2)


def _line_of(text: str, needle: str) -> int:
    return next(i for i, ln in enumerate(text.splitlines(), start=1) if needle in ln)


def _bad(tmp_path, old: str, new: str) -> tuple[str, str]:
    text = GOOD.replace(old, new)
    assert text != GOOD
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return str(p), text


CASES = [
    # (what, replace this, with this, the line's marker, words in the message)
    ("unknown campaign key", 'sampler = "lhs"', 'sampler = "lhs"\nwarkers = 3', "warkers", "unknown key"),
    ("unknown section", "[metrics]", "[metricz]", "[metricz]", "unknown section"),
    ("unknown simulator key", '"sim.body.mass_kg"', '"sim.body.mass_lb"', "mass_lb", "unknown simulator key"),
    ("unknown vector element", "gust_peak_w_m_s[0]", "gust_peak_w_m_s[7]", "gust_peak_w_m_s[7]", "no element"),
    ("unknown parameter", '"sensors" =', '"param.NTSM_X_LAMBDA" = { uniform = [1, 2] }\n"sensors" =',
     "NTSM_X_LAMBDA", "unknown flight-stack parameter"),
    ("unknown quantity", '"sensors" =', '"wind" = { uniform = [1, 2] }\n"sensors" =', '"wind"', "unknown quantity"),
    ("unknown distribution key", "{ uniform = [0.5, 2.0] }", "{ uniform = [0.5, 2.0], scale = 2 }",
     "gust_duration_s", "unknown key 'scale'"),
    ("empty range", "{ uniform = [0.5, 2.0] }", "{ uniform = [2.0, 2.0] }", "gust_duration_s", "empty range"),
    ("reversed range", "{ uniform = [0.5, 2.0] }", "{ uniform = [2.0, 0.5] }", "gust_duration_s", "empty range"),
    ("empty grid", '{ grid = ["ideal"] }', "{ grid = [] }", '"sensors"', "empty grid"),
    ("log-uniform through zero gives NaN", "{ uniform = [0.5, 2.0] }", "{ loguniform = [0.0, 2.0] }",
     "gust_duration_s", "NaN"),
    ("normal with a negative deviation gives NaN", "{ uniform = [-2.0, 2.0] }", "{ normal = [0.0, -1.0] }",
     "gust_peak_w_m_s[0]", "NaN"),
    ("NaN bound", "{ uniform = [-2.0, 2.0] }", "{ uniform = [nan, 2.0] }", "gust_peak_w_m_s[0]", "not a finite"),
    ("unknown metric path", '"contact.after_transient.rms_n"', '"contact.after_transient.rms_nn"',
     "rms_nn", "no number"),
    ("criterion without a metric", "force_rms_n = { max", "force_rmz = { max", "force_rmz", "names no metric"),
    ("empty pass range", "force_rms_n = { max = 0.2 }", "force_rms_n = { min = 0.3, max = 0.2 }",
     "min = 0.3", "empty range"),
    ("unknown scenario", 'scenario = "paper-sim3"', 'scenario = "paper-sim4"', "paper-sim4", "unknown scenario"),
]


@pytest.mark.parametrize("what,old,new,marker,words", CASES, ids=[c[0] for c in CASES])
def test_bad_spec_names_the_line(tmp_path, what, old, new, marker, words):
    path, text = _bad(tmp_path, old, new)
    with pytest.raises(SpecError) as ei:
        load(path)
    msg = str(ei.value)
    assert f"{path}:{_line_of(text, marker)}:" in msg, msg
    assert words in msg, msg


def test_value_out_of_the_simulators_range_is_rejected_before_any_run(tmp_path):
    """A relative draw that makes the mass negative: caught by checking every run's inputs first."""
    path, text = _bad(tmp_path, "{ uniform = [-0.10, 0.10], relative = true }",
                      "{ uniform = [-1.5, -1.2], relative = true }")  # fmt: skip
    spec = load(path)  # the distribution itself is fine
    out = tmp_path / "out"
    with pytest.raises(SpecError) as ei:
        run_campaign(spec, str(out), workers=1, progress=False)
    msg = str(ei.value)
    assert f":{_line_of(text, 'sim.body.mass_kg')}:" in msg and "mass" in msg, msg
    assert not out.exists()  # nothing started, nothing written


def test_unknown_sensor_profile_is_rejected_before_any_run(tmp_path):
    path, text = _bad(tmp_path, '{ grid = ["ideal"] }', '{ grid = ["ideal", "lab"] }')
    spec = load(path)
    with pytest.raises(SpecError) as ei:
        run_campaign(spec, str(tmp_path / "out"), workers=1, progress=False)
    assert f":{_line_of(text, 'sensors')}:" in str(ei.value) and "'lab'" in str(ei.value)
    assert not (tmp_path / "out").exists()


def test_cli_bad_spec_exit_2_and_no_results(tmp_path):
    path, text = _bad(tmp_path, "{ uniform = [0.5, 2.0] }", "{ uniform = [2.0, 2.0] }")
    out = tmp_path / "out"
    r = subprocess.run([*GROUND, "campaign", "run", path, "--out", str(out)], capture_output=True, text=True,
                       cwd=ROOT, env=env(), timeout=120)  # fmt: skip
    assert r.returncode == 2, r.stderr
    assert f"{path}:{_line_of(text, 'gust_duration_s')}:" in r.stderr and "empty range" in r.stderr
    assert not out.exists()


def test_toml_syntax_error_names_the_line(tmp_path):
    p = tmp_path / "syntax.toml"
    p.write_text(GOOD.replace('sampler = "lhs"', "sampler = lhs"))
    with pytest.raises(SpecError) as ei:
        load(str(p))
    assert f"{p}:{_line_of(GOOD, 'sampler')}:" in str(ei.value)


def test_missing_file():
    with pytest.raises(SpecError, match="cannot read"):
        load("/nonexistent/spec.toml")


@pytest.mark.parametrize("name", ["sim3_robustness.toml", "sim3_tune.toml"])
def test_shipped_specs_load(name):
    spec = load(str(ROOT / "ground" / "campaign" / "specs" / name))
    assert spec.kind == "scenario" and spec.target == "paper-sim3" and spec.metrics
