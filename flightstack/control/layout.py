"""Flat float64 array layouts shared by the compiled control tick and its typed Python wrappers.

The one place that fixes which index holds what. Python code never indexes these arrays by literal numbers;
it uses these names (and the typed objects in flightstack.control.types / gains).
"""

from __future__ import annotations

# --- Measurement vector (NWU / FLU, SI) -------------------------------------------------------------------
M_POS = 0  # 3: p, world NWU, m
M_VEL = 3  # 3: v, world NWU, m/s
M_EUL = 6  # 3: phi, theta, psi, rad
M_EULD = 9  # 3: Euler rates W omega, rad/s
M_OMG = 12  # 3: body rates FLU, rad/s
M_Q = 15  # 2: joint angles, rad
M_QD = 17  # 2: joint rates, rad/s
M_FN = 19  # 1: measured normal contact force, N
NM = 20

# --- Setpoint vector (NWU) --------------------------------------------------------------------------------
S_POS = 0  # 3
S_VEL = 3  # 3
S_ACC = 6  # 3
S_YAW = 9
S_YAWR = 10
S_FD = 11  # force target, N
S_ARM = 12  # ArmMode as float
S_QT = 13  # 2 joint targets
S_QDT = 15  # 2
S_QDDT = 17  # 2
S_TIP = 19  # 2 tip target P in frame A (x_A down, y_A forward)
NS = 21

# --- Gains vector ------------------------------------------------------------------------------------------
G_NTSM = 0  # 6 axes x 6: alpha, beta, gamma, lambda, eta, boundary layer
NTSM_STRIDE = 6
G_DOB_EN = 36  # 6: 1.0 / 0.0 per axis
G_DOB_K = 42  # 6
G_MASS = 48
G_INER = 49  # 3: I_x, I_y, I_z
G_DRAG = 52  # 6: k_x, k_y, k_z, k_phi, k_theta, k_psi
G_G = 58
G_TAN_TILT = 59
G_UZ_MIN = 60  # fraction of m g
G_WF = 61
G_ZETA = 62
G_CF = 63
G_CM = 64
G_D = 65
G_WMIN = 66
G_WMAX = 67
G_MD = 68
G_DD = 69
G_KD = 70
G_DXMAX = 71
G_L1 = 72
G_L2 = 73
G_REACH = 74
G_ELBOW = 75
G_KP = 76
G_KI = 77
G_KDJ = 78
G_QDDMAX = 79
G_FF = 80
G_STOW = 81  # 2
G_TS = 83
G_WSCALE = 84  # 1 / ROTOR_OMEGA_MAX (wire scaling of controls[0..3])
G_QSCALE = 85  # 1 / JOINT_QDD_MAX (wire scaling of controls[4..5])
G_MIXMODE = 86  # allocator mode (0 spec clipping, 1 prioritised desaturation)
G_FILT_AMAX = 87  # command filter acceleration bound, rad/s^2 (0: none)
G_FILT_RMAX = 88  # command filter rate bound, rad/s (0: none)
NG = 89

# --- Controller state vector ------------------------------------------------------------------------------
X_L = 0  # 6: observer states L
X_INIT = 6  # 1.0 once the observers are initialised (L_0 = -K M y_dot_0)
X_FPHI = 7  # 2: command filter phi (xc, xc_dot)
X_FTH = 9  # 2: command filter theta
X_ADM = 11  # 2: admittance dx, dx_dot
X_PIDI = 13  # 2: joint PID integrals
NX = 15

# --- Output vector ------------------------------------------------------------------------------------------
O_W = 0  # 4: rotor speed commands, rad/s
O_QDD = 4  # 2: joint acceleration commands, rad/s^2
O_S = 6  # 6: sliding surfaces x, y, z (m), roll, pitch, yaw (rad)
O_E = 12  # 6: tracking errors e = r - y
O_DHAT = 18  # 6: observer estimates f_hat (N, world NWU) and tau_hat (N m), whether enabled or not
O_WRENCH = 24  # 4: applied u1 (N), u2, u3, u4 (N m, FLU) after rotor clipping
O_WRENCH_CMD = 28  # 4: commanded u1..u4 before clipping
O_U = 32  # 3: U = (u1x, u1y, u1z) after floor and tilt limit, N
O_ATT = 35  # 3: attitude reference phi_c, theta_c, psi_d, rad
O_ATTD = 38  # 3: its rate, rad/s
O_ATTRAW = 41  # 2: phi_d, theta_d before the command filter
O_SAT = 43  # saturation bits (see SAT_*)
O_ADM = 44  # 2: admittance offset dx (m, along x_A), dx_dot
O_QREF = 46  # 2: joint targets q_d, rad
O_QDREF = 48  # 2: joint target rates q_d_dot, rad/s
O_TIP = 50  # 2: IK tip target after the reach clamp, frame A, m
O_CTRL = 52  # 16: the sim link's normalised controls (rotors 0..1, joints -1..1, rest 0)
NO = 68

# saturation bits (O_SAT)
SAT_ROTOR0 = 0  # bits 0..3: rotor i clipped at either speed limit
SAT_ROTOR_MAX0 = 4  # bits 4..7: rotor i at its upper limit
SAT_TILT = 8
SAT_UZ_FLOOR = 9
SAT_JOINT0 = 10  # bits 10, 11: joint acceleration command clipped
SAT_REACH = 12
SAT_ADM = 13
SAT_STATE_RESET = 14  # a controller state was non-finite and has been reset (never expected)

# --- Setpoint limits vector (validation kernel) ---------------------------------------------------------
LIM_POS = 0
LIM_VEL = 1
LIM_ACC = 2
LIM_YAWR = 3
LIM_F = 4
LIM_Q = 5  # 2: joint 1, joint 2
LIM_QD = 7
LIM_QDD = 8
LIM_TIP = 9
NLIM = 10
