"""The plant state: a typed, frozen dataclass and its flat float64 vector (the only place that flattens).

Frames (spec 1): world W = NWU, body B = FLU; `quat_w_b` (w, x, y, z) rotates body vectors into W.
The vector layout is derived from the field shapes below; the `SL_*` slices and `I_*` start indices are
what the compiled dynamics kernel uses.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

# (field name, length), in vector order. Edit here only; everything below is derived.
_FIELDS: tuple[tuple[str, int], ...] = (
    ("pos_w_m", 3),  # body CoM position in W, m
    ("vel_w_m_s", 3),  # body CoM velocity in W, m/s
    ("quat_w_b", 4),  # unit quaternion (w, x, y, z), R_w_b
    ("omega_b_rad_s", 3),  # body angular rate in B, rad/s
    ("q_rad", 2),  # arm joint angles, rad
    ("qd_rad_s", 2),  # arm joint rates, rad/s
    ("rotor_omega_rad_s", 4),  # rotor speeds 1..4 (spec 3 order), rad/s
)


def _slices() -> dict[str, slice]:
    out, start = {}, 0
    for name, n in _FIELDS:
        out[name] = slice(start, start + n)
        start += n
    return out


SLICES: dict[str, slice] = _slices()
N_STATE: int = sum(n for _, n in _FIELDS)

SL_POS = SLICES["pos_w_m"]
SL_VEL = SLICES["vel_w_m_s"]
SL_QUAT = SLICES["quat_w_b"]
SL_OMEGA = SLICES["omega_b_rad_s"]
SL_Q = SLICES["q_rad"]
SL_QD = SLICES["qd_rad_s"]
SL_ROTOR = SLICES["rotor_omega_rad_s"]

# Start indices as plain ints (compile-time constants for numba).
I_POS: int = SL_POS.start
I_VEL: int = SL_VEL.start
I_QUAT: int = SL_QUAT.start
I_OMEGA: int = SL_OMEGA.start
I_Q: int = SL_Q.start
I_QD: int = SL_QD.start
I_ROTOR: int = SL_ROTOR.start


@dataclass(frozen=True)
class PlantState:
    """Full state of the simulated aerial manipulator (spec frames, SI units)."""

    pos_w_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vel_w_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat_w_b: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    omega_b_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    q_rad: tuple[float, float] = (0.0, 0.0)
    qd_rad_s: tuple[float, float] = (0.0, 0.0)
    rotor_omega_rad_s: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name, n in _FIELDS:
            v = getattr(self, name)
            if len(v) != n:
                raise ValueError(f"PlantState.{name} needs {n} values, got {len(v)}")
            if type(v) is not tuple or not all(type(e) is float for e in v):
                object.__setattr__(self, name, tuple(float(e) for e in v))

    def to_vector(self) -> np.ndarray:
        """Flat float64 vector of length N_STATE in the layout of `SLICES`."""
        x = np.empty(N_STATE)
        for name, _ in _FIELDS:
            x[SLICES[name]] = getattr(self, name)
        return x

    @classmethod
    def from_vector(cls, x: np.ndarray) -> PlantState:
        """Inverse of `to_vector`."""
        if len(x) != N_STATE:
            raise ValueError(f"state vector needs {N_STATE} values, got {len(x)}")
        xl = [float(e) for e in x]
        return cls(**{name: tuple(xl[SLICES[name]]) for name, _ in _FIELDS})

    def replace(self, **changes) -> PlantState:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)


assert [f.name for f in dataclasses.fields(PlantState)] == [n for n, _ in _FIELDS]
