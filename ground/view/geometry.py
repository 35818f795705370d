"""Vehicle geometry for the view: the numbers that place the rotors, the arm and the contact plane, and the
arm's forward kinematics in the body frame.

Values come from the run's resolved simulator configuration (`sim_config.json` or `run.json` beside a log:
`rotors.arm_length_m`, `arm.link_length_m`, `arm.mount_b_m`, `contact.plane_point_w_m`,
`contact.plane_normal_w`, `ground.height_w_m`), else the defaults below (those of sitl/config/default.toml).

Arm convention (sitl/arm.py, spec section 4): body B = FLU, joint 1 at r_0 = mount_b_m; the direction of link i
in B is u_i = (sin s_i, 0, -cos s_i) with s_1 = q1, s_2 = q1 + q2, so q = (0, 0) hangs straight down and q1 > 0
swings the arm forward. Rotor order (spec section 3): 1 rear-left, 2 rear-right, 3 front-right, 4 front-left,
on the diagonals at arm_length_m from the centre.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass

import numpy as np

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Geometry:
    rotor_arm_m: float = 0.275
    link_length_m: tuple[float, float] = (0.20, 0.15)
    mount_b_m: tuple[float, float, float] = (0.0, 0.0, -0.05)
    plane_point_w_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    plane_normal_w: tuple[float, float, float] = (0.0, 0.0, 1.0)
    ground_height_w_m: float = 0.0

    def rotor_positions_b_m(self) -> np.ndarray:
        """(4, 3) rotor hub positions in B (FLU), m, in the spec's rotor order."""
        d = self.rotor_arm_m / np.sqrt(2.0)
        return np.array([[-d, d, 0.0], [-d, -d, 0.0], [d, -d, 0.0], [d, d, 0.0]])


def arm_points_b_m(q_rad: np.ndarray, geom: Geometry) -> np.ndarray:
    """Joint 1, joint 2 and the tip in B (FLU), m, for joint angles q_rad of shape (2,) or (n, 2):
    returns (3, 3) or (n, 3, 3)."""
    q = np.asarray(q_rad, dtype=np.float64)
    single = q.ndim == 1
    q = np.atleast_2d(q)
    L1, L2 = geom.link_length_m
    s1, s12 = q[:, 0], q[:, 0] + q[:, 1]
    r0 = np.broadcast_to(np.asarray(geom.mount_b_m, dtype=np.float64), (q.shape[0], 3))
    u1 = np.stack([np.sin(s1), np.zeros_like(s1), -np.cos(s1)], axis=1)
    u2 = np.stack([np.sin(s12), np.zeros_like(s12), -np.cos(s12)], axis=1)
    j2 = r0 + L1 * u1
    tip = j2 + L2 * u2
    out = np.stack([r0, j2, tip], axis=1)
    return out[0] if single else out


def _from_config(cfg: dict) -> Geometry:
    g = Geometry()
    try:
        cfg = cfg.get("config", cfg)  # sim_config.json: {"scenario", "seed", "config": {...}}
        rot, arm, con = cfg.get("rotors", {}), cfg.get("arm", {}), cfg.get("contact", {})
        gnd = cfg.get("ground", {})
        return Geometry(
            rotor_arm_m=float(rot.get("arm_length_m", g.rotor_arm_m)),
            link_length_m=tuple(float(x) for x in arm.get("link_length_m", g.link_length_m)),
            mount_b_m=tuple(float(x) for x in arm.get("mount_b_m", g.mount_b_m)),
            plane_point_w_m=tuple(float(x) for x in con.get("plane_point_w_m", g.plane_point_w_m)),
            plane_normal_w=tuple(float(x) for x in con.get("plane_normal_w", g.plane_normal_w)),
            ground_height_w_m=float(gnd.get("height_w_m", g.ground_height_w_m)),
        )
    except (TypeError, ValueError, AttributeError) as exc:
        log.warning("simulator configuration not understood (%s): default geometry", exc)
        return g


def geometry_for_log(tlog_path: str | os.PathLike) -> Geometry:
    """The geometry of the run a log belongs to (its folder's sim_config.json or run.json), else defaults."""
    d = os.path.dirname(os.path.abspath(tlog_path))
    for name, key in (("sim_config.json", None), ("run.json", "sim_config")):
        p = os.path.join(d, name)
        try:
            with open(p) as f:
                cfg = json.load(f)
        except (OSError, ValueError):
            continue
        if key is not None:
            cfg = cfg.get(key)
        if isinstance(cfg, dict) and cfg:
            return _from_config(cfg)
    return Geometry()
