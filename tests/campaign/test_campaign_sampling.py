"""Each run's inputs come from the spec alone: grids crossed, draws per grid point, Latin hypercube strata."""

from __future__ import annotations

import numpy as np

from ground.campaign.sampling import build_runs, run_inputs
from ground.campaign.spec import parse_spec

SPEC = """\
[campaign]
scenario = "paper-sim3"
runs = 50
seed = 11
sampler = "{sampler}"

[vary]
"sim.body.mass_kg" = {{ uniform = [-0.1, 0.1], relative = true }}
"param.NTSM_X_LAM" = {{ loguniform = [1.0, 100.0] }}
"sim.disturbance.gust_peak_w_m_s[1]" = {{ normal = [0.0, 1.0], clip = [-2.0, 2.0] }}
"param.DOB_EN" = {{ grid = [0, 1] }}
"""

KNOWN_SIM = {"body.mass_kg": 2.05, "disturbance.gust_peak_w_m_s": [0.0, 0.0, 0.0]}
KNOWN_PARAMS = {"NTSM_X_LAM": 5.0, "DOB_EN": 1}


def _runs(sampler="lhs"):
    return build_runs(parse_spec(SPEC.format(sampler=sampler), "s.toml", KNOWN_SIM, KNOWN_PARAMS))


def test_grid_times_draws_and_deterministic():
    a, b = _runs(), _runs()
    assert len(a) == 100 and [r["run_id"] for r in a] == list(range(100))
    assert a == b
    assert {r["values"]["param.DOB_EN"] for r in a[:50]} == {0} and {r["values"]["param.DOB_EN"] for r in a[50:]} == {1}
    assert len({r["seed"] for r in a}) == 100  # every run its own seed


def test_ranges_and_relative_scaling():
    for r in _runs("random"):
        v = r["values"]
        assert 2.05 * 0.9 <= v["sim.body.mass_kg"] <= 2.05 * 1.1
        assert 1.0 <= v["param.NTSM_X_LAM"] <= 100.0
        assert -2.0 <= v["sim.disturbance.gust_peak_w_m_s[1]"] <= 2.0


def test_latin_hypercube_one_draw_per_stratum():
    runs = _runs("lhs")[:50]
    m = np.array([r["values"]["sim.body.mass_kg"] for r in runs])
    u = (m / 2.05 - 0.9) / 0.2
    assert sorted(np.floor(u * 50).astype(int).tolist()) == list(range(50))
    lam = np.log10([r["values"]["param.NTSM_X_LAM"] for r in runs]) / 2.0
    assert sorted(np.floor(lam * 50).astype(int).tolist()) == list(range(50))


def test_seed_changes_draws():
    s2 = SPEC.replace("seed = 11", "seed = 12")
    a = _runs()
    b = build_runs(parse_spec(s2.format(sampler="lhs"), "s.toml", KNOWN_SIM, KNOWN_PARAMS))
    assert a[0]["values"] != b[0]["values"]


def test_run_inputs_split_by_kind():
    spec = parse_spec(SPEC.format(sampler="lhs"), "s.toml", KNOWN_SIM, KNOWN_PARAMS)
    inp = run_inputs(spec, _runs()[0])
    assert inp["kind"] == "scenario" and inp["scenario"] == "paper-sim3"
    assert set(inp["sim"]) == {"body.mass_kg", "disturbance.gust_peak_w_m_s[1]"}
    assert set(inp["param"]) == {"NTSM_X_LAM", "DOB_EN"}
    assert inp["force_target_n"] == 4.0


def test_progress_line_has_eta_and_running_pass_rate():
    import io

    from ground.campaign.engine import Progress

    s = io.StringIO()
    p = Progress(10, already=2, stream=s)
    for ok in (True, False, True, True):
        p.update(ok)
    text = s.getvalue()
    assert "6/10" in text and "pass  75.0 %" in text and "ETA" in text


def test_seed_grid_is_the_runs_seed():
    text = SPEC.format(sampler="random").replace('"param.DOB_EN" = { grid = [0, 1] }', '"seed" = { grid = [7, 8] }')
    runs = build_runs(parse_spec(text, "s.toml", KNOWN_SIM, KNOWN_PARAMS))
    assert [r["seed"] for r in runs[:50]] == [7] * 50 and [r["seed"] for r in runs[50:]] == [8] * 50
    assert runs[0]["values"]["seed"] == 7


def test_wilson_interval_and_spearman():
    import math

    from ground.campaign.summary import spearman, wilson_interval

    # Wilson score interval, z = 1.95996: (p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)
    k, n, z = 8, 10, 1.959963984540054
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    lo, hi = wilson_interval(k, n)
    assert abs(lo - (c - h)) < 1e-12 and abs(hi - (c + h)) < 1e-12
    assert all(math.isnan(v) for v in wilson_interval(0, 0))  # no runs, no interval
    x = np.arange(20.0)
    assert spearman(x, x**3)[0] == 1.0 and spearman(x, -np.exp(x))[0] == -1.0
    assert math.isnan(spearman(x, np.ones(20))[0])
