"""The CI-sized fuzz run: scripts/fuzz.py with 30,000 packets at 3,000 per second against a hovering SITL at
--speed 1 (instance 70). Every criterion of the script must hold (no crash, HEARTBEAT gap, hover error, the
vehicle still answers); `scripts/fuzz.py --packets 1000000` is the long run, by hand.
"""

from __future__ import annotations

import fuzz
import pytest


def test_generator_covers_every_message_id_and_kind():
    from protocol.mav import dialect

    gen = fuzz.PacketGenerator(3, 71, ["MPC_XY_VEL_MAX"])
    kinds = set()
    for _ in range(3000):
        k, data = gen.next()
        kinds.add(k)
        assert 0 < len(data) < 2000
    assert kinds == {k for k, _ in fuzz.KINDS}
    assert gen._next_id >= len(dialect.mavlink_map)  # random_id cycled through every id at least once


@pytest.mark.slow
def test_short_fuzz_run_meets_every_criterion(tmp_path):
    res = fuzz.run(30_000, seed=1, instance=70, rate=3000.0, speed=1.0, log_dir=tmp_path, quiet=True)
    fails = fuzz.verdict(res)
    print({k: v for k, v in res.items() if k != "died"})
    assert not fails, (fails, res)
    assert res["packets"] == 30_000
    assert res["crashes"] == 0
