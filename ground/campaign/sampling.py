"""The runs of a campaign: every run's inputs, drawn from the spec alone (same spec, same table).

Grid quantities are crossed (G points); at each point `runs` draws of the continuous quantities, so a
campaign has G x runs runs, run_id = point * runs + draw. The continuous draws come from one generator
seeded by the campaign seed: independent uniforms ("random") or a Latin hypercube over all continuous
quantities ("lhs", scipy.stats.qmc.LatinHypercube, per grid point), mapped through each distribution's
inverse CDF. Each run's own seed (sensor noise, anything random inside the run) is the `seed` quantity when
the spec varies it, else drawn from numpy.random.SeedSequence([campaign seed, run_id]).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from scipy import stats
from scipy.stats import qmc

from ground.campaign.spec import CampaignSpec, Quantity


def _transform(q: Quantity, u: np.ndarray, default) -> np.ndarray:
    a, b = q.args
    if q.kind == "uniform":
        x = a + u * (b - a)
    elif q.kind == "loguniform":
        x = np.exp(math.log(a) + u * (math.log(b) - math.log(a)))
    else:  # normal
        x = stats.norm.ppf(u, loc=a, scale=b)
        if q.clip is not None:
            x = np.clip(x, *q.clip)
    if q.relative:
        x = float(default) * (1.0 + x)
    return x


def run_seed(campaign_seed: int, run_id: int) -> int:
    return int(np.random.SeedSequence([campaign_seed, run_id]).generate_state(1)[0])


def build_runs(spec: CampaignSpec) -> list[dict]:
    """Every run's inputs: {"run_id", "seed", "values": {quantity: value}} (values are plain floats, ints
    or strings)."""
    grid = [q for q in spec.quantities if not q.continuous]
    cont = [q for q in spec.quantities if q.continuous]
    points = list(itertools.product(*[q.args for q in grid])) or [()]
    n = spec.runs
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, 0x5EED]))
    out = []
    for g, point in enumerate(points):
        if cont:
            if spec.sampler == "lhs":
                u = qmc.LatinHypercube(d=len(cont), seed=rng).random(n)
            else:
                u = rng.random((n, len(cont)))
            # keep u strictly inside (0, 1): a normal's ppf at 0 is -inf
            u = np.clip(u, 1e-12, 1.0 - 1e-12)
            cols = [_transform(q, u[:, j], q.default) for j, q in enumerate(cont)]
        for k in range(n):
            rid = g * n + k
            values: dict[str, object] = {}
            for q, v in zip(grid, point, strict=True):
                values[q.name] = v
            for j, q in enumerate(cont):
                values[q.name] = float(cols[j][k])
            seed = values.get("seed")  # the run's own seed when the spec varies it (kept as an input column)
            out.append({"run_id": rid, "seed": int(seed) if seed is not None else run_seed(spec.seed, rid),
                        "values": values})  # fmt: skip
    return out


def run_inputs(spec: CampaignSpec, run: dict, instance: int = 0) -> dict:
    """The runner's inputs (scripts/campaign_runner.py) of one run of the table."""
    sim, param = {}, {}
    sensors = "ideal"
    for name, v in run["values"].items():
        if name.startswith("sim."):
            sim[name[4:]] = v
        elif name.startswith("param."):
            param[name[6:]] = v
        elif name == "sensors":
            sensors = v
    inp = {
        "kind": spec.kind,
        "variant": spec.variant,
        "duration_s": spec.duration_s,
        "seed": run["seed"],
        "sensors": sensors,
        "sim": sim,
        "param": param,
        "force_target_n": spec.force_target_n,
        "instance": instance,
    }
    inp["scenario" if spec.kind == "scenario" else "mission"] = spec.target
    return inp
