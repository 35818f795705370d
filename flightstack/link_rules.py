"""The flight stack's sim-link rules, written once: the Python loop (flightstack.sim_link) calls these
functions, the compiled loop (flightstack.fast_loop) their compiled forms (`*_c`).

- FORCE_TARGET goes before a tick's answer when the contact-force target differs from the one last sent (or
  none was sent yet: NaN), and once a second, so that sim.tlog alone holds what the force metrics need.
- A run ends with the answer of the tick whose step reaches the run's duration.
"""

from __future__ import annotations

from protocol.ids import SIM_STEP_US
from protocol.jitcache import njit, refresh_stale_caches

FORCE_TARGET_PERIOD_US = 1_000_000  # the FORCE_TARGET's once-a-second copy


def force_target_due(force_n: float, force_sent_n: float, t_us: int) -> bool:
    """Whether FORCE_TARGET goes before the answer of the tick at t_us (us): the target force_n (N) is not the
    one last sent (force_sent_n; NaN: none yet), or it is the once-a-second copy."""
    return force_n != force_sent_n or t_us % FORCE_TARGET_PERIOD_US == 0


def run_ends(t_us: int, end_us: int) -> bool:
    """Whether the answer of the tick at t_us (us) is the run's last; end_us: the run's duration (-1: none)."""
    return end_us >= 0 and t_us + SIM_STEP_US >= end_us


force_target_due_c = njit(force_target_due)
run_ends_c = njit(run_ends)

refresh_stale_caches(globals(), "link_rules", extra=(force_target_due_c, run_ends_c))
