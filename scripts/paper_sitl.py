"""The paper's scenarios through the real SITL processes, with the table computed from their logs.

Each (simulation, controller) pair is one `scripts/start_sitl.sh --speed 0 --scenario paper-simK` run
(NTSM = the same scenario with `--param DOB_EN=0`); the metrics come from its sim.tlog through the log
analysis of `ground log analyze` (ground/logs), not from the processes' memory. Used by
`scripts/reproduce_paper.py --sitl`.
"""

from __future__ import annotations

import pathlib
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parent.parent
for _p in (ROOT, ROOT / "scripts"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

SIMS = {"sim1": "paper-sim1", "sim2": "paper-sim2", "sim3": "paper-sim3"}
VARIANT_PARAMS = {"NTSM": ["--param", "DOB_EN=0"], "NTSM+DOB": []}

from ground.logs.paper import metrics_from_analysis  # noqa: E402 - the paper-table metrics of an analysed log


def run_sitl_one(sim: str, variant: str, duration_s: float, instance: int, log_dir: pathlib.Path) -> dict:
    """One run through the processes; returns its metrics (raises RuntimeError when the run fails)."""
    from ground.logs.analyze import analyze_file

    cmd = ["bash", str(ROOT / "scripts" / "start_sitl.sh"), "--instance", str(instance), "--speed", "0",
           "--scenario", SIMS[sim], "--duration", repr(duration_s), "--log-dir", str(log_dir), "--headless",
           *VARIANT_PARAMS[variant]]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60 + 60 * duration_s)
    if r.returncode != 0:
        raise RuntimeError(f"{sim} {variant}: start_sitl.sh exited {r.returncode}:\n{r.stderr[-2000:]}")
    an = analyze_file(log_dir / "sim.tlog", keep_series=False)
    return metrics_from_analysis(an)


def run_sitl_all(duration_s: float = 30.0, log_root: str | None = None, instance: int = 60) -> dict:
    """Every (simulation, controller) through the processes, one after the other."""
    res: dict = {s: {} for s in SIMS}
    with tempfile.TemporaryDirectory(prefix="paper-sitl-") as tmp:
        root = pathlib.Path(log_root) if log_root else pathlib.Path(tmp)
        for sim in SIMS:
            for variant in VARIANT_PARAMS:
                d = root / f"{sim}-{variant.replace('+', '_')}"
                res[sim][variant] = run_sitl_one(sim, variant, duration_s, instance, d)
    return res
