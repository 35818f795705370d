#!/usr/bin/env python3
"""Real-time factor of a paper scenario in lockstep (--speed 0) without and with GCS load: three ground
stations connected plus a flood of --rate valid messages per second (default 20,000) to the vehicle's GCS socket
(tests/robustness/load.py). Prints both real-time factors, their ratio (target: the load costs at most 2x) and
whether the controller's outputs (sim.tlog HIL_ACTUATOR_CONTROLS and ODOMETRY) stayed identical.

    scripts/bench_load.py [--scenario paper-sim1] [--duration 5] [--rate 20000] [--instance 72] [--repeat 1]
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests.robustness.load import run_scenario  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="paper-sim1")
    ap.add_argument("--duration", type=float, default=5.0, help="simulated seconds per run (default 5)")
    ap.add_argument("--rate", type=float, default=20_000.0, help="flood, messages per second (default 20000)")
    ap.add_argument("--instance", type=int, default=72)
    ap.add_argument("--repeat", type=int, default=1, help="pairs of runs (median reported)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    quiet, loud, same, flood = [], [], True, []
    with tempfile.TemporaryDirectory(prefix="bench-load-") as tmp:
        for k in range(max(1, a.repeat)):
            q = run_scenario(pathlib.Path(tmp), a.instance, a.scenario, a.duration, False, name=f"q{k}")
            ld = run_scenario(pathlib.Path(tmp), a.instance, a.scenario, a.duration, True, a.rate, name=f"l{k}")
            if q["rc"] != 0 or ld["rc"] != 0 or q["wall_s"] is None or ld["wall_s"] is None:
                print("a run failed:", q["rc"], ld["rc"], (ld["text"] or q["text"])[-2000:], file=sys.stderr)
                return 1
            quiet.append(a.duration / q["wall_s"])
            loud.append(a.duration / ld["wall_s"])
            flood.append(ld["flood_rate"])
            same = same and q["act"] == ld["act"] and q["odo"] == ld["odo"]
    rq, rl = statistics.median(quiet), statistics.median(loud)
    res = {"scenario": a.scenario, "duration_s": a.duration, "rtf_quiet": round(rq, 2), "rtf_loaded": round(rl, 2),
           "slowdown": round(rq / rl, 2), "flood_msgs_per_s": round(statistics.median(flood)),
           "outputs_identical": same, "within_2x": rq / rl <= 2.0}
    if a.json:
        print(json.dumps(res))
    else:
        print(f"{a.scenario}, {a.duration:g} s simulated, --speed 0")
        print(f"real-time factor, undisturbed          : {rq:.2f}x")
        print(f"real-time factor, 3 GCS + flood        : {rl:.2f}x  (flood {res['flood_msgs_per_s']} msg/s sent)")
        print(f"slowdown                               : {rq / rl:.2f}x  (target <= 2x: {res['within_2x']})")
        print(f"controller outputs identical (sim.tlog): {same}")
    return 0 if same and res["within_2x"] else 1


if __name__ == "__main__":
    sys.exit(main())
