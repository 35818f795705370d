"""The simulator's lockstep steps as one compiled loop: sense, encode, send, receive, parse, log, integrate.

`run_steps` does, for up to `n_max` steps, what `sitl.bridge.SimBridge` and `sitl.runner.LockstepRunner` do
step by step in Python (same kernels, same bits): the sensor frame (`_sensor_kernel.plant_frame_vector`),
with HIL_STATE_QUATERNION and HIL_GPS on the steps that send them (`sitl.hil_messages`, the fix from
`_sensor_kernel.gps_values`, one noise draw each, as the bridge's Python step takes them), their
encoding (`protocol.wirekernel.encode_packed`), one `send` on the sim link's TCP socket, `poll` and
`recv` of the answer, the answer checked and unpacked (`wirekernel.parse_packed`), every frame of both
directions written to sim.tlog in one `write` (protocol.tlog's compiled record writer, which
`protocol.tlog.TlogWriter` calls too), the inputs held (`sitl.wire._controls_into_inputs`) and one integrator step.

It hands the step back to Python, at the point where Python takes over, whenever something is not the
usual case: an answer that is not whole frames of the hot messages ending with the only
HIL_ACTUATOR_CONTROLS for this step (PENDING_RX, with the received bytes), no answer within the poll slice
or a closed socket (PENDING_WAIT: Python's wait notices a stall or a closed link and says why), a partial
send (PENDING_SEND), a value the encoder refuses (ENCODE_REFUSED, before anything is sent), out-of-range or
non-finite controls (BAD_CONTROLS, after the step, for Python to log) and a state that is no longer finite
(DIVERGED, after the step). The system calls are libc's (protocol.syscalls).
"""

from __future__ import annotations

import numpy as np

from protocol import ids
from protocol import syscalls as sc
from protocol import tlog as tl
from protocol import wirekernel as wk
from protocol.jitcache import njit
from protocol.records import record
from sitl import _sensor_kernel as sensor_kernel
from sitl import hil_messages, sensor_step, wire
from sitl.integrator import euler_step, rk4_step
from sitl.vec import all_finite, jit, refresh_stale_caches

# what run_steps returns as its reason
DONE = 0  # n_max steps done, nothing pending
PENDING_WAIT = 1  # the next step's frame is sent; no answer yet (or the peer closed): Python waits on
PENDING_RX = 2  # the next step's frame is sent; the received bytes (rx[:rx_len]) are Python's to parse
PENDING_SEND = 3  # the next step's frame is encoded, `sent` bytes of it went out: Python sends the rest
ENCODE_REFUSED = 4  # the next step's frame holds a value the encoder refuses: Python does that step
BAD_CONTROLS = 5  # the last step done had non-finite or out-of-range controls (for Python to log)
DIVERGED = 6  # the last step done left a non-finite state

# what the kernel adds to over a call: counters (istats, int64) and wall times (fstats, s)
ISTATS = record("LockstepCounts", [
    ("frames_in", 1, "", "", "frames received and accepted"), ("chunks", 1, "", "", "received chunks"),
    ("other", 1, "", "", "frames that are not the answer"), ("heartbeats", 1), ("bytes_in", 1, "B"),
    ("bytes_out", 1, "B"), ("tlog_records", 1), ("tlog_errors", 1, "", "", "failed sim.tlog writes"),
    ("bad_controls", 1, "", "", "non-finite or out-of-range channels"),
    ("slow_steps", 1, "", "", "steps whose own work took more than slow_s"),
    ("longest_wait_t_us", 1, "us", "", "simulated time of the step with the longest wait"),
])  # fmt: skip
FSTATS = record("LockstepTimes", [
    ("sense", 1, "s"), ("encode", 1, "s"), ("sense_encode", 1, "s", "", "sense, encode and send"),
    ("wait", 1, "s", "", "from the send until the answer is parsed and logged"), ("decode", 1, "s"),
    ("tlog", 1, "s"), ("physics", 1, "s"), ("longest_wait", 1, "s"),
    ("io", 1, "s", "", "inside the sim link's send, recv and poll calls"),
])  # fmt: skip
I_AT = ISTATS.at
F_AT = FSTATS.at
N_ISTATS = ISTATS.size
N_FSTATS = FSTATS.size

N_NOISE = sensor_kernel.N_NOISE  # standard-normal draws per step (z_block's row)
_HIL_STATE_PERIOD_US = ids.HIL_STATE_PERIOD_US
_HIL_GPS_PERIOD_US = ids.HIL_GPS_PERIOD_US


MAX_STEPS_PER_CALL = 200  # ~10 ms of wall time at 20x real time: the runner looks at a stop request between calls


def steps_ahead(t_us: int, dt_us: int, end_us: int | None) -> int:
    """How many steps from t_us one call of the compiled loop may take: MAX_STEPS_PER_CALL, and not past
    end_us (the steps whose time is below it)."""
    if end_us is None:
        return MAX_STEPS_PER_CALL
    return max(0, min(MAX_STEPS_PER_CALL, -(-(end_us - t_us) // dt_us)))


@jit
def noise_rows(t_us, dt_us, n):
    """Rows of standard-normal draws that n steps from t_us take: one for each step's sensor sample, one
    more for each GPS fix of a step that sends HIL_STATE_QUATERNION, and of one that sends HIL_GPS."""
    rows = n
    t = t_us
    for _ in range(n):
        if t % _HIL_STATE_PERIOD_US == 0:
            rows += 1
        if t % _HIL_GPS_PERIOD_US == 0:
            rows += 1
        t += dt_us
    return rows


@jit
def answers_step(hdr, k, vals, act_id, t_slot, t_us):
    """The one rule of which chunk answers step t_us without the general parser: k >= 1 parsed frames
    (hdr, vals: protocol.fastcodec.AnswerParser's) whose last is the chunk's only HIL_ACTUATOR_CONTROLS
    (act_id), of time_usec (vals[t_slot]) t_us. Anything else (a stale or a second answer, no answer) is the
    general parser's to count (sitl.bridge)."""
    if k < 1 or hdr[k - 1, 0] != act_id or vals[t_slot] != t_us:
        return False
    for j in range(k - 1):  # noqa: SIM110 - a plain loop for numba
        if hdr[j, 0] == act_id:
            return False
    return True


# ---- the step: what every step does, whichever loop moves its bytes ------------------------------------------
@jit
def sense(t_us, x, u, p, xdot, aux, z_block, r, sp, noisy, vec, hs, hg, mode, pc, ms, zp, rp):
    """The step's vector into vec (sitl.sensor_step.STEP_FRAME: the exact sensor frame, GROUND_TRUTH's fields),
    and on the steps that send them HIL_STATE_QUATERNION's and HIL_GPS's fields into hs and hg (one GPS fix
    each), from the noise rows z_block[r:]. With a sensor profile (mode 1: its configuration pc, its models'
    state ms, this step's draws zp[rp]) the models then turn the exact frame into the sensors' readings
    (sitl.sensor_step.apply_profile; HIL_STATE_QUATERNION stays exact, HIL_GPS is the profile's). Returns (the
    next unused row, flags: bit 0 ODOMETRY and bit 1 HIL_GPS are sent this step (profile))."""
    sensor_kernel.plant_frame_vector(t_us, x, u, p, xdot, aux, True, z_block[r], sp, noisy, True, vec)
    r += 1
    sensor_step.truth_into(t_us, x, aux, ms, vec)
    if t_us % _HIL_STATE_PERIOD_US == 0:
        lat, lon, alt = sensor_kernel.gps_values(x, z_block[r], sp)
        r += 1
        hil_messages.hil_state_vector(vec, lat, lon, alt, hs)
    if t_us % _HIL_GPS_PERIOD_US == 0:
        lat, lon, alt = sensor_kernel.gps_values(x, z_block[r], sp)
        r += 1
        if mode == 0:
            hil_messages.hil_gps_vector(vec, lat, lon, alt, hg)
    flags = 0
    if mode != 0:
        flags = sensor_step.apply_profile(t_us, vec, hg, pc, ms, zp, rp, sp)
        sensor_step.truth_biases_into(ms, vec)
    return r, flags


@jit
def _encode_more(n_tx, seq, vec, tab, consts, sysid, compid, tx):
    """Append one encoder's frames at tx[n_tx:] (a negative n_tx or count: refused, kept negative)."""
    if n_tx < 0:
        return n_tx, seq
    n2, seq2 = wk.encode_packed(vec, tab, consts, seq, sysid, compid, tx[n_tx:])
    if n2 < 0:
        return n2, seq
    return n_tx + n2, seq2


@jit
def encode(t_us, mode, flags, vec, hs, hg, tabs, consts, seq, sysid, compid, tx):
    """The step's frames into tx (the encoders of sitl.sensor_step.STEP_ENCODERS, their tables and constants in
    tabs / consts): ideal (mode 0) the sensor frame's five messages and GROUND_TRUTH; a profile HIL_SENSOR,
    ODOMETRY when flags bit 0, JOINT_STATE, CONTACT_WRENCH, DISTURBANCE_TRUTH, GROUND_TRUTH; then
    HIL_STATE_QUATERNION on its steps and HIL_GPS on its steps (ideal) or when flags bit 1 (profile). Returns
    (bytes, sequence number after), or (a negative count, seq) when the encoder refuses a value (nothing is
    to be sent then)."""
    n_tx, s2 = 0, seq
    if mode == 0:
        n_tx, s2 = _encode_more(n_tx, s2, vec, tabs[0], consts[0], sysid, compid, tx)
        n_tx, s2 = _encode_more(n_tx, s2, vec, tabs[1], consts[1], sysid, compid, tx)
    else:
        n_tx, s2 = _encode_more(n_tx, s2, vec, tabs[2], consts[2], sysid, compid, tx)
        if flags & 1:
            n_tx, s2 = _encode_more(n_tx, s2, vec, tabs[3], consts[3], sysid, compid, tx)
        n_tx, s2 = _encode_more(n_tx, s2, vec, tabs[4], consts[4], sysid, compid, tx)
    if t_us % _HIL_STATE_PERIOD_US == 0:
        n_tx, s2 = _encode_more(n_tx, s2, hs, tabs[5], consts[5], sysid, compid, tx)
    if (mode == 0 and t_us % _HIL_GPS_PERIOD_US == 0) or (mode != 0 and flags & 2):
        n_tx, s2 = _encode_more(n_tx, s2, hg, tabs[6], consts[6], sysid, compid, tx)
    if n_tx < 0:
        return n_tx, seq
    return n_tx, s2


@jit
def integrate(controls, c0, t_us, dt_us, use_rk4, x, x_next, u, p, aux):
    """The answer's channels controls[c0:c0 + 6] held as the plant's inputs (sitl.wire._controls_into_inputs:
    float32 as on the wire, clipped, NaN commands 0), then one integrator step of x in place. Returns the
    number of non-finite or out-of-range channels."""
    c = (controls[c0], controls[c0 + 1], controls[c0 + 2], controls[c0 + 3], controls[c0 + 4],
         controls[c0 + 5])  # fmt: skip
    bad = wire._controls_into_inputs(c, u)
    if use_rk4:
        rk4_step(t_us * 1e-6, dt_us * 1e-6, x, u, p, x_next, aux)
    else:
        euler_step(t_us * 1e-6, dt_us * 1e-6, x, u, p, x_next, aux)
    x[:] = x_next
    return bad


@jit
def log_step(tlog_fd, log_buf, tx, n_tx, rx, hdr, k, ts):
    """The step's sim.tlog records in one write (protocol.tlog's writer, stamped now): the frames sent
    (tx[:n_tx]), then the k frames received (hdr rows: start, length in rx). Returns (records, failed)."""
    m = 0
    off = 0
    while off < n_tx:
        ln = wk.frame_length(tx, off)
        m = tl.put_record(log_buf, m, tx, off, ln)
        off += ln
    for j in range(k):
        m = tl.put_record(log_buf, m, rx, hdr[j, 4], hdr[j, 5])
    sc.clock_gettime(sc.CLOCK_REALTIME, ts.ctypes.data)
    return tl.stamp_and_write(tlog_fd, log_buf, m, ts[0] * 1000000 + ts[1] // 1000)


# ---- the driver: moves the steps' bytes on a TCP socket and calls the step ------------------------------------
@njit  # the GIL released: other threads (a peer in a test) run while it waits
def run_steps(n_max, sock_fd, tlog_fd, poll_ms, ws, slow_s,
              t_us, dt_us, use_rk4, x, x_next, u, p, xdot, aux, z_block, noisy, sp, vec,
              tabs, consts, seq, sysid, compid, tx, hs, hg, mode, pc, ms, zp,
              ans_tab, hdr, vals, act_id, heartbeat_id, t_slot, c_slot, rx, log_buf, istats, fstats):  # fmt: skip
    """Up to n_max lockstep steps from simulated time t_us (see the module docstring).

    x, u, p, xdot, aux: the plant's state, held inputs, parameters and scratch (x is advanced in place;
    x_next is scratch); z_block[i]: the standard-normal draws of the i-th step's sensor sample; zp[i]: the
    sensor profile's draws of the i-th step (mode, pc, ms: `sense`); tabs, consts: the encoders'; tx: the
    encoder's output buffer; rx: the receive buffer; log_buf: room for one step's tlog records.
    Returns (reason, steps done, noise rows used, sequence number after, bytes in tx, bytes sent of them,
    bytes in rx); the profile rows used are the steps sensed: steps done, one more when the step after them
    is pending, none more on ENCODE_REFUSED."""
    ts = np.zeros(2, np.int64)
    n_tx = 0
    r = 0  # noise rows used
    for i in range(n_max):
        t0 = sc.now_s(ts, sc.CLOCK_MONOTONIC)
        r0 = r
        r, flags = sense(t_us, x, u, p, xdot, aux, z_block, r, sp, noisy, vec, hs, hg, mode, pc, ms, zp, i)
        t_sense = sc.now_s(ts, sc.CLOCK_MONOTONIC)
        n_tx, seq_after = encode(t_us, mode, flags, vec, hs, hg, tabs, consts, seq, sysid, compid, tx)
        if n_tx < 0:
            return ENCODE_REFUSED, i, r0, seq, 0, 0, 0
        seq = seq_after
        t_enc = sc.now_s(ts, sc.CLOCK_MONOTONIC)
        sent = sc.send_all_or_some(sock_fd, tx, n_tx)
        t1 = sc.now_s(ts, sc.CLOCK_MONOTONIC)
        fstats[F_AT.io] += t1 - t_enc
        if sent != n_tx:
            istats[I_AT.bytes_out] += sent
            return PENDING_SEND, i, r, seq, n_tx, sent, 0
        istats[I_AT.bytes_out] += n_tx
        fstats[F_AT.sense] += t_sense - t0
        fstats[F_AT.encode] += t_enc - t_sense
        fstats[F_AT.sense_encode] += t1 - t0
        # the answer
        got = sc.recv_or_poll(sock_fd, rx, poll_ms, ws)
        t_rx = sc.now_s(ts, sc.CLOCK_MONOTONIC)
        fstats[F_AT.io] += t_rx - t1
        if got <= 0:  # no answer within the slice, an error, or the peer closed: Python's wait says which
            return PENDING_WAIT, i, r, seq, n_tx, n_tx, 0
        istats[I_AT.bytes_in] += got
        k = wk.parse_packed(rx, got, ans_tab, hdr, vals)
        if not answers_step(hdr, k, vals, act_id, t_slot, t_us):
            return PENDING_RX, i, r, seq, n_tx, n_tx, got
        istats[I_AT.frames_in] += k
        istats[I_AT.chunks] += 1
        for j in range(k - 1):
            istats[I_AT.other] += 1
            if hdr[j, 0] == heartbeat_id:
                istats[I_AT.heartbeats] += 1
        t_dec = sc.now_s(ts, sc.CLOCK_MONOTONIC)
        fstats[F_AT.decode] += t_dec - t_rx
        if tlog_fd >= 0:
            records, failed = log_step(tlog_fd, log_buf, tx, n_tx, rx, hdr, k, ts)
            istats[I_AT.tlog_records] += records
            istats[I_AT.tlog_errors] += failed
        t2 = sc.now_s(ts, sc.CLOCK_MONOTONIC)
        fstats[F_AT.tlog] += t2 - t_dec
        wait = t2 - t1
        fstats[F_AT.wait] += wait
        if wait > fstats[F_AT.longest_wait]:
            fstats[F_AT.longest_wait] = wait
            istats[I_AT.longest_wait_t_us] = t_us
        bad = integrate(vals, c_slot, t_us, dt_us, use_rk4, x, x_next, u, p, aux)
        t_us += dt_us
        t3 = sc.now_s(ts, sc.CLOCK_MONOTONIC)
        fstats[F_AT.physics] += t3 - t2
        if t3 - t0 - wait > slow_s:
            istats[I_AT.slow_steps] += 1
        if bad:
            istats[I_AT.bad_controls] += bad
            return BAD_CONTROLS, i + 1, r, seq, 0, 0, 0
        if not all_finite(x):
            return DIVERGED, i + 1, r, seq, 0, 0, 0
    return DONE, n_max, r, seq, 0, 0, 0


refresh_stale_caches(globals(), "lockstep_kernel")
