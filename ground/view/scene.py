"""The 3-D scene and the side panel of the view (viser), drawn from one `track.Sample` at a time.

Scene (world NWU = viser's z-up world, metres): the body and its four rotors (front pair red, rear pair grey),
the arm's two links and joints, the tool tip, the contact plane, the measured tip force (red) and its target
(green) as arrows from the tip into the surface (the force the tool applies), the DOB force estimate (orange) at
the body, the actual trajectory (blue) and the reference (grey). Forces are drawn at FORCE_SCALE_M_PER_N. Side
panel: a status line (time, mode, arming, contact state, force), plots of the force against its target and of the
tracking errors.

The status line starts with `t = <seconds> s`; tests read it from the page.
"""

from __future__ import annotations

import contextlib
import logging
import sys
import threading

import numpy as np
import viser
from viser import uplot

from ground.view.geometry import Geometry, arm_points_b_m
from ground.view.track import Sample

log = logging.getLogger(__name__)

FORCE_SCALE_M_PER_N = 0.05
MIN_ARROW_N = 0.02  # shorter arrows are hidden
PLANE_SIZE_M = 1.6  # side of the square patch of the contact plane that is drawn (a large transparent plane
# is what costs most with software WebGL)
BLUE, GREY, RED, GREEN, ORANGE = (30, 90, 220), (120, 120, 120), (220, 30, 30), (20, 170, 60), (245, 140, 0)


def make_server(host: str, port: int, label: str) -> viser.ViserServer:
    """A viser server whose banner goes to stderr (stdout carries the commands' own `serving URL` line)."""
    with contextlib.redirect_stdout(sys.stderr):
        return viser.ViserServer(host=host, port=port, label=label, verbose=False)


def stop_server(server: viser.ViserServer) -> None:
    with contextlib.redirect_stdout(sys.stderr):
        server.stop()


def _segments(p: np.ndarray) -> np.ndarray:
    """(m, 3) polyline -> (m - 1, 2, 3) line segments (at least one, possibly of zero length)."""
    p = np.asarray(p, dtype=np.float32)
    if p.shape[0] < 2:
        p = np.repeat(p[:1] if p.shape[0] else np.zeros((1, 3), np.float32), 2, axis=0)
    return np.stack([p[:-1], p[1:]], axis=1)


def _quat_from_z(n: np.ndarray) -> tuple[float, float, float, float]:
    """wxyz of the rotation that takes +z onto the unit vector n."""
    z = np.array([0.0, 0.0, 1.0])
    n = n / max(np.linalg.norm(n), 1e-12)
    c = float(np.dot(z, n))
    if c < -0.999999:
        return (0.0, 1.0, 0.0, 0.0)
    axis = np.cross(z, n)
    w = 1.0 + c
    q = np.array([w, *axis])
    q /= np.linalg.norm(q)
    return tuple(float(x) for x in q)


def _quat_about_y(angle_rad: float) -> tuple[float, float, float, float]:
    return (float(np.cos(angle_rad / 2)), 0.0, float(np.sin(angle_rad / 2)), 0.0)


def _quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R(q) v for a unit quaternion (w, x, y, z); v of shape (..., 3)."""
    w, u = q[0], np.asarray(q[1:])
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


class Scene:
    """The scene nodes and panel widgets on one viser server. `show` may be called from any thread."""

    def __init__(self, server: viser.ViserServer, geom: Geometry, title: str) -> None:
        self.server = server
        self.geom = geom
        self._lock = threading.Lock()
        sc, gui = server.scene, server.gui
        sc.set_up_direction("+z")
        # no shadows and no environment map: with software WebGL (swiftshader) they cost seconds a frame and the
        # page stops following the vehicle; the default lights stay
        sc.configure_default_lights(enabled=True, cast_shadow=False)
        sc.configure_environment_map(None)
        sc.add_grid("/ground", width=20.0, height=20.0, plane="xy", cell_size=0.5, section_size=2.0,
                    position=(0.0, 0.0, geom.ground_height_w_m))
        self.place_plane(np.asarray(geom.plane_point_w_m, dtype=np.float64), PLANE_SIZE_M)
        self.vehicle = sc.add_frame("/vehicle", show_axes=True, axes_length=0.12, axes_radius=0.006)
        sc.add_box("/vehicle/body", color=(60, 60, 70), dimensions=(0.16, 0.16, 0.05))
        rotors = geom.rotor_positions_b_m()
        sc.add_line_segments(
            "/vehicle/booms", np.stack([np.zeros_like(rotors), rotors], axis=1).astype(np.float32), (40, 40, 40),
            thickness=0.015,
        )
        for i, r in enumerate(rotors):
            front = r[0] > 0
            sc.add_cylinder(
                f"/vehicle/rotor{i + 1}", radius=0.1, height=0.01, color=RED if front else GREY, opacity=0.8,
                position=(float(r[0]), float(r[1]), 0.03),
            )
        # the arm as a chain of frames (joint 1 at the mount, joint 2 at the end of link 1): a new pose only
        # moves two rotations, never rebuilds geometry (cheap for a software-rendered page)
        L1, L2 = geom.link_length_m
        self.j1 = sc.add_frame("/vehicle/j1", show_axes=False, position=tuple(geom.mount_b_m))
        sc.add_box("/vehicle/j1/link1", color=(230, 180, 30), dimensions=(0.02, 0.02, L1), position=(0.0, 0.0, -L1 / 2))
        sc.add_icosphere("/vehicle/j1/joint1", radius=0.02, color=(90, 90, 90))
        self.j2 = sc.add_frame("/vehicle/j1/j2", show_axes=False, position=(0.0, 0.0, -L1))
        sc.add_icosphere("/vehicle/j1/j2/joint2", radius=0.02, color=(90, 90, 90))
        sc.add_box("/vehicle/j1/j2/link2", color=(230, 180, 30), dimensions=(0.018, 0.018, L2),
                   position=(0.0, 0.0, -L2 / 2))
        sc.add_icosphere("/vehicle/j1/j2/tip", radius=0.025, color=(200, 0, 200), position=(0.0, 0.0, -L2))
        # arrows of unit length along +z, placed, turned and scaled to the force (transforms only)
        unit = np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]]], np.float32)
        self.f_meas = sc.add_arrows("/force_measured", unit, RED, shaft_radius=0.04, head_radius=0.1,
                                    head_length=0.2, visible=False)
        self.f_target = sc.add_arrows("/force_target", unit, GREEN, shaft_radius=0.025, head_radius=0.08,
                                      head_length=0.2, visible=False)
        self.f_dob = sc.add_arrows("/dob_force", unit, ORANGE, shaft_radius=0.04, head_radius=0.1,
                                   head_length=0.2, visible=False)
        self.trail = sc.add_line_segments("/trajectory/actual", _segments(np.zeros((2, 3))), BLUE, thickness=0.008)
        self.ref = sc.add_line_segments("/trajectory/reference", _segments(np.zeros((2, 3))), GREY, thickness=0.006)

        # panel order: title, status, then the replay controls (order 10-19, replay.py), legend, plots
        gui.add_markdown(f"**{title}**", order=0)
        self.status = gui.add_markdown("t = 0.000 s", order=1)
        self.legend = gui.add_markdown(
            "arrows: <span style='color:#dc1e1e'>tip force</span>, <span style='color:#14aa3c'>target</span>, "
            f"<span style='color:#f58c00'>DOB estimate</span> ({FORCE_SCALE_M_PER_N * 100:.0f} cm/N); lines: "
            "<span style='color:#1e5adc'>actual</span>, <span style='color:#787878'>reference</span>",
            order=20,
        )
        x_not_time = {"x": uplot.Scale(time=False, auto=True)}
        empty = (np.zeros(2), np.zeros(2), np.zeros(2))
        self.plot_force = gui.add_uplot(
            empty,
            (uplot.Series(label="t [s]"), uplot.Series(label="F [N]", stroke="red", width=1.5),
             uplot.Series(label="F target [N]", stroke="green", width=1.5, dash=(6.0, 4.0))),
            title="contact force vs target", aspect=1.8, scales=x_not_time, order=21,
        )
        self.plot_err = gui.add_uplot(
            (np.zeros(2),) * 4,
            (uplot.Series(label="t [s]"), uplot.Series(label="e_x [mm]", stroke="#1f77b4", width=1.2),
             uplot.Series(label="e_y [mm]", stroke="#ff7f0e", width=1.2),
             uplot.Series(label="e_z [mm]", stroke="#2ca02c", width=1.2)),
            title="tracking error ref - actual (NWU)", aspect=1.8, scales=x_not_time, order=22,
        )

    def place_plane(self, near_w_m: np.ndarray, size_m: float) -> None:
        """Draw the contact plane as a square patch of side size_m around the point of the plane nearest to
        near_w_m (world NWU, m), slightly transparent so that the force arrows below it show."""
        n = np.asarray(self.geom.plane_normal_w, dtype=np.float64)
        n = n / max(np.linalg.norm(n), 1e-12)
        p0 = np.asarray(self.geom.plane_point_w_m, dtype=np.float64)
        c = np.asarray(near_w_m, dtype=np.float64)
        c = c - np.dot(c - p0, n) * n - 0.002 * n
        self.server.scene.add_box("/contact_plane", color=(170, 200, 230), dimensions=(size_m, size_m, 0.004),
                                  opacity=0.45, position=tuple(c), wxyz=_quat_from_z(n))

    def frame_camera(self, center_w_m: np.ndarray, radius_m: float) -> None:
        """Point the initial camera of new clients at a region (centre and radius, world NWU, m)."""
        c = np.asarray(center_w_m, dtype=np.float64)
        r = max(radius_m, 0.6)
        cam = self.server.initial_camera
        # from the south, a little east and above: north is into the picture, west to the left; the point looked
        # at lies east of the region so that the region sits left of the side panel
        cam.position = tuple(c + np.array([-2.4 * r, -0.9 * r, 1.1 * r]))
        cam.look_at = tuple(c + np.array([0.0, -0.55 * r, 0.0]))

    def show(self, s: Sample) -> None:
        """Move the vehicle, the arm and the arrows to sample s and update the status line."""
        with self._lock, self.server.atomic():
            p = np.asarray(s.pos_w_m, dtype=np.float64)
            q = np.asarray(s.quat_w_b, dtype=np.float64)
            self.vehicle.position = tuple(p)
            self.vehicle.wxyz = tuple(q)
            # link i points along (sin s_i, 0, -cos s_i) in B: a turn of -s_i about +y from straight down
            self.j1.wxyz = _quat_about_y(-float(s.q_rad[0]))
            self.j2.wxyz = _quat_about_y(-float(s.q_rad[1]))
            pts = arm_points_b_m(s.q_rad, self.geom)
            tip_w = p + _quat_rotate(q, pts[2])
            # the force the tool applies to the surface (minus the environment's force on the tip), drawn from
            # the tip into the surface, where the arm does not hide it; the target likewise along -normal
            self._arrow(self.f_meas, tip_w, -np.asarray(s.force_tip_w_n))
            n = np.asarray(self.geom.plane_normal_w, dtype=np.float64)
            n = n / max(np.linalg.norm(n), 1e-12)
            self._arrow(self.f_target, tip_w, -s.force_target_n * n)
            self._arrow(self.f_dob, p, np.asarray(s.dob_force_w_n))
            self.status.content = (
                f"t = {s.t_s:.3f} s  \n"
                f"mode **{s.mode}**, {'**armed**' if s.armed else 'disarmed'}  \n"
                f"contact {s.contact_state}, {'in contact' if s.in_contact else 'free'}: "
                f"F = {s.normal_force_n:.2f} N (target {s.force_target_n:.2f} N)  \n"
                f"position N {p[0]:.3f}, W {p[1]:.3f}, U {p[2]:.3f} m"
            )

    @staticmethod
    def _arrow(handle, start: np.ndarray, f_n: np.ndarray) -> None:
        mag = float(np.linalg.norm(f_n))
        if not np.isfinite(mag) or mag < MIN_ARROW_N:
            if handle.visible:
                handle.visible = False
            return
        handle.position = tuple(float(x) for x in start)
        handle.wxyz = _quat_from_z(np.asarray(f_n, dtype=np.float64))
        handle.scale = FORCE_SCALE_M_PER_N * mag
        if not handle.visible:
            handle.visible = True

    def set_paths(self, actual_w_m: np.ndarray, reference_w_m: np.ndarray | None) -> None:
        with self._lock, self.server.atomic():
            self.trail.points = _segments(actual_w_m)
            if reference_w_m is not None:
                self.ref.points = _segments(reference_w_m)

    def set_plots(self, t_s: np.ndarray, force_n: np.ndarray, target_n: np.ndarray, err_w_m: np.ndarray) -> None:
        if t_s.size < 2:
            return
        with self._lock:
            self.plot_force.data = (t_s, force_n, target_n)
            e = 1000.0 * np.asarray(err_w_m)
            self.plot_err.data = (t_s, e[:, 0], e[:, 1], e[:, 2])
