"""`ground log view FILE`: replay a .tlog in the browser.

The log is read once, through its columnar cache a block at a time (`track.open_view_store`,
`track.track_from_store`: memory bounded whatever the log's length), and resampled to the view's rate; the
page then scrubs, plays and jumps in memory, never reloading. Controls: a time slider (s from the run start),
play/pause, a speed (simulated seconds per wall second), and a list of events (mode changes, arming,
failsafes, contact and loss of contact) with a jump button. The actual trajectory is drawn up to the current
time, the reference over the whole run; the plots show the last PLOT_WINDOW_S seconds.
"""

from __future__ import annotations

import logging
import os
import threading
import time

import numpy as np

from ground.view.cli import SPEEDS
from ground.view.geometry import geometry_for_log
from ground.view.scene import Scene, make_server, stop_server
from ground.view.track import (
    DEFAULT_MAX_SAMPLES,
    Track,
    load_cached_track,
    open_view_store,
    read_companion,
    read_view_log,
    save_cached_track,
    track_from_log,
    track_from_store,
)

log = logging.getLogger(__name__)

FRAME_HZ = 20.0
PLOT_WINDOW_S = 20.0
PATH_POINTS = 1500  # at most this many points per drawn path
SLOW_HZ = 3.0


def _decimated(a: np.ndarray, i0: int, i1: int, n_max: int) -> np.ndarray:
    k = max(1, (i1 - i0) // n_max)
    out = a[i0:i1:k]
    return out if (i1 - 1 - i0) % k == 0 else np.concatenate([out, a[i1 - 1 : i1]])


class Replay:
    """A track on a viser server, with the replay controls. `run_forever` serves until interrupted."""

    def __init__(self, track: Track, geom, title: str, host: str = "127.0.0.1", port: int = 8080,
                 speed: str = "1") -> None:
        self.track = track
        self.server = make_server(host, port, "aerial manipulator replay")
        self.scene = Scene(self.server, geom, title)
        gui = self.server.gui
        self.t_s = 0.0
        self.playing = False
        self._dirty = True
        self._slow_at = 0.0
        self._stop = threading.Event()
        dur = max(track.duration_s, 1e-3)
        self.slider = gui.add_slider("time [s]", min=0.0, max=round(dur, 3), step=0.01, initial_value=0.0,
                                     order=10)
        self.play = gui.add_button("Play / pause", order=11)
        if speed not in SPEEDS:
            raise ValueError(f"speed {speed}: one of {', '.join(SPEEDS)}")
        self.speed = gui.add_dropdown("speed [x]", SPEEDS, initial_value=speed, order=12)
        labels = [f"{t:9.3f} s  {txt}" for t, txt in track.events[:500]] or ["(no events)"]
        self.event = gui.add_dropdown("event", labels, initial_value=labels[0], order=13)
        self.jump = gui.add_button("Jump to event", order=14)
        self._event_t = {lab: t for lab, (t, _) in zip(labels, track.events[:500], strict=False)}

        @self.slider.on_update
        def _(ev) -> None:
            if ev.client is not None:  # the user scrubbed (not our own playback update)
                self.seek(float(self.slider.value))

        @self.play.on_click
        def _(_ev) -> None:
            self.playing = not self.playing
            if self.playing and self.t_s >= self.track.duration_s:
                self.t_s = 0.0

        @self.jump.on_click
        def _(_ev) -> None:
            t = self._event_t.get(self.event.value)
            if t is not None:
                self.seek(t)

        lo, hi = track.pos_w_m.min(axis=0), track.pos_w_m.max(axis=0)
        self.scene.frame_camera((lo + hi) / 2.0, float(np.max(hi - lo)) / 2.0 + 0.5)
        self.scene.place_plane((lo + hi) / 2.0, float(np.max(hi - lo)) + 0.8)
        ref = _decimated(track.pos_ref_w_m, 0, len(track), PATH_POINTS) if track.has_ref else None
        self.scene.set_paths(track.pos_w_m[:2], ref)
        self._thread = threading.Thread(target=self._loop, name="replay", daemon=True)

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.server.get_port()}/"

    def seek(self, t_s: float) -> None:
        self.t_s = min(max(0.0, t_s), self.track.duration_s)
        self._dirty = True

    def render(self) -> None:
        """Draw the current time: vehicle, path so far, plots of the last PLOT_WINDOW_S."""
        tr = self.track
        i = tr.index_at(self.t_s)
        self.scene.show(tr.sample(i))
        self.slider.value = round(self.t_s, 2)
        now = time.monotonic()
        if self.playing and now - self._slow_at < 1.0 / SLOW_HZ:
            return  # while playing, the path and plots (larger messages) follow at SLOW_HZ
        self._slow_at = now
        self.scene.set_paths(_decimated(tr.pos_w_m, 0, i + 1, PATH_POINTS), None)
        j = tr.index_at(self.t_s - PLOT_WINDOW_S)
        k = max(1, (i + 1 - j) // 300)
        sl = slice(j, i + 1, k)
        self.scene.set_plots(tr.t_s[sl], tr.normal_force_n[sl], tr.force_target_n[sl],
                             tr.pos_ref_w_m[sl] - tr.pos_w_m[sl])

    def _loop(self) -> None:
        period = 1.0 / FRAME_HZ
        last = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            dt, last = now - last, now
            if self.playing:
                try:
                    sp = float(self.speed.value)
                except ValueError:
                    sp = 1.0
                self.t_s += dt * sp
                if self.t_s >= self.track.duration_s:
                    self.t_s = self.track.duration_s
                    self.playing = False
                self._dirty = True
            if self._dirty:
                self._dirty = False
                try:
                    self.render()
                except Exception:  # noqa: BLE001 - a drawing fault must not end the server
                    log.exception("replay: drawing failed")
            time.sleep(max(0.0, period - (time.monotonic() - now)))

    def start(self, play: bool = False) -> Replay:
        """Start drawing; with `play`, playback starts when the first page connects."""
        if play:
            started = []

            @self.server.on_client_connect
            def _(_client) -> None:
                if not started:
                    started.append(True)
                    self.playing = True

        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        stop_server(self.server)


def open_replay(path: str | os.PathLike, host: str = "127.0.0.1", port: int = 8080, max_samples: int | None = None,
                play: bool = False, use_cache: bool = True, use_track_cache: bool = True, speed: str = "1") -> Replay:
    """Read a .tlog and serve its replay (TlogError for a bad file, ValueError when it has no pose): through the
    log's columnar cache (built on the first reading), or decoded into memory with use_cache False. The resampled
    track is cached (track.cache_dir(), keyed by the file's path, size and modification time): a second opening
    of the same file skips the reading."""
    t0 = time.monotonic()
    n_max = DEFAULT_MAX_SAMPLES if max_samples is None else max_samples
    track = load_cached_track(path, n_max) if use_cache and use_track_cache else None
    if track is None and use_cache:
        # through the log's columnar cache, a block at a time: memory does not grow with the log's length
        store = open_view_store(path)
        try:
            track = track_from_store(store, companion=read_companion(path), max_samples=n_max)
        finally:
            store.close()
        save_cached_track(path, track, n_max)
    elif track is None:
        logd = read_view_log(path, use_cache=False)
        track = track_from_log(logd, companion=read_companion(path), max_samples=n_max)
        del logd
    geom = geometry_for_log(path)
    title = f"replay: {os.path.basename(os.path.dirname(os.path.abspath(path)))}/{os.path.basename(path)}"
    r = Replay(track, geom, title, host=host, port=port, speed=speed).start(play=play)
    log.info("replay of %s: %d samples over %.1f s, ready in %.2f s", path, len(track), track.duration_s,
             time.monotonic() - t0)
    return r
