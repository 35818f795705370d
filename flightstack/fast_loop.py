"""The flight stack's compiled lockstep loop: the armed ticks between two service ticks in one call.

Between service ticks (flightstack.vehicle: nine ticks in ten) an armed tick whose setpoint is held, or
comes from a paper scenario's reference (flightstack.scenarios.trajectory_vector), needs no Python at all.
`run_ticks` takes those ticks one after the other on the sim link's TCP socket: `recv` (with `poll`) of
the sensor frame, the compiled parser (protocol.wirekernel.parse_sensor_packed), the one step
(flightstack.step.flight_step: measurement, laws, answer vector and its bytes; the same call the
scheduler's Python tick makes) and one `send` (protocol.syscalls), exactly what sim_link.SimLinkLoop does
for them in Python.

It stops and hands over to the Python loop where that loop takes over:
    HANDOFF_RX      received bytes that are not exactly one new sensor frame with a finite position
                    (a partial or broken frame, a duplicate): the loop's general path takes them
    TICK_FOR_PYTHON a tick that is not plain (a non-finite measurement, a rejected candidate, a value the
                    encoder refuses, a new contact-force target, the once-a-second FORCE_TARGET): its
                    step is done (answer vector and bytes), for the Python tick to conclude and send
                    (nothing of it is sent)
    WAIT            nothing within the poll slice, or the socket closed: the loop's recv says which
    SENT_PARTIAL    a plain tick whose answer went out only in part: the loop sends the rest
    FINISHED        the run's last step is answered
    DONE            n_max ticks done
    SERVICE_FRAME   n_max ticks done, and (then_frame) the next sensor frame received and parsed as the
                    plain ticks' are: the service tick's, for the Python loop to tick (nothing of it sent)
"""

from __future__ import annotations

import math

import numpy as np

from flightstack.control.records import MEAS, SETPOINT
from flightstack.link_rules import force_target_due_c, run_ends_c
from flightstack.scenarios import trajectory_vector
from flightstack.step import flight_step
from protocol import fastcodec
from protocol import syscalls as sc
from protocol import wirekernel as wk
from protocol.jitcache import njit, refresh_stale_caches

S = SETPOINT.at
_NM = MEAS.size

DONE, HANDOFF_RX, TICK_FOR_PYTHON, WAIT, SENT_PARTIAL, FINISHED, SERVICE_FRAME = range(7)

# istats: counters the kernel adds to
I_FRAMES, I_BYTES_IN, I_BYTES_OUT, I_SLOW, I_LONGEST_T_US = range(5)
N_ISTATS = 5
# fstats: wall seconds (F_IO: inside recv, poll and send)
F_DECODE, F_TICK, F_SEND, F_LONGEST, F_ENCODE, F_IO = range(6)
N_FSTATS = 6

_V_T = fastcodec.SENSOR_VECTOR_SLICES["time_usec"][0]
_V_POS = fastcodec.SENSOR_VECTOR_SLICES["pos_ned_m"][0]


@njit
def run_ticks(n_max, then_frame, fd, poll_ms, ws, last_t, end_us, force_sent, kind, slow_s,
              rx, stab, hdr, vals, fvec, vec_last,
              g, x, lim, cand, cur, out, out_last, held_mask, m_last, ans, etab, econsts, seq, sysid, compid, obuf,
              dob_mask, istats, fstats):  # fmt: skip
    """Up to n_max armed ticks without services (see the module docstring); then_frame: then receive the
    next frame too (SERVICE_FRAME).

    last_t: the last tick's time (us); end_us: the run's end (-1: none); force_sent: the contact-force
    target last sent (NaN: none yet); kind: the scenario's reference (flightstack.scenarios kinds) or -1
    for the held setpoint `cur`; g, x, lim, dob_mask: the scheduler's gains, controller state (advanced in
    place), setpoint limits and observer mask; cand: scratch for the reference's candidate; cur: the
    setpoint in force (updated in place when a candidate is accepted); out_last, held_mask: the output in
    force and its observer mask (-1: none; the held command of a non-finite measurement). After plain ticks,
    vec_last, out_last and m_last hold the last one's sensor vector, controller output and measurement.

    Returns (reason, plain ticks done, bytes in rx (HANDOFF_RX), last_t, seq, and for TICK_FOR_PYTHON or
    SENT_PARTIAL: answer bytes in obuf, the sequence number after them, finite, validation code, whether
    the candidate was new, the measurement vector, bytes sent (SENT_PARTIAL))."""
    ts = np.zeros(2, np.int64)
    m = np.zeros(_NM)
    done = 0
    for i in range(n_max + 1 if then_frame else n_max):
        t_io = sc.now_s(ts, sc.CLOCK_MONOTONIC)
        got = sc.recv_or_poll(fd, rx, poll_ms, ws)
        t0 = sc.now_s(ts, sc.CLOCK_MONOTONIC)
        fstats[F_IO] += t0 - t_io
        if got <= 0:
            return WAIT, done, 0, last_t, seq, 0, seq, True, 0, False, m, 0
        istats[I_BYTES_IN] += got
        k = wk.parse_sensor_packed(rx, got, stab, hdr, vals, fvec)
        if k < 0:
            return HANDOFF_RX, done, got, last_t, seq, 0, seq, True, 0, False, m, 0
        t = np.int64(fvec[_V_T])
        if t <= last_t or not (
            math.isfinite(fvec[_V_POS]) and math.isfinite(fvec[_V_POS + 1]) and math.isfinite(fvec[_V_POS + 2])
        ):
            return HANDOFF_RX, done, got, last_t, seq, 0, seq, True, 0, False, m, 0
        istats[I_FRAMES] += k
        t1 = sc.now_s(ts, sc.CLOCK_MONOTONIC)
        fstats[F_DECODE] += t1 - t0
        if i == n_max:  # the frame after the ticks (then_frame): fvec holds its vector
            return SERVICE_FRAME, done, got, last_t, seq, 0, seq, True, 0, False, m, 0
        new = kind >= 0
        if new:
            trajectory_vector(kind, t * 1e-6, cand)
        nb, m, finite, code, seq2 = flight_step(float(t), fvec, g, x, lim, cand if new else cur, cur, True, out,
                                                out_last, held_mask, dob_mask, ans, True, etab, econsts, seq, sysid,
                                                compid, obuf)  # fmt: skip
        t_enc = sc.now_s(ts, sc.CLOCK_MONOTONIC)
        accepted = new and code == 0
        force = cand[S.force_target_n] if accepted else cur[S.force_target_n]
        plain = finite and nb > 0 and (code == 0 or not new) and not force_target_due_c(force, force_sent, t)
        if not plain:
            return TICK_FOR_PYTHON, done, 0, last_t, seq, nb, seq2, finite, code, new, m, 0
        if accepted:
            cur[:] = cand
        t2 = sc.now_s(ts, sc.CLOCK_MONOTONIC)
        sent = sc.send_all_or_some(fd, obuf, nb)
        t3 = sc.now_s(ts, sc.CLOCK_MONOTONIC)
        istats[I_BYTES_OUT] += sent
        tick_s = t_enc - t1
        fstats[F_TICK] += tick_s
        fstats[F_ENCODE] += t2 - t_enc
        fstats[F_SEND] += t3 - t2
        fstats[F_IO] += t3 - t2
        if tick_s > fstats[F_LONGEST]:
            fstats[F_LONGEST] = tick_s
            istats[I_LONGEST_T_US] = t
        if tick_s > slow_s:
            istats[I_SLOW] += 1
        vec_last[:] = fvec
        out_last[:] = out
        held_mask = dob_mask
        m_last[:] = m
        done += 1
        last_t = t
        seq = seq2
        if sent < nb:
            return SENT_PARTIAL, done, 0, last_t, seq, nb, seq2, True, 0, new, m, sent
        if run_ends_c(t, end_us):
            return FINISHED, done, 0, last_t, seq, 0, seq, True, 0, new, m, 0
    return DONE, done, 0, last_t, seq, 0, seq, True, 0, False, m, 0


refresh_stale_caches(globals(), "fast_loop")
