"""Flight-stack parameters: definitions with metadata and a validating store.

Every gain and limit of the control laws is a parameter here; the defaults are the values of
paper-spec sections 6-10 (the spec's "chosen" values included). Names are MAVLink-legal (upper case letters,
digits and '_', at most 16 characters) and start with a module prefix:

    NTSM_  sliding-mode laws of the six axes (X, Y, Z, RL roll, PT pitch, YW yaw)
    DOB_   disturbance observers (enable bitmask and gains)
    MDL_   nominal design model known to the controller (mass, inertia, drag)
    POS_   position loop, Eq.14 and the attitude command filter, setpoint limits
    ATT_   attitude setpoint limits
    MIX_   rotor geometry and limits known to the allocator
    ADM_   admittance filter
    IK_    inverse kinematics
    ARM_   joint PID and joint limits

The control laws never read the store: the controller subscribes, marks its gains stale on a change and
rebuilds its typed gain objects at the next tick (flightstack.control.gains).

Other modules (commander, navigator, GCS) add their own definitions with :func:`register_params` before a
store is built (e.g. PX4 names such as MIS_TAKEOFF_ALT); the store's index order is the registration order,
stable across runs, as the MAVLink parameter protocol needs.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

from protocol.exitcodes import did_you_mean

log = logging.getLogger(__name__)

_NAME_RE = re.compile(r"^[A-Z][A-Z0-9_]{0,15}$")

Subscriber = Callable[[str, float], None]


@dataclass(frozen=True, slots=True)
class ParamDef:
    """One parameter. `type` is "float" or "int" (MAV_PARAM_TYPE_REAL32 / INT32 on the wire)."""

    name: str
    type: str
    default: float
    min: float
    max: float
    unit: str
    description: str
    below: str | None = None  # the name of a parameter this one must stay strictly below (cross-check)
    values: tuple[float, ...] = ()  # the only values accepted, when not empty (e.g. -1 or 1)

    def __post_init__(self) -> None:
        if not _NAME_RE.match(self.name):
            raise ValueError(f"parameter name {self.name!r} is not MAVLink-legal (A-Z0-9_, <= 16 chars)")
        if self.type not in ("float", "int"):
            raise ValueError(f"{self.name}: type must be 'float' or 'int', got {self.type!r}")
        for label, v in (("default", self.default), ("min", self.min), ("max", self.max)):
            if not math.isfinite(v):
                raise ValueError(f"{self.name}: {label} must be finite")
        if not self.min <= self.default <= self.max:
            raise ValueError(f"{self.name}: default {self.default} outside [{self.min}, {self.max}]")
        if self.type == "int" and (
            self.default != int(self.default) or self.min != int(self.min) or self.max != int(self.max)
        ):
            raise ValueError(f"{self.name}: int parameter with non-integer default/min/max")

    def check(self, value: float) -> str | None:
        """None if `value` is acceptable, else the reason it is not."""
        try:
            v = float(value)
        except (TypeError, ValueError):
            return f"{self.name}: value {value!r} is not a number"
        if not math.isfinite(v):
            return f"{self.name}: value {v} is not finite"
        if self.type == "int" and v != int(v):
            return f"{self.name}: value {v} is not an integer"
        if v < self.min or v > self.max:
            return f"{self.name}: value {v:g} outside [{self.min:g}, {self.max:g}] {self.unit}".rstrip()
        if self.values and v not in self.values:
            return f"{self.name}: value {v:g} is not one of {', '.join(f'{x:g}' for x in self.values)}"
        return None


def _f(name: str, default: float, lo: float, hi: float, unit: str, desc: str, **meta) -> ParamDef:
    return ParamDef(name, "float", float(default), float(lo), float(hi), unit, desc, **meta)


def _i(name: str, default: int, lo: int, hi: int, unit: str, desc: str, **meta) -> ParamDef:
    return ParamDef(name, "int", float(default), float(lo), float(hi), unit, desc, **meta)


#: Axis tags of the six NTSM/DOB axes, in the controller's axis order.
AXES = ("X", "Y", "Z", "RL", "PT", "YW")
_AXIS_WORDS = ("x position", "y position", "z position", "roll", "pitch", "yaw")
# spec section 10 (labels swapped as the spec explains): lambda_x,y,z = 5,1,1, eta = 10,5,5;
# lambda_phi,theta,psi = 5,10,10, eta = 10,20,20; alpha, beta, gamma = 1.3, 0.9, 0.8 on all axes.
_LAMBDA = (5.0, 1.0, 1.0, 5.0, 10.0, 10.0)
_ETA = (10.0, 5.0, 5.0, 10.0, 20.0, 20.0)


def _control_params() -> list[ParamDef]:
    p: list[ParamDef] = []
    for ax, word, lam, eta in zip(AXES, _AXIS_WORDS, _LAMBDA, _ETA, strict=True):
        unit = "m" if ax in ("X", "Y", "Z") else "rad"
        p += [
            _f(f"NTSM_{ax}_ALPHA", 1.3, 1.01, 1.99, "", f"NTSM {word}: surface exponent alpha (1<alpha<2)"),
            _f(f"NTSM_{ax}_BETA", 0.9, 1e-3, 100.0, "", f"NTSM {word}: surface gain beta"),
            _f(f"NTSM_{ax}_GAMMA", 0.8, 0.01, 0.99, "", f"NTSM {word}: reaching-law exponent gamma"),
            _f(f"NTSM_{ax}_LAM", lam, 0.0, 1000.0, "1/s", f"NTSM {word}: reaching-law linear gain lambda"),
            _f(f"NTSM_{ax}_ETA", eta, 0.0, 1000.0, "", f"NTSM {word}: reaching-law power gain eta"),
            _f(f"NTSM_{ax}_BL", 0.01, 1e-6, 1.0, unit, f"NTSM {word}: boundary layer Phi of the reaching law"),
        ]
    p.append(_i("DOB_EN", 63, 0, 63, "", "Observer enable bitmask: bit0 x, 1 y, 2 z, 3 roll, 4 pitch, 5 yaw"))
    for ax, word in zip(AXES, _AXIS_WORDS, strict=True):
        p.append(_f(f"DOB_{ax}_K", 10.0, 0.0, 500.0, "1/s", f"Disturbance observer gain K, {word} axis"))
    p += [
        _f(
            "MDL_MASS",
            2.4,
            0.1,
            20.0,
            "kg",
            "Nominal total mass m (estimated body + links) of the design model",
        ),
        _f("MDL_IXX", 0.13, 1e-4, 10.0, "kg m^2", "Nominal body inertia I_x"),
        _f("MDL_IYY", 0.13, 1e-4, 10.0, "kg m^2", "Nominal body inertia I_y"),
        _f("MDL_IZZ", 0.24, 1e-4, 10.0, "kg m^2", "Nominal body inertia I_z"),
        _f("MDL_KX", 0.25, 0.0, 10.0, "N s/m", "Nominal translational drag k_x (world velocity)"),
        _f("MDL_KY", 0.25, 0.0, 10.0, "N s/m", "Nominal translational drag k_y"),
        _f("MDL_KZ", 0.25, 0.0, 10.0, "N s/m", "Nominal translational drag k_z"),
        _f("MDL_KRL", 0.02, 0.0, 10.0, "N m s/rad", "Nominal rotational drag k_phi"),
        _f("MDL_KPT", 0.02, 0.0, 10.0, "N m s/rad", "Nominal rotational drag k_theta"),
        _f("MDL_KYW", 0.02, 0.0, 10.0, "N m s/rad", "Nominal rotational drag k_psi"),
        _f("MDL_G", 9.81, 9.0, 10.5, "m/s^2", "Gravity used by the design model"),
        _f("POS_TILT_MAX", 35.0, 1.0, 80.0, "deg", "Tilt limit of the thrust vector (Eq.14)"),
        _f("POS_UZ_MIN", 0.1, 0.0, 1.0, "", "Floor of u1z as a fraction of m g"),
        _f("POS_FILT_WF", 20.0, 1.0, 500.0, "rad/s", "Attitude command filter natural frequency w_f"),
        _f("POS_FILT_ZETA", 1.0, 0.1, 5.0, "", "Attitude command filter damping zeta"),
        # the rotors give about 34 rad/s^2 of roll or pitch at hover thrust (4.46 N m / 0.13 kg m^2), half of it
        # on both axes at once; the unbounded filter asks w_f^2 * step (issue 22). 25 rad/s^2 cuts the errors of
        # 3 m/s^2 acceleration reversals by 2-3x, but the position loop, which does not know the bound, can then
        # limit-cycle after large position steps (a reposition after contact: +-0.3 m), so it is off by default
        _f("POS_FILT_AMAX", 0.0, 0.0, 1000.0, "rad/s^2", "Attitude command filter acceleration bound (0: none)"),
        _f("POS_FILT_RMAX", 0.0, 0.0, 100.0, "rad/s", "Attitude command filter rate bound (0: none)"),
        _f("POS_SP_MAX", 10000.0, 1.0, 1e6, "m", "Largest accepted |position setpoint| component"),
        _f("POS_SP_VMAX", 20.0, 0.1, 100.0, "m/s", "Largest accepted |velocity setpoint| component"),
        _f("POS_SP_AMAX", 20.0, 0.1, 100.0, "m/s^2", "Largest accepted |acceleration setpoint| component"),
        _f("ATT_YR_MAX", 3.5, 0.01, 20.0, "rad/s", "Largest accepted |yaw-rate setpoint|"),
        _f(
            "MIX_D",
            0.275,
            0.01,
            5.0,
            "m",
            "Rotor distance from the centre (half the motor-to-motor diagonal)",
        ),
        _f("MIX_CF", 1.5e-5, 1e-8, 1e-2, "N/(rad/s)^2", "Rotor thrust coefficient c_f"),
        _f("MIX_CM", 2.5e-7, 1e-10, 1e-3, "N m/(rad/s)^2", "Rotor drag-torque coefficient c_M"),
        _f("MIX_W_MIN", 100.0, 0.0, 5000.0, "rad/s", "Lowest rotor speed command while armed", below="MIX_W_MAX"),
        _f("MIX_W_MAX", 1100.0, 1.0, 5000.0, "rad/s", "Highest rotor speed command"),
        _i("MIX_MODE", 1, 0, 1, "", "Saturation: 1 roll/pitch, then thrust, then yaw (PX4); 0 clip each rotor (spec)"),
        _f("ADM_MD", 1.0, 1e-3, 100.0, "kg", "Admittance virtual mass M_d"),
        _f("ADM_DD", 50.0, 0.0, 1e4, "N s/m", "Admittance damping D_d"),
        _f("ADM_KD", 0.0, 0.0, 1e5, "N/m", "Admittance stiffness K_d (0: integral force action)"),
        _f("ADM_DX_MAX", 0.2, 0.0, 1.0, "m", "Limit of the admittance offset |dx| (anti-windup)"),
        _f("ADM_F_MAX", 20.0, 0.0, 200.0, "N", "Largest accepted contact-force target"),
        _i("ADM_F_FF", 1, 0, 1, "", "1: feed the measured force on a contact plane forward (position law, observers)"),
        _f("IK_L1", 0.20, 0.01, 2.0, "m", "Link 1 length known to the IK"),
        _f("IK_L2", 0.15, 0.01, 2.0, "m", "Link 2 length known to the IK"),
        _f("IK_REACH", 0.98, 0.5, 1.0, "", "Reach clamp as a fraction of L1 + L2"),
        _i("IK_ELBOW", 1, -1, 1, "", "Elbow choice: +1 q2 in [0, pi] (spec), -1 q2 in [-pi, 0]", values=(-1.0, 1.0)),
        _f("IK_P_X", 0.25, -1.0, 1.0, "m", "Default contact tip target P, x_A (down)"),
        _f("IK_P_Y", 0.0, -1.0, 1.0, "m", "Default contact tip target P, y_A (forward)"),
        _f("ARM_KP", 1200.0, 0.0, 1e5, "1/s^2", "Joint PID proportional gain k_p"),
        _f("ARM_KI", 8000.0, 0.0, 1e6, "1/s^3", "Joint PID integral gain k_i"),
        _f("ARM_KD", 60.0, 0.0, 1e3, "1/s", "Joint PID derivative gain k_d"),
        _f("ARM_QDD_MAX", 300.0, 1.0, 300.0, "rad/s^2", "Joint acceleration command limit (wire scale 300)"),
        _i("ARM_FF_EN", 0, 0, 1, "", "1: add the joint acceleration setpoint as feed-forward (not in spec)"),
        _f("ARM_STOW_Q1", 1.5708, -3.1416, 3.1416, "rad", "Stow pose, joint 1 (link 1 forward)"),
        _f("ARM_STOW_Q2", 2.618, -3.1416, 3.1416, "rad", "Stow pose, joint 2 (folded back up)"),
        _f("ARM_Q1_MAX", 1.9, 0.1, 3.1416, "rad", "Largest accepted |joint 1 angle setpoint| (joint limit)"),
        _f("ARM_Q2_MAX", 2.7, 0.1, 3.1416, "rad", "Largest accepted |joint 2 angle setpoint| (joint limit)"),
        _f("ARM_QD_MAX", 10.0, 0.1, 100.0, "rad/s", "Largest accepted |joint rate setpoint|"),
    ]
    return p


_REGISTRY: list[ParamDef] = []
_REGISTRY_NAMES: set[str] = set()


def register_params(defs: Iterable[ParamDef]) -> None:
    """Add parameter definitions (e.g. another module's or PX4 names) to the table every new store holds.

    Registering a name twice with the identical definition is a no-op; a conflicting definition raises.
    """
    for d in defs:
        if d.name in _REGISTRY_NAMES:
            old = next(x for x in _REGISTRY if x.name == d.name)
            if old != d:
                raise ValueError(f"parameter {d.name} already registered with another definition")
            continue
        _REGISTRY.append(d)
        _REGISTRY_NAMES.add(d.name)


register_params(_control_params())


def all_param_defs() -> tuple[ParamDef, ...]:
    """Every registered definition in index order."""
    return tuple(_REGISTRY)


class ParamStore:
    """Validated parameter values with change notification.

    `set` returns None on success or a reason string; a rejected value leaves the old one in place.
    Iteration yields the definitions in index order (MAVLink param_index).
    """

    def __init__(self, defs: Iterable[ParamDef] | None = None) -> None:
        self._defs: tuple[ParamDef, ...] = tuple(defs) if defs is not None else all_param_defs()
        self._index = {d.name: i for i, d in enumerate(self._defs)}
        if len(self._index) != len(self._defs):
            raise ValueError("duplicate parameter names")
        self._values = [d.default for d in self._defs]
        self._subs: list[Subscriber] = []
        # the cross-parameter checks, from the definitions' metadata: (lower, upper) name pairs
        self._below = [(d.name, d.below) for d in self._defs if d.below is not None and d.below in self._index]

    # --- lookup -----------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._defs)

    def __iter__(self) -> Iterator[ParamDef]:
        return iter(self._defs)

    def __contains__(self, name: str) -> bool:
        return name in self._index

    def index(self, name: str) -> int:
        return self._index[name]

    def definition(self, name_or_index: str | int) -> ParamDef:
        if isinstance(name_or_index, int):
            return self._defs[name_or_index]
        return self._defs[self._index[name_or_index]]

    def get(self, name: str) -> float:
        """Current value (a float; int parameters hold integral floats). KeyError for unknown names."""
        return self._values[self._index[name]]

    def get_int(self, name: str) -> int:
        return int(self._values[self._index[name]])

    def items(self) -> Iterator[tuple[ParamDef, float]]:
        yield from zip(self._defs, self._values, strict=True)

    def as_dict(self) -> dict[str, float]:
        return {d.name: v for d, v in self.items()}

    # --- changes ----------------------------------------------------------------------------------
    def check(self, name: str, value: float) -> str | None:
        """None if `name = value` would be accepted (its own range and every cross-parameter validator)."""
        return self._check_all({name: value})

    def _check_all(self, values: dict[str, float]) -> str | None:
        for name, value in values.items():
            i = self._index.get(name)
            if i is None:
                return f"unknown parameter {name!r}{did_you_mean(str(name), self._index)}"
            reason = self._defs[i].check(value)
            if reason is not None:
                return reason
        for lo, hi in self._below:
            if lo in values or hi in values:
                a = float(values.get(lo, self.get(lo)))
                b = float(values.get(hi, self.get(hi)))
                if not a < b:
                    return f"{lo} ({a:g}) must be below {hi} ({b:g})"
        return None

    def set(self, name: str, value: float) -> str | None:
        """Set one value. Returns None when accepted, else the reason (value unchanged)."""
        return self.set_many({name: value})

    def set_many(self, values: dict[str, float]) -> str | None:
        """Set several values atomically: all are checked together first; nothing changes if one is rejected."""
        reason = self._check_all(values)
        if reason is not None:
            log.info("parameter set rejected: %s", reason)
            return reason
        changed = []
        for k, v in values.items():
            i = self._index[k]
            fv = float(v)
            if self._values[i] != fv:
                self._values[i] = fv
                changed.append((k, fv))
        for k, fv in changed:
            for cb in list(self._subs):
                cb(k, fv)
        return None

    def reset_defaults(self) -> None:
        self.set_many({d.name: d.default for d in self._defs})

    def subscribe(self, callback: Subscriber) -> Callable[[], None]:
        """Call `callback(name, value)` after every accepted change; returns an unsubscribe function."""
        self._subs.append(callback)

        def _unsubscribe() -> None:
            if callback in self._subs:
                self._subs.remove(callback)

        return _unsubscribe
