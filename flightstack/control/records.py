"""The flight stack's records, each declared once (protocol.records): what one control step reads and writes.

    MEAS      measurement of one tick (flightstack.estimator), world NWU / body FLU
    SETPOINT  reference of one tick (flightstack.control.types.Setpoint), world NWU, arm frame A
    LIMITS    what a setpoint may ask (the scheduler's check before the laws see it)
    GAINS     every law's gains, one part per law (NTSM x 6 axes, observers, model, position, command
              filter, rotors, admittance, IK, joint PID, arm); each part is a record of its own, the law
              that reads it indexes it by that record's `.at`
    STATE     the controller's state between ticks (observers, filters, admittance, PID integrals)
    OUT       the controller's output of one tick (commands and status)

Kernels index a record's vector with `REC.at.field` (numba freezes the namedtuple into constants); Python
reads it through `REC.view(vec)`. Offsets, sizes and the typed views all derive from these declarations:
adding a field here is the whole change of the layout.
"""

from __future__ import annotations

from protocol.records import Field, Record, record

MEAS = record("Measurement", [
    ("pos_w_m", 3, "m", "world NWU", "position p"),
    ("vel_w_m_s", 3, "m/s", "world NWU", "velocity p_dot"),
    ("euler_rad", 3, "rad", "ZYX NWU/FLU", "phi, theta, psi"),
    ("euler_rate_rad_s", 3, "rad/s", "ZYX NWU/FLU", "Euler rates W(phi, theta) omega_B"),
    ("omega_b_rad_s", 3, "rad/s", "body FLU", "body rates"),
    ("q_rad", 2, "rad", "arm A", "joint angles"),
    ("qd_rad_s", 2, "rad/s", "arm A", "joint rates"),
    ("force_n", 1, "N", "", "measured normal contact force"),
])  # fmt: skip

SETPOINT = record("Setpoint", [
    ("pos_w_m", 3, "m", "world NWU"),
    ("vel_w_m_s", 3, "m/s", "world NWU"),
    ("acc_w_m_s2", 3, "m/s^2", "world NWU"),
    ("yaw_rad", 1, "rad", "about +z_W"),
    ("yaw_rate_rad_s", 1, "rad/s", "about +z_W"),
    ("force_target_n", 1, "N", "", "normal force to press on the surface, >= 0"),
    ("arm_mode", 1, "", "", "ArmMode as a float"),
    ("q_target_rad", 2, "rad", "arm A"),
    ("qd_target_rad_s", 2, "rad/s", "arm A"),
    ("qdd_target_rad_s2", 2, "rad/s^2", "arm A"),
    ("tip_target_a_m", 2, "m", "arm A", "contact tip target P (x_A down, y_A forward)"),
])  # fmt: skip

LIMITS = record("SetpointLimits", [
    ("pos_max_m", 1, "m", "", "|pos component| (POS_SP_MAX)"),
    ("vel_max_m_s", 1, "m/s", "", "|vel component| (POS_SP_VMAX)"),
    ("acc_max_m_s2", 1, "m/s^2", "", "|acc component| (POS_SP_AMAX)"),
    ("yaw_rate_max_rad_s", 1, "rad/s", "", "ATT_YR_MAX"),
    ("force_max_n", 1, "N", "", "ADM_F_MAX"),
    ("q_max_rad", 2, "rad", "", "per joint (ARM_Q1_MAX, ARM_Q2_MAX)"),
    ("qd_max_rad_s", 1, "rad/s", "", "ARM_QD_MAX"),
    ("qdd_max_rad_s2", 1, "rad/s^2", "", "ARM_QDD_MAX"),
    ("tip_max_m", 1, "m", "", "IK_L1 + IK_L2 + 0.5"),
])  # fmt: skip

# --- the gains, one record per law -----------------------------------------------------------------------
NTSM_GAINS = record("NtsmGains", [
    ("alpha", 1, "", "", "surface exponent, 1 < alpha < 2"),
    ("beta", 1, "", "", "surface gain, > 0"),
    ("gamma", 1, "", "", "reaching-law exponent, 0 < gamma < 1"),
    ("lam", 1, "1/s", "", "reaching-law linear gain"),
    ("eta", 1, "", "", "reaching-law power gain"),
    ("phi_bl", 1, "m or rad", "", "boundary layer Phi of the reaching law"),
])  # fmt: skip
DOB_GAINS = record("DobGains", [
    ("enabled", 6, "", "", "1.0 where the axis's estimate is used (x, y, z, roll, pitch, yaw)"),
    ("K", 6, "1/s", "", "observer gain of each axis"),
])  # fmt: skip
MODEL_GAINS = record("ModelGains", [
    ("mass_kg", 1, "kg", "", "nominal mass (body + links)"),
    ("inertia_kg_m2", 3, "kg m^2", "body FLU", "I_x, I_y, I_z"),
    ("drag_lin_n_s_m", 3, "N s/m", "world NWU", "k_x, k_y, k_z"),
    ("drag_rot_n_m_s", 3, "N m s", "ZYX", "k_phi, k_theta, k_psi"),
    ("g_m_s2", 1, "m/s^2", "", "gravity"),
])  # fmt: skip
POSITION_GAINS = record("PositionGains", [
    ("tan_tilt", 1, "", "", "tan of the tilt limit"),
    ("uz_min_frac", 1, "", "", "u1z floor, fraction of m g"),
])  # fmt: skip
FILTER_GAINS = record("CommandFilterGains", [
    ("wf", 1, "rad/s", "", "natural frequency"),
    ("zeta", 1, "", "", "damping"),
    ("acc_max", 1, "rad/s^2", "", "acceleration bound (0: none)"),
    ("rate_max", 1, "rad/s", "", "rate bound (0: none)"),
])  # fmt: skip
ROTOR_GAINS = record("RotorGains", [
    ("cf", 1, "N/(rad/s)^2", "", "thrust coefficient"),
    ("cm", 1, "N m/(rad/s)^2", "", "drag-torque coefficient"),
    ("d", 1, "m", "", "rotor distance from the centre"),
    ("w_min", 1, "rad/s", "", "lowest rotor speed"),
    ("w_max", 1, "rad/s", "", "highest rotor speed"),
    ("mode", 1, "", "", "0 spec clipping, 1 prioritised desaturation"),
])  # fmt: skip
ADMITTANCE_GAINS = record("AdmittanceGains", [
    ("Md", 1, "kg", "", "virtual mass"),
    ("Dd", 1, "N s/m", "", "virtual damping"),
    ("Kd", 1, "N/m", "", "virtual stiffness"),
    ("dx_max", 1, "m", "arm A x", "offset bound"),
])  # fmt: skip
IK_GAINS = record("IkGains", [
    ("L1", 1, "m", "", "link 1"),
    ("L2", 1, "m", "", "link 2"),
    ("reach", 1, "", "", "fraction of L1 + L2 the target is clamped to"),
    ("elbow", 1, "", "", "+1 or -1"),
])  # fmt: skip
PID_GAINS = record("JointPidGains", [
    ("kp", 1, "1/s^2"),
    ("ki", 1, "1/s^3"),
    ("kd", 1, "1/s"),
    ("qdd_max", 1, "rad/s^2", "", "output clip"),
    ("ff", 1, "", "", "1.0: add the target acceleration"),
])  # fmt: skip

N_AXES = 6  # x, y, z, roll, pitch, yaw


def _part(name: str, rec: Record, count: int = 1, doc: str = "") -> Field:
    return Field(name, rec.size * count, "", "", doc or (rec.name if count == 1 else f"{count} x {rec.name}"))


GAINS = Record("Gains", (
    _part("ntsm", NTSM_GAINS, N_AXES, "NtsmGains of axes x, y, z, roll, pitch, yaw"),
    _part("dob", DOB_GAINS),
    _part("model", MODEL_GAINS),
    _part("position", POSITION_GAINS),
    _part("cmd_filter", FILTER_GAINS),
    _part("rotors", ROTOR_GAINS),
    _part("admittance", ADMITTANCE_GAINS),
    _part("ik", IK_GAINS),
    _part("pid", PID_GAINS),
    Field("stow_rad", 2, "rad", "arm A", "stow pose of the joints"),
    Field("Ts", 1, "s", "", "control period (protocol.ids.SIM_STEP_US)"),
))  # fmt: skip

STATE = record("ControllerState", [
    ("dob_l", 6, "N or N m", "", "observer states L"),
    ("dob_init", 1, "", "", "1.0 once the observers are initialised (L_0 = -K M y_dot_0)"),
    ("filt_phi", 2, "rad, rad/s", "", "command filter of phi: xc, xc_dot"),
    ("filt_theta", 2, "rad, rad/s", "", "command filter of theta: xc, xc_dot"),
    ("adm", 2, "m, m/s", "arm A x", "admittance dx, dx_dot"),
    ("pid_int", 2, "rad s", "", "joint PID integrals"),
])  # fmt: skip

OUT = record("ControllerOutput", [
    ("rotor_omega_cmd_rad_s", 4, "rad/s", "", "rotor speed commands, rotor order of spec section 3"),
    ("joint_qdd_cmd_rad_s2", 2, "rad/s^2", "arm A", "joint acceleration commands"),
    ("sliding_surfaces", 6, "m, rad", "NWU / ZYX", "s of x, y, z, roll, pitch, yaw"),
    ("errors", 6, "m, rad", "NWU / ZYX", "tracking errors e = r - y"),
    ("dob_hat", 6, "N, N m", "world NWU / ZYX", "observer estimates f_hat, tau_hat, whether enabled or not"),
    ("wrench_applied", 4, "N, N m", "body FLU", "u1..u4 after rotor clipping"),
    ("wrench_cmd", 4, "N, N m", "body FLU", "u1..u4 before clipping"),
    ("thrust_vector_w_n", 3, "N", "world NWU", "U after the floor and the tilt limit"),
    ("attitude_ref_rad", 3, "rad", "ZYX NWU/FLU", "phi_c, theta_c, psi_d"),
    ("attitude_ref_rate_rad_s", 3, "rad/s", "ZYX NWU/FLU", "their rates"),
    ("attitude_raw_rad", 2, "rad", "ZYX NWU/FLU", "phi_d, theta_d before the command filter"),
    ("saturation_bits", 1, "", "", "SAT_* bits"),
    ("admittance_offset_m", 1, "m", "arm A x", "admittance offset dx"),
    ("admittance_rate_m_s", 1, "m/s", "arm A x", "its rate"),
    ("joint_target_rad", 2, "rad", "arm A", "joint targets q_d"),
    ("joint_target_rate_rad_s", 2, "rad/s", "arm A", "joint target rates"),
    ("tip_target_a_m", 2, "m", "arm A", "IK tip target after the reach clamp"),
])  # fmt: skip

# saturation bits (OUT.saturation_bits)
SAT_ROTOR0 = 0  # bits 0..3: rotor i clipped at either speed limit
SAT_ROTOR_MAX0 = 4  # bits 4..7: rotor i at its upper limit
SAT_TILT = 8
SAT_UZ_FLOOR = 9
SAT_JOINT0 = 10  # bits 10, 11: joint acceleration command clipped
SAT_REACH = 12
SAT_ADM = 13
SAT_STATE_RESET = 14  # a controller state was non-finite and has been reset (never expected)
