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

PANEL_X = 600  # the viser panel (about 320 px wide) is right of this in the page of 960 px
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


OBSERVE_T = """
window.__seen = [];
new MutationObserver(() => {
  const m = document.body.textContent.match(/t = ([0-9.]+) s/);
  const s = window.__seen;
  if (m && (s.length === 0 || s[s.length - 1][0] !== m[1])) s.push([m[1], Date.now()]);
}).observe(document.body, {subtree: true, childList: true, characterData: true});
"""


def _page_t(b: Browser) -> float | None:
    v = b.eval("(document.body.innerText.match(/t = ([0-9.]+) s/) || [])[1] || null")
    return float(v) if v else None


def test_log_view_in_chromium_moves_the_vehicle_without_console_errors(recorded_run, tmp_path):
    procs = Procs()
    b = None
    try:
        # at a quarter of real time: a screenshot on a loaded machine can take seconds, the run is 8 s long
        _p, url = _serve(procs, ["log", "view", str(recorded_run), "--port", "8090", "--speed", "0.25"],
                         tmp_path / "srv.err")
        b = Browser()
        b.goto(url)
        b.wait_for("document.body && /t = [0-9.]+ s/.test(document.body.innerText)", 90)
        b.wait_for("document.querySelector('canvas') !== null", 30)
        # paused at t = 0 until the page is up (on a loaded machine that can take longer than the 8 s run): the
        # page's own Play button starts it
        b.eval("[...document.querySelectorAll('button')].find(e => e.textContent.includes('Play / pause')).click()")
        b.wait_for("parseFloat((document.body.innerText.match(/t = ([0-9.]+) s/)||[0,0])[1]) > 0.2", 60)
        b.pump(1.0)
        t1 = _page_t(b)
        a = b.screenshot(tmp_path / "view_replay_1.png")
        b.wait_for(f"parseFloat((document.body.innerText.match(/t = ([0-9.]+) s/)||[0,0])[1]) > {t1 + 2.5}", 90)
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
        # its position at 50 Hz, so that its clock is a fine reference (the default is 10 Hz)
        gcs.mav.command_long_send(ids.vehicle_sysid(inst), 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                  mavutil.mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20_000, 0, 0, 0, 0, 0)
        _p, url = _serve(procs, ["--connect", f"udpin:127.0.0.1:{ids.api_port(inst)}", "--timeout", "30", "view",
                                 "--port", "8091", "--run-dir", str(tmp_path / "run")], tmp_path / "srv.err")
        b = Browser()
        b.goto(url)
        b.wait_for("document.body && /t = [0-9.]*[1-9][0-9.]* s/.test(document.body.innerText)", 90)
        b.wait_for("document.querySelector('canvas') !== null", 30)
        b.pump(3.0)  # past the page's start (its first frames compile the shaders)

        a = b.screenshot(tmp_path / "view_live_1.png")
        b.pump(4.0)
        c = b.screenshot(tmp_path / "view_live_2.png")
        assert _moved(a, c) > 5.0, _moved(a, c)
        # the lag is the view's data path, not its pixel count: a small page, so that software WebGL on a loaded
        # machine still draws several frames a second
        b.call("Emulation.setDeviceMetricsOverride", width=480, height=320, deviceScaleFactor=1, mobile=False)
        b.pump(1.0)
        while gcs.recv_match(blocking=False) is not None:  # what queued up before: its arrival times are unknown
            pass
        # the page notes the wall time at which each new `t = ...` reaches its DOM (a MutationObserver, on the
        # machine's clock); the GCS port's station notes when each position of the vehicle arrived there
        b.eval(OBSERVE_T)
        got = []
        t_end = time.monotonic() + 6.0
        while time.monotonic() < t_end:
            while (m := gcs.recv_match(type="LOCAL_POSITION_NED", blocking=False)) is not None:
                got.append((m.time_boot_ms * 1e-3, time.time()))
            b.pump(0.01)
        seen = b.eval("window.__seen")
        tv = np.array(got)
        assert len(tv) > 100 and len(seen) > 10, (len(tv), len(seen))
        # lag = when the page showed the vehicle's state of time t - when the vehicle's state of time t was on the
        # link (interpolated between the GCS port's 50 Hz positions)
        lags = [w_ms * 1e-3 - float(np.interp(float(t), tv[:, 0], tv[:, 1])) for t, w_ms in seen
                if tv[0, 0] <= float(t) <= tv[-1, 0]]
        assert len(lags) > 10, lags
        print(f"live view lag behind the vehicle: median {np.median(lags):.3f} s, max {max(lags):.3f} s, "
              f"{len(lags)} page updates in 6 s")
        assert max(lags) < 0.5, sorted(lags)
        assert b.errors == [], b.errors
    finally:
        if b is not None:
            b.close()
        if gcs is not None:
            gcs.close()
        procs.stop_all()
