"""Pure parts of the view: the live bookkeeping from pymavlink messages (frames converted by protocol.frames),
and the array forms of the NED/NWU flip against the tuple forms."""

from __future__ import annotations

import os

import numpy as np

from ground.view.live import LiveState
from protocol import frames
from protocol.mav import dialect as M  # noqa: N812


def test_live_state_converts_to_the_spec_frames_and_keeps_history():
    s = LiveState(history=3)
    s.on_message(M.MAVLink_position_target_local_ned_message(0, 1, 0, 1.0, 2.0, -3.0, 0, 0, 0, 0, 0, 0, 0, 0))
    s.on_message(M.MAVLink_attitude_quaternion_message(0, 0.9, 0.1, 0.3, 0.3, 0, 0, 0, [0, 0, 0, 0]))
    s.on_message(M.MAVLink_joint_state_message(0, [0.4, -0.7], [0, 0], [0, 0]))
    s.on_message(M.MAVLink_contact_wrench_message(0, [0.5, 0.25, -4.0], 4.0, 1))
    s.on_message(M.MAVLink_contact_status_message(0, 5.0, 4.0, 0.0, [0, 0], M.AM_CONTACT_STATE_SLIDE, 1))
    s.on_message(M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4,
                                             M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                             0, 4, 3))
    for k in range(5):
        s.on_message(M.MAVLink_local_position_ned_message(1000 + 100 * k, 1.0, 2.0, -3.0 - k, 0, 0, 0))
    x = s.sample()
    assert np.allclose(x.pos_w_m, [1.0, -2.0, 7.0]) and abs(x.t_s - 1.4) < 1e-9
    assert np.allclose(x.pos_ref_w_m, [1.0, -2.0, 3.0])  # the position setpoint, no CONTROLLER_STATUS yet
    assert np.allclose(x.quat_w_b, frames.quat_ned_to_nwu((0.9, 0.1, 0.3, 0.3)), atol=1e-6)
    assert np.allclose(x.force_tip_w_n, [0.5, -0.25, 4.0]) and x.in_contact and x.normal_force_n == 4.0
    assert x.force_target_n == 5.0 and x.contact_state == "SLIDE" and x.armed
    assert np.allclose(x.q_rad, [0.4, -0.7], atol=1e-6)
    s.on_message(M.MAVLink_controller_status_message(0, [9.0, 8.0, -7.0], [0, 0, 0], [0, 0, 0], [0] * 6,
                                                     [1.0, 2.0, 3.0], [0, 0, 0], [0] * 4, 0, 63))
    x = s.sample()
    assert np.allclose(x.pos_ref_w_m, [9.0, -8.0, 7.0]) and np.allclose(x.dob_force_w_n, [1.0, -2.0, -3.0])
    h = s.history()
    assert h.shape == (3, 9) and np.allclose(h[:, 0], [1.2, 1.3, 1.4])  # bounded: the last 3 positions


def test_array_flips_match_the_tuple_flips():
    rng = np.random.default_rng(1)
    v = rng.normal(size=(5, 3))
    q = rng.normal(size=(5, 4))
    assert np.array_equal(frames.flip_vec3_array(v), np.array([frames.flip_vec3(r) for r in v]))
    assert np.array_equal(frames.flip_quat_array(q), np.array([frames.flip_quat(r) for r in q]))


def test_replay_track_through_the_columnar_cache_equals_the_decoded_one(tmp_path):
    """The replay reads the log through the cache `ground log analyze` builds, a block of records at a time
    (bounded memory): the same track as decoding the view's messages into memory, whatever the block size (block
    edges between samples, a block with no sample, one sample per block), built on the first opening, used on
    the next."""
    from ground.logs import cache, synth  # noqa: PLC0415
    from ground.view import track as tk  # noqa: PLC0415

    p = tmp_path / "sim.tlog"
    synth.write_sim_tlog(p, synth.SynthSpec(duration_s=3.0, rate_hz=200))
    ref = tk.track_from_log(tk.read_view_log(p, use_cache=False))
    assert not os.path.exists(cache.cache_path(str(p)))
    for block_rows in (1 << 20, 997, 64, 3):  # built, then used
        store = tk.open_view_store(p)
        try:
            assert os.path.exists(os.path.join(cache.cache_path(str(p)), "meta.json"))
            got = tk.track_from_store(store, max_samples=400 if block_rows == 3 else tk.DEFAULT_MAX_SAMPLES,
                                      block_rows=block_rows)
        finally:
            store.close()
        want = ref if block_rows != 3 else tk.track_from_log(tk.read_view_log(p, use_cache=False), max_samples=400)
        for n in tk._ARRAYS:
            assert np.array_equal(getattr(want, n), getattr(got, n)), (block_rows, n)
        assert (want.events, want.mode_names, want.sources) == (got.events, got.mode_names, got.sources)
    assert any(label == "armed" for _, label in ref.events)  # the arming, from HIL_ACTUATOR_CONTROLS.mode


def test_replay_scrubs_from_memory_without_reading_the_log_again(tmp_path, monkeypatch):
    """The replay reads the log once: with the log and both caches deleted after opening, seeking to any time
    still draws that time's sample (the slider's handler calls `seek`; the page only gets the scene's updates)."""
    import shutil  # noqa: PLC0415

    from ground.logs import cache, synth  # noqa: PLC0415
    from ground.view import replay  # noqa: PLC0415

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    p = tmp_path / "sim.tlog"
    synth.write_sim_tlog(p, synth.SynthSpec(duration_s=3.0, rate_hz=200))
    r = replay.open_replay(p, port=8097)
    try:
        shutil.rmtree(cache.cache_path(str(p)))
        shutil.rmtree(tmp_path / "xdg")
        os.remove(p)
        tr = r.track
        for t in (2.5, 0.3, 1.7, 2.9):
            r.seek(t)
            r._slow_at = 0.0
            r.render()
            i = tr.index_at(t)
            p_w = tr.pos_w_m[i]
            assert r.scene.status.content.startswith(f"t = {tr.t_s[i]:.3f} s"), r.scene.status.content
            assert f"N {p_w[0]:.3f}, W {p_w[1]:.3f}, U {p_w[2]:.3f} m" in r.scene.status.content
            assert r.slider.value == round(t, 2)
    finally:
        r.stop()
