"""The 3-D view in a real browser (headless Debian chromium, software WebGL): `ground log view` of a run
recorded by scripts/start_sitl.sh, and `ground view` of a live SITL. Screenshots at two times: the vehicle's
pixels moved; the page logged no console error; the live view's clock follows the vehicle's within 0.5 s of
wall time (at --speed 1 simulated seconds are wall seconds).

Screenshots are kept in the test's tmp folder (view_*.png)."""

from __future__ import annotations

import re
import subprocess
import sys
import time

import numpy as np

from protocol import ids
from protocol.mav import mavutil
from tests.system.procs import ROOT, Procs, env
from tests.view.browser import Browser

PANEL_X = 600  # the viser panel (about 320 px wide) is right of this; the 3-D canvas left of it
TOAST = (330, 160)  # viser's "software WebGL" notice at the top left


def _serve(procs: Procs, args: list[str], log_path) -> tuple[subprocess.Popen, str]:
    p = subprocess.Popen([sys.executable, "-m", "ground", *args], cwd=ROOT, env=env(), stdout=subprocess.PIPE,
                         stderr=open(log_path, "wb"), text=True, start_new_session=True)  # noqa: SIM115
    procs.procs.append(p)
    deadline = time.monotonic() + 60
    for line in p.stdout:
        m = re.search(r"serving (http://\S+)", line)
        if m:
            return p, m.group(1)
        assert time.monotonic() < deadline
    raise AssertionError(f"no URL from ground {args}: {log_path.read_text()}")


def _vehicle_pixels(img: np.ndarray) -> np.ndarray:
    """Mask of the rotors' and force arrows' red in the 3-D canvas (the panel and the notice left out)."""
    c = img[:, :PANEL_X].astype(int)
    m = (c[..., 0] > 170) & (c[..., 1] < 110) & (c[..., 2] < 110)
    m[: TOAST[1], : TOAST[0]] = False
    return m


def _moved(a: np.ndarray, b: np.ndarray) -> float:
    """Pixels between the centroids of the vehicle's red pixels in two screenshots."""
    ma, mb = _vehicle_pixels(a), _vehicle_pixels(b)
    assert ma.sum() > 30 and mb.sum() > 30, (ma.sum(), mb.sum())  # the vehicle is in view in both
    ca = np.array(np.nonzero(ma)).mean(axis=1)
    cb = np.array(np.nonzero(mb)).mean(axis=1)
    return float(np.linalg.norm(ca - cb))


def _page_t(b: Browser) -> float | None:
    v = b.eval("(document.body.innerText.match(/t = ([0-9.]+) s/) || [])[1] || null")
    return float(v) if v else None


def test_log_view_in_chromium_moves_the_vehicle_without_console_errors(recorded_run, tmp_path):
    procs = Procs()
    b = None
    try:
        _p, url = _serve(procs, ["log", "view", str(recorded_run), "--play", "--port", "8090"], tmp_path / "srv.err")
        b = Browser()
        b.goto(url)
        b.wait_for("document.body && /t = [0-9.]+ s/.test(document.body.innerText)", 90)
        b.wait_for("document.querySelector('canvas') !== null", 30)
        b.pump(1.0)
        t1 = _page_t(b)
        a = b.screenshot(tmp_path / "view_replay_1.png")
        b.wait_for(f"parseFloat((document.body.innerText.match(/t = ([0-9.]+) s/)||[0,0])[1]) > {t1 + 2.5}", 60)
        b.pump(0.5)
        t2 = _page_t(b)
        c = b.screenshot(tmp_path / "view_replay_2.png")
        assert t2 > t1 + 2.5, (t1, t2)
        # paper-sim3 slides the tip 1.6 m west and back: the vehicle moves across the picture
        assert _moved(a, c) > 5.0, _moved(a, c)
        assert "AUTO.TRAJECTORY" in b.eval("document.body.innerText")  # the mode, from the run's gcs.tlog
        assert b.errors == [], b.errors
    finally:
        if b is not None:
            b.close()
        procs.stop_all()


def test_live_view_in_chromium_follows_the_vehicle_within_half_a_second(tmp_path):
    inst = 64
    procs = Procs()
    b = None
    gcs = None
    try:
        procs.start_sitl_sh("--instance", str(inst), "--speed", "1", "--scenario", "paper-sim3", "--duration", "120",
                            "--log-dir", str(tmp_path / "run"), "--headless", log_path=tmp_path / "run.out")
        # the reference: a ground station on the GCS port sees the vehicle's own clock
        gcs = mavutil.mavlink_connection("udpin:127.0.0.1:14550", dialect="aerial_manipulator")
        assert gcs.wait_heartbeat(timeout=120) is not None, (tmp_path / "run.out").read_text()
        _p, url = _serve(procs, ["--connect", f"udpin:127.0.0.1:{ids.api_port(inst)}", "--timeout", "30", "view",
                                 "--port", "8091", "--run-dir", str(tmp_path / "run")], tmp_path / "srv.err")
        b = Browser()
        b.goto(url)
        b.wait_for("document.body && /t = [0-9.]*[1-9][0-9.]* s/.test(document.body.innerText)", 90)
        b.wait_for("document.querySelector('canvas') !== null", 30)
        b.pump(1.0)

        def vehicle_t() -> float:
            t = None
            while (m := gcs.recv_match(type="LOCAL_POSITION_NED", blocking=False)) is not None:
                t = m.time_boot_ms * 1e-3
            return t

        lags = []
        for _ in range(8):
            tv = vehicle_t()
            tp = _page_t(b)
            if tv is not None and tp is not None:
                lags.append(tv - tp)
            b.pump(0.3)
        a = b.screenshot(tmp_path / "view_live_1.png")
        b.pump(4.0)
        c = b.screenshot(tmp_path / "view_live_2.png")
        assert len(lags) >= 5, lags
        # tv is the newest position the GCS port had received before the page was read, so tv - tp is the
        # page's lag behind the vehicle (less the GCS port's own 10 Hz spacing); simulated s = wall s here
        assert max(lags) < 0.5, lags
        assert _moved(a, c) > 5.0, _moved(a, c)
        assert b.errors == [], b.errors
    finally:
        if b is not None:
            b.close()
        if gcs is not None:
            gcs.close()
        procs.stop_all()
