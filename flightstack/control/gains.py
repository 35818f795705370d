"""The gain record (control.records.GAINS) and the setpoint limits (LIMITS) from the parameter store.

One table, derived once from the declarations, says which record element each parameter feeds and how
(`SOURCES`: element offset, the parameters it reads, the conversion). A parameter set then reaches the law
in three hops: the store validates it from its metadata (flightstack.params), `apply_param` rewrites only
the elements that parameter feeds, the next tick's law reads them.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from flightstack.control.records import (
    ADMITTANCE_GAINS,
    DOB_GAINS,
    FILTER_GAINS,
    GAINS,
    IK_GAINS,
    LIMITS,
    MODEL_GAINS,
    NTSM_GAINS,
    PID_GAINS,
    POSITION_GAINS,
    ROTOR_GAINS,
)
from flightstack.params import AXES, ParamStore
from protocol.ids import SIM_STEP_US

TS_S = SIM_STEP_US / 1e6  # control period: the sim link's lockstep step (protocol.ids.SIM_STEP_US), s

# (element offset, parameters read, value of the element from those parameters' values)
Source = tuple[int, tuple[str, ...], Callable[..., float]]


def _same(v: float) -> float:
    return float(v)


def _part(base: int, rec, field: str, param: str, fn: Callable[..., float] = _same, k: int = 0) -> Source:
    return (base + rec.slices[field].start + k, (param,), fn)


def _gain_sources() -> list[Source]:
    G = GAINS.at  # noqa: N806
    s: list[Source] = []
    for i, a in enumerate(AXES):
        b = G.ntsm + NTSM_GAINS.size * i
        for f, p in (("alpha", "ALPHA"), ("beta", "BETA"), ("gamma", "GAMMA"), ("lam", "LAM"), ("eta", "ETA"),
                     ("phi_bl", "BL")):  # fmt: skip
            s.append(_part(b, NTSM_GAINS, f, f"NTSM_{a}_{p}"))
        s.append(_part(G.dob, DOB_GAINS, "enabled", "DOB_EN", lambda v, i=i: 1.0 if int(v) >> i & 1 else 0.0, i))
        s.append(_part(G.dob, DOB_GAINS, "K", f"DOB_{a}_K", k=i))
    m = G.model
    s.append(_part(m, MODEL_GAINS, "mass_kg", "MDL_MASS"))
    for k, p in enumerate(("MDL_IXX", "MDL_IYY", "MDL_IZZ")):
        s.append(_part(m, MODEL_GAINS, "inertia_kg_m2", p, k=k))
    for k, p in enumerate(("MDL_KX", "MDL_KY", "MDL_KZ")):
        s.append(_part(m, MODEL_GAINS, "drag_lin_n_s_m", p, k=k))
    for k, p in enumerate(("MDL_KRL", "MDL_KPT", "MDL_KYW")):
        s.append(_part(m, MODEL_GAINS, "drag_rot_n_m_s", p, k=k))
    s.append(_part(m, MODEL_GAINS, "g_m_s2", "MDL_G"))
    s.append(_part(G.position, POSITION_GAINS, "tan_tilt", "POS_TILT_MAX", lambda v: math.tan(math.radians(v))))
    s.append(_part(G.position, POSITION_GAINS, "uz_min_frac", "POS_UZ_MIN"))
    for f, p in (("wf", "POS_FILT_WF"), ("zeta", "POS_FILT_ZETA"), ("acc_max", "POS_FILT_AMAX"),
                 ("rate_max", "POS_FILT_RMAX")):  # fmt: skip
        s.append(_part(G.cmd_filter, FILTER_GAINS, f, p))
    for f, p in (("cf", "MIX_CF"), ("cm", "MIX_CM"), ("d", "MIX_D"), ("w_min", "MIX_W_MIN"), ("w_max", "MIX_W_MAX"),
                 ("mode", "MIX_MODE")):  # fmt: skip
        s.append(_part(G.rotors, ROTOR_GAINS, f, p))
    for f, p in (("Md", "ADM_MD"), ("Dd", "ADM_DD"), ("Kd", "ADM_KD"), ("dx_max", "ADM_DX_MAX"), ("f_ff", "ADM_F_FF")):
        s.append(_part(G.admittance, ADMITTANCE_GAINS, f, p))
    for f, p in (("L1", "IK_L1"), ("L2", "IK_L2"), ("reach", "IK_REACH"), ("elbow", "IK_ELBOW")):
        s.append(_part(G.ik, IK_GAINS, f, p))
    for f, p in (("kp", "ARM_KP"), ("ki", "ARM_KI"), ("kd", "ARM_KD"), ("qdd_max", "ARM_QDD_MAX"),
                 ("ff", "ARM_FF_EN")):  # fmt: skip
        s.append(_part(G.pid, PID_GAINS, f, p, (lambda v: 1.0 if int(v) else 0.0) if f == "ff" else _same))
    s.append((G.stow_rad, ("ARM_STOW_Q1",), _same))
    s.append((G.stow_rad + 1, ("ARM_STOW_Q2",), _same))
    s.append((G.Ts, (), lambda: TS_S))
    return s


def _limit_sources() -> list[Source]:
    A = LIMITS.at  # noqa: N806
    s: list[Source] = [(A.pos_max_m, ("POS_SP_MAX",), _same), (A.vel_max_m_s, ("POS_SP_VMAX",), _same),
                       (A.acc_max_m_s2, ("POS_SP_AMAX",), _same), (A.yaw_rate_max_rad_s, ("ATT_YR_MAX",), _same),
                       (A.force_max_n, ("ADM_F_MAX",), _same), (A.q_max_rad, ("ARM_Q1_MAX",), _same),
                       (A.q_max_rad + 1, ("ARM_Q2_MAX",), _same), (A.qd_max_rad_s, ("ARM_QD_MAX",), _same),
                       (A.qdd_max_rad_s2, ("ARM_QDD_MAX",), _same),
                       (A.tip_max_m, ("IK_L1", "IK_L2"), lambda a, b: a + b + 0.5)]  # fmt: skip
    return s


class RecordSource:
    """A record's vector filled from the store, and the table of which parameter feeds which elements."""

    def __init__(self, rec, sources: list[Source]) -> None:
        self.rec = rec
        self.sources = sources
        covered = sorted(i for i, _, _ in sources)
        if covered != list(range(rec.size)):
            raise AssertionError(f"{rec.name}: elements without a source or with two: {covered}")
        self.by_param: dict[str, list[Source]] = {}
        for src in sources:
            for p in src[1]:
                self.by_param.setdefault(p, []).append(src)

    def vector(self, p: ParamStore) -> np.ndarray:
        """The whole record from the store."""
        v = self.rec.zeros()
        for i, names, fn in self.sources:
            v[i] = fn(*(p.get(n) for n in names))
        return v

    def apply(self, v: np.ndarray, p: ParamStore, name: str) -> bool:
        """Rewrite in `v` only the elements that parameter `name` feeds; False if it feeds none."""
        srcs = self.by_param.get(name)
        if not srcs:
            return False
        for i, names, fn in srcs:
            v[i] = fn(*(p.get(n) for n in names))
        return True

    def offset_of(self, param: str) -> int:
        """The (first) element parameter `param` feeds."""
        return self.by_param[param][0][0]


GAIN_SOURCES = RecordSource(GAINS, _gain_sources())
LIMIT_SOURCES = RecordSource(LIMITS, _limit_sources())


def gains_vector(p: ParamStore) -> np.ndarray:
    """The gain record (GAINS) from the store."""
    return GAIN_SOURCES.vector(p)


def limits_vector(p: ParamStore) -> np.ndarray:
    """The setpoint limits (LIMITS) from the store."""
    return LIMIT_SOURCES.vector(p)


def dob_mask(g: np.ndarray) -> int:
    """The observer enable bits (bit i: axis i) of a gain vector."""
    e = g[GAINS.at.dob + DOB_GAINS.at.enabled :]
    return sum(1 << i for i in range(6) if e[i] != 0.0)
