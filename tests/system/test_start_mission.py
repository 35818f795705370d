"""start_sitl.sh --mission FILE: the mission is checked, armed and flown from simulated time 0."""

from __future__ import annotations

import pytest

from tests.system.procs import ROOT, Procs, read_log, wait_exit


@pytest.fixture
def procs():
    p = Procs()
    yield p
    p.stop_all()


def test_contact_mission_file_flies_from_time_zero(procs, tmp_path):
    out = tmp_path / "out.txt"
    p = procs.start_sitl_sh("--instance", "62", "--speed", "0", "--duration", "45", "--log-dir", str(tmp_path / "run"),
                            "--mission", str(ROOT / "ground" / "missions" / "contact_task.plan"), log_path=out)
    assert wait_exit(p, 300) == 0, read_log(out)[-3000:]
    text = read_log(out)
    for step in ("Armed", "Contact: engaged", "Contact task done", "Mission finished", "Disarmed (landed)"):
        assert step in text, step
    assert text.index("Armed") < text.index("Contact task done") < text.index("Mission finished")


def test_a_bad_mission_file_is_refused_naming_the_item(procs, tmp_path):
    plan = tmp_path / "bad.waypoints"
    plan.write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.3977\t8.5456\t488\t1\n"
                    "1\t0\t1\t39100\t99\t0\t0\t0\t0\t0\t0\t1\n")  # force target 99 N: beyond the limit
    out = tmp_path / "out.txt"
    p = procs.start_sitl_sh("--instance", "63", "--speed", "0", "--duration", "1", "--log-dir", str(tmp_path / "r"),
                            "--mission", str(plan), log_path=out)
    rc = wait_exit(p, 120)
    text = read_log(out)
    assert rc == 1, text[-2000:]
    assert "item 0" in text and "force outside" in text
    assert "Traceback" not in text
