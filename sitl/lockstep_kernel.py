"""The simulator's lockstep steps as one compiled loop: sense, encode, send, receive, parse, log, integrate.

`run_steps` does, for up to `n_max` steps, what `sitl.bridge.SimBridge` and `sitl.runner.LockstepRunner` do
step by step in Python (same kernels, same bits): the sensor frame (`_sensor_kernel.plant_frame_vector`),
with HIL_STATE_QUATERNION and HIL_GPS on the steps that send them (`sitl.hil_messages`, the fix from
`_sensor_kernel.gps_values`, one noise draw each, as the bridge's Python step takes them), their
encoding (`protocol.wirekernel.encode_packed`), one `send` on the sim link's TCP socket, `poll` and
`recv` of the answer, the answer checked and unpacked (`wirekernel.parse_packed`), every frame of both
directions written to sim.tlog in one `write` (8-byte big-endian Unix-microsecond stamp per record, as
`protocol.tlog.TlogWriter`), the inputs held (`sitl.wire._controls_into_inputs`) and one integrator step.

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
from protocol import wirekernel as wk
from protocol.jitcache import njit
from sitl import _sensor_kernel as sensor_kernel
from sitl import hil_messages, wire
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

# istats: counters the kernel adds to
I_FRAMES_IN, I_CHUNKS, I_OTHER, I_HEARTBEATS, I_BYTES_IN, I_BYTES_OUT = 0, 1, 2, 3, 4, 5
I_TLOG_RECORDS, I_TLOG_ERRORS, I_BAD_CONTROLS, I_SLOW_STEPS, I_LONGEST_WAIT_T_US = 6, 7, 8, 9, 10
N_ISTATS = 11
# fstats: wall seconds the kernel adds to (the runner's StepProfile fields)
F_SENSE, F_ENCODE, F_SENSE_ENCODE, F_WAIT, F_DECODE, F_TLOG, F_PHYSICS, F_LONGEST_WAIT, F_IO = range(9)
N_FSTATS = 9  # F_IO: inside the sim link's send, recv and poll calls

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
def _put_record(buf, k, data, start, length):
    """A tlog record (8 bytes for its stamp, filled by _stamp_and_write, then the frame) at buf[k:];
    returns the end."""
    for j in range(8):
        buf[k + j] = 0
    for j in range(length):
        buf[k + 8 + j] = data[start + j]
    return k + 8 + length


@jit
def _stamp_and_write(fd, buf, n, ts, istats):
    """Fill every record's stamp (now, Unix us, big-endian) and write buf[:n] to fd (short writes resumed)."""
    sc.clock_gettime(sc.CLOCK_REALTIME, ts.ctypes.data)
    us = ts[0] * 1000000 + ts[1] // 1000
    k = 0
    records = 0
    while k < n:
        for j in range(8):
            buf[k + j] = (us >> (8 * (7 - j))) & 0xFF
        ln = buf[k + 8 + 1] + 12  # unsigned MAVLink 2: header 10 + payload + crc 2
        k += 8 + ln
        records += 1
    done = 0
    while done < n:
        w = sc.write(fd, buf[done:].ctypes.data, n - done)
        if w <= 0:
            istats[I_TLOG_ERRORS] += 1
            return
        done += w
    istats[I_TLOG_RECORDS] += records


@njit  # the GIL released: other threads (a peer in a test) run while it waits
def run_steps(n_max, sock_fd, tlog_fd, poll_ms, ws, slow_s,
              t_us, dt_us, use_rk4, x, x_next, u, p, xdot, aux, z_block, noisy, sp, vec,
              enc_tab, enc_consts, seq, sysid, compid, tx, hs_tab, hs_consts, hs, gps_tab, gps_consts, hg,
              ans_tab, hdr, vals, act_id, heartbeat_id, t_slot, c_slot, rx, log_buf, istats, fstats):  # fmt: skip
    """Up to n_max lockstep steps from simulated time t_us (see the module docstring).

    x, u, p, xdot, aux: the plant's state, held inputs, parameters and scratch (x is advanced in place;
    x_next is scratch); z_block[i]: the standard-normal draws of the i-th step's sensor sample; tx: the
    encoder's output buffer; rx: the receive buffer; log_buf: room for one step's tlog records.
    Returns (reason, steps done, steps sensed (noise rows used), sequence number after, bytes in tx,
    bytes sent of them, bytes in rx)."""
    ts = np.zeros(2, np.int64)
    dt_s = dt_us * 1e-6
    n_tx = 0
    r = 0  # noise rows used
    for i in range(n_max):
        t0 = sc.now_s(ts, sc.CLOCK_MONOTONIC)
        r0 = r
        sensor_kernel.plant_frame_vector(t_us, x, u, p, xdot, aux, True, z_block[r], sp, noisy, True, vec)
        r += 1
        state_due = t_us % _HIL_STATE_PERIOD_US == 0
        gps_due = t_us % _HIL_GPS_PERIOD_US == 0
        if state_due:
            lat, lon, alt = sensor_kernel.gps_values(x, z_block[r], sp)
            r += 1
            hil_messages.hil_state_vector(vec, lat, lon, alt, hs)
        if gps_due:
            lat, lon, alt = sensor_kernel.gps_values(x, z_block[r], sp)
            r += 1
            hil_messages.hil_gps_vector(vec, lat, lon, alt, hg)
        t_sense = sc.now_s(ts, sc.CLOCK_MONOTONIC)
        n_tx, seq_after = wk.encode_packed(vec, enc_tab, enc_consts, seq, sysid, compid, tx)
        if n_tx >= 0 and state_due:
            n2, seq_after = wk.encode_packed(hs, hs_tab, hs_consts, seq_after, sysid, compid, tx[n_tx:])
            n_tx = n_tx + n2 if n2 >= 0 else n2
        if n_tx >= 0 and gps_due:
            n2, seq_after = wk.encode_packed(hg, gps_tab, gps_consts, seq_after, sysid, compid, tx[n_tx:])
            n_tx = n_tx + n2 if n2 >= 0 else n2
        if n_tx < 0:
            return ENCODE_REFUSED, i, r0, seq, 0, 0, 0
        seq = seq_after
        t_enc = sc.now_s(ts, sc.CLOCK_MONOTONIC)
        sent = sc.send_all_or_some(sock_fd, tx, n_tx)
        t1 = sc.now_s(ts, sc.CLOCK_MONOTONIC)
        fstats[F_IO] += t1 - t_enc
        if sent != n_tx:
            istats[I_BYTES_OUT] += sent
            return PENDING_SEND, i, r, seq, n_tx, sent, 0
        istats[I_BYTES_OUT] += n_tx
        fstats[F_SENSE] += t_sense - t0
        fstats[F_ENCODE] += t_enc - t_sense
        fstats[F_SENSE_ENCODE] += t1 - t0
        # the answer
        got = sc.recv_or_poll(sock_fd, rx, poll_ms, ws)
        t_rx = sc.now_s(ts, sc.CLOCK_MONOTONIC)
        fstats[F_IO] += t_rx - t1
        if got <= 0:  # no answer within the slice, an error, or the peer closed: Python's wait says which
            return PENDING_WAIT, i, r, seq, n_tx, n_tx, 0
        istats[I_BYTES_IN] += got
        k = wk.parse_packed(rx, got, ans_tab, hdr, vals)
        ok = k >= 1 and hdr[k - 1, 0] == act_id and vals[t_slot] == t_us
        for j in range(k - 1):
            if hdr[j, 0] == act_id:
                ok = False
        if not ok:
            return PENDING_RX, i, r, seq, n_tx, n_tx, got
        istats[I_FRAMES_IN] += k
        istats[I_CHUNKS] += 1
        for j in range(k - 1):
            istats[I_OTHER] += 1
            if hdr[j, 0] == heartbeat_id:
                istats[I_HEARTBEATS] += 1
        t_dec = sc.now_s(ts, sc.CLOCK_MONOTONIC)
        fstats[F_DECODE] += t_dec - t_rx
        if tlog_fd >= 0:
            m = 0
            off = 0
            while off < n_tx:
                ln = tx[off + 1] + 12
                m = _put_record(log_buf, m, tx, off, ln)
                off += ln
            for j in range(k):
                m = _put_record(log_buf, m, rx, hdr[j, 4], hdr[j, 5])
            _stamp_and_write(tlog_fd, log_buf, m, ts, istats)
        t2 = sc.now_s(ts, sc.CLOCK_MONOTONIC)
        fstats[F_TLOG] += t2 - t_dec
        wait = t2 - t1
        fstats[F_WAIT] += wait
        if wait > fstats[F_LONGEST_WAIT]:
            fstats[F_LONGEST_WAIT] = wait
            istats[I_LONGEST_WAIT_T_US] = t_us
        # the inputs, held over one step
        c = (vals[c_slot], vals[c_slot + 1], vals[c_slot + 2], vals[c_slot + 3], vals[c_slot + 4],
             vals[c_slot + 5])  # fmt: skip
        bad = wire._controls_into_inputs(c, u)
        if use_rk4:
            rk4_step(t_us * 1e-6, dt_s, x, u, p, x_next, aux)
        else:
            euler_step(t_us * 1e-6, dt_s, x, u, p, x_next, aux)
        x[:] = x_next
        t_us += dt_us
        t3 = sc.now_s(ts, sc.CLOCK_MONOTONIC)
        fstats[F_PHYSICS] += t3 - t2
        if t3 - t0 - wait > slow_s:
            istats[I_SLOW_STEPS] += 1
        if bad:
            istats[I_BAD_CONTROLS] += bad
            return BAD_CONTROLS, i + 1, r, seq, 0, 0, 0
        if not all_finite(x):
            return DIVERGED, i + 1, r, seq, 0, 0, 0
    return DONE, n_max, r, seq, 0, 0, 0


refresh_stale_caches(globals(), "lockstep_kernel")
