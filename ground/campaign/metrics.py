"""Which metrics a campaign can ask for: every number `ground log analyze --json` gives, by its dotted path.

The list is not written down here: it is read off the analysis of a small synthetic flight log
(ground.logs.synth, which exercises every section of the analysis), so it follows ground.logs.analyze.
"""

from __future__ import annotations

import functools
import os
import tempfile

from ground.campaign.worker import flatten

EXCLUDED_PREFIXES = ("config.", "reader.", "path")


@functools.lru_cache(maxsize=1)
def known_metric_paths() -> frozenset[str]:
    from ground.logs.analyze import analyze_file
    from ground.logs.synth import SynthSpec, write_sim_tlog

    with tempfile.TemporaryDirectory(prefix="am-campaign-") as d:
        p = os.path.join(d, "sim.tlog")
        write_sim_tlog(p, SynthSpec(duration_s=3.0, rate_hz=100, contact_start_s=0.5, contact_loss=(1.0, 1.2),
                                    saturation=(0.5, 0.6), gap=None))  # fmt: skip
        a = analyze_file(p, keep_series=False).to_dict()
    return frozenset(k for k in flatten(a) if not k.startswith(EXCLUDED_PREFIXES))
