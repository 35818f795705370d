"""Reference trajectories of the paper's simulations (paper-spec section 10), keyed by scenario name.

Each scenario gives the setpoint as a function of simulated time and the parameter overrides that define
it. The initial plant state and the world (contact plane) belong to sitl/scenarios.py. "NTSM" variants are
the same scenarios with DOB_EN = 0.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from flightstack.control.types import ArmMode, Setpoint

SetpointFn = Callable[[float], Setpoint]


def _spiral(t: float) -> Setpoint:
    """Sim 1: x_d = sin 0.5t, y_d = cos 0.5t, z_d = t; arm held at q = (0, 0)."""
    s, c = math.sin(0.5 * t), math.cos(0.5 * t)
    return Setpoint(
        pos_w_m=(s, c, t),
        vel_w_m_s=(0.5 * c, -0.5 * s, 1.0),
        acc_w_m_s2=(-0.25 * s, -0.25 * c, 0.0),
        arm_mode=ArmMode.HOLD,
        q_target_rad=(0.0, 0.0),
    )


def _spiral_arm(t: float) -> Setpoint:
    """Sim 2: Sim 1 with q_d = (sin t, sin t) rad tracked by the joint PID."""
    s, c = math.sin(0.5 * t), math.cos(0.5 * t)
    sq, cq = math.sin(t), math.cos(t)
    return Setpoint(
        pos_w_m=(s, c, t),
        vel_w_m_s=(0.5 * c, -0.5 * s, 1.0),
        acc_w_m_s2=(-0.25 * s, -0.25 * c, 0.0),
        arm_mode=ArmMode.JOINT_TRAJ,
        q_target_rad=(sq, sq),
        qd_target_rad_s=(cq, cq),
        qdd_target_rad_s2=(-sq, -sq),
    )


def _contact_slide(t: float) -> Setpoint:
    """Sim 3: x_d = 0, y_d = cos 0.5t, z_d = 0, pressing F_d = 4 N at the tip target P = (0.25, 0) in A."""
    s, c = math.sin(0.5 * t), math.cos(0.5 * t)
    return Setpoint(
        pos_w_m=(0.0, c, 0.0),
        vel_w_m_s=(0.0, -0.5 * s, 0.0),
        acc_w_m_s2=(0.0, -0.25 * c, 0.0),
        force_target_n=4.0,
        arm_mode=ArmMode.CONTACT,
        tip_target_a_m=(0.25, 0.0),
    )


HOVER_ALT_M = 2.0
HOVER_CLIMB_S = 5.0


def _hover(t: float) -> Setpoint:
    """From the ground at home (sitl's "hover" start): a minimum-jerk climb from z = 0 to HOVER_ALT_M over
    HOVER_CLIMB_S, then hold; arm stowed. (A step of the position setpoint saturates the rotors.)"""
    tau = min(max(t / HOVER_CLIMB_S, 0.0), 1.0)
    h, T = HOVER_ALT_M, HOVER_CLIMB_S
    z = h * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    vz = h / T * (30 * tau**2 - 60 * tau**3 + 30 * tau**4)
    az = h / T**2 * (60 * tau - 180 * tau**2 + 120 * tau**3)
    return Setpoint(pos_w_m=(0.0, 0.0, z), vel_w_m_s=(0.0, 0.0, vz), acc_w_m_s2=(0.0, 0.0, az), arm_mode=ArmMode.STOW)


@dataclass(frozen=True)
class FlightScenario:
    name: str
    setpoint: SetpointFn  # t_s -> Setpoint
    duration_s: float
    params: dict[str, float] = field(default_factory=dict)  # overrides of the defaults
    description: str = ""

    def setpoint_at_us(self, t_us: int) -> Setpoint:
        return self.setpoint(t_us * 1e-6)


SCENARIOS: dict[str, FlightScenario] = {
    "hover": FlightScenario("hover", _hover, 20.0, {}, "take off from home, hover 2 m above it"),
    "paper-sim1": FlightScenario("paper-sim1", _spiral, 30.0, {}, "spec Sim 1: spiral, arm held"),
    "paper-sim2": FlightScenario("paper-sim2", _spiral_arm, 30.0, {}, "spec Sim 2: spiral, arm swinging"),
    "paper-sim3": FlightScenario("paper-sim3", _contact_slide, 30.0, {}, "spec Sim 3: slide along y, 4 N"),
}

#: Parameter overrides of the controller variants compared in the paper.
CONTROLLER_VARIANTS: dict[str, dict[str, float]] = {
    "NTSM": {"DOB_EN": 0},
    "NTSM+DOB": {"DOB_EN": 63},
}


def get_scenario(name: str) -> FlightScenario:
    try:
        return SCENARIOS[name]
    except KeyError:
        raise KeyError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}") from None
