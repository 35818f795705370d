"""Small campaigns for the tests: Sim 3 runs of a few simulated seconds."""

from __future__ import annotations

import os
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent.parent
GROUND = [sys.executable, "-m", "ground"]

SMALL = """\
[campaign]
name = "small"
scenario = "paper-sim3"
duration_s = {duration}
runs = {runs}
seed = 5
sampler = "lhs"

[vary]
"sim.body.mass_kg" = {{ uniform = [-0.10, 0.10], relative = true }}
"sim.contact.friction_coeff" = {{ uniform = [-0.20, 0.20], relative = true }}
"sim.disturbance.gust_peak_w_m_s[0]" = {{ uniform = [-2.0, 2.0] }}
"sim.disturbance.gust_duration_s" = {{ uniform = [0.5, 2.0] }}
"sensors" = {{ grid = ["ideal"] }}

[metrics]
force_rms_n = "contact.after_transient.rms_n"
ex_max_m = "tracking.axes.x.window.max_abs_m"
t_contact_s = "contact.t_contact_s"

[pass]
force_rms_n = {{ max = {max_rms} }}
"""


def write_spec(tmp: pathlib.Path, runs: int = 4, duration: float = 3.0, max_rms: float = 0.17,
               name: str = "spec.toml") -> str:  # fmt: skip
    p = tmp / name
    p.write_text(SMALL.format(runs=runs, duration=duration, max_rms=max_rms))
    return str(p)


def load(path: str):
    from ground.campaign.cli import load as load_spec

    return load_spec(path)


def env() -> dict:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT)
    return e


def comparable(rows) -> dict[int, tuple]:
    """run_id -> everything a row holds that does not depend on where and when it ran."""
    def bits(d: dict) -> tuple:
        return tuple((k, float(v).hex() if isinstance(v, float) else v) for k, v in sorted(d.items()))

    return {r["run_id"]: (r["seed"], bits(r["values"]), bits(r["metrics"]), r["passed"], r["end"]) for r in rows}
