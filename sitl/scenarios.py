"""Initial states and world set-up per scenario (design.md 6, spec 10).

- `default`, `hover`: disarmed on the ground at home (resting on the gear), arm stowed, rotors stopped.
- `paper-sim1`, `paper-sim2`: spec 10 initial state: p = (0, 1, 0) NWU, v = 0, level, rotors at the TRUE
  plant's hover speed, arm at q = (0, 0); ground far below (z = -100 m); contact plane disabled.
- `paper-sim3`: as above with the arm at IK of P = (0.25, 0) m in A, q = (-0.6435, 1.5708) rad, and the
  contact plane (floor, normal +z_W) 10 mm below the tip.
"""

from __future__ import annotations

import math

from sitl.arm import kinematics
from sitl.params import SimConfig
from sitl.state import PlantState

SCENARIOS = ("default", "hover", "paper-sim1", "paper-sim2", "paper-sim3")
PAPER_START_POS_W_M = (0.0, 1.0, 0.0)
PAPER_GROUND_Z_W_M = -100.0
SIM3_TIP_TARGET_A_M = (0.25, 0.0)  # P = (down, forward) in frame A
SIM3_PLANE_GAP_M = 0.010


def total_mass_kg(cfg: SimConfig) -> float:
    """True mass of body + links, kg."""
    return cfg.body.mass_kg + sum(cfg.arm.link_mass_kg)


def hover_rotor_omega(cfg: SimConfig) -> float:
    """Rotor speed (rad/s) at which the four rotors carry the TRUE total weight: sqrt(M g / (4 c_f))."""
    return math.sqrt(total_mass_kg(cfg) * cfg.world.gravity_m_s2 / (4.0 * cfg.rotors.thrust_coeff_n_s2))


def arm_ik(cfg: SimConfig, n_down_m: float, n_fwd_m: float) -> tuple[float, float]:
    """Joint angles (rad) placing the tip at (n_down, n_fwd) in frame A, elbow "+" (spec 9)."""
    L1, L2 = cfg.arm.link_length_m
    c2 = (n_down_m**2 + n_fwd_m**2 - L1**2 - L2**2) / (2.0 * L1 * L2)
    c2 = max(-1.0, min(1.0, c2))
    q2 = math.atan2(math.sqrt(1.0 - c2 * c2), c2)
    q1 = math.atan2(n_fwd_m, n_down_m) - math.atan2(L2 * math.sin(q2), L1 + L2 * math.cos(q2))
    return q1, q2


def tip_b_m(cfg: SimConfig, q: tuple[float, float]) -> tuple[float, float, float]:
    """Tip position in B (m) for joint angles q (spec 4 FK, from the plant's own kinematics)."""
    a = cfg.arm
    arm = (*a.link_length_m, *a.link_mass_kg, *a.mount_b_m)
    r_tip = kinematics(float(q[0]), float(q[1]), 0.0, 0.0, 0.0, 0.0, arm)[2]
    return (float(r_tip[0]), float(r_tip[1]), float(r_tip[2]))


def resting_height_m(cfg: SimConfig) -> float:
    """Body CoM height (W z, m) at which the level vehicle rests on its gear (static spring deflection)."""
    g = cfg.ground
    defl = total_mass_kg(cfg) * cfg.world.gravity_m_s2 / (4.0 * g.stiffness_n_m) if g.stiffness_n_m > 0 else 0.0
    return g.height_w_m + g.gear_height_m - defl


def setup(name: str, cfg: SimConfig) -> tuple[SimConfig, PlantState]:
    """(adjusted config, initial state) for scenario `name`; raises ValueError for an unknown name."""
    if name in ("default", "hover"):
        state = PlantState(
            pos_w_m=(0.0, 0.0, resting_height_m(cfg)),
            q_rad=cfg.arm.stowed_q_rad,
        )
        return cfg, state
    if name in ("paper-sim1", "paper-sim2", "paper-sim3"):
        w = hover_rotor_omega(cfg)
        q = (0.0, 0.0)
        contact = {"enabled": False}
        if name == "paper-sim3":
            q = arm_ik(cfg, *SIM3_TIP_TARGET_A_M)
            tip_z = PAPER_START_POS_W_M[2] + tip_b_m(cfg, q)[2]
            contact = {
                "enabled": True,
                "plane_point_w_m": [0.0, 0.0, tip_z - SIM3_PLANE_GAP_M],
                "plane_normal_w": [0.0, 0.0, 1.0],
            }
        cfg2 = cfg.replace(ground={"height_w_m": PAPER_GROUND_Z_W_M}, contact=contact)
        state = PlantState(pos_w_m=PAPER_START_POS_W_M, q_rad=q, rotor_omega_rad_s=(w, w, w, w))
        return cfg2, state
    raise ValueError(f"unknown scenario '{name}', expected one of {', '.join(SCENARIOS)}")
