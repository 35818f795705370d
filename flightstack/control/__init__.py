"""Flight control laws of paper-spec sections 6-9, in the order one 1 kHz tick runs them (section 10).

    types.py       Setpoint (navigator -> controller), ArmMode, SetpointLimits + validation, ControllerOutput
    gains.py       typed gain objects built from the ParamStore (ControllerGains), flattened for the kernel
    dob.py         disturbance observers, all six axes (section 7)
    ntsm.py        non-singular terminal sliding surface and reaching law (section 6)
    position.py    translational NTSM forces, Eq.14 with floor and tilt limit, attitude command filter (8)
    attitude.py    attitude NTSM torques (6)
    allocator.py   X-quad mixer inverse with clipping: the only code that knows the rotor geometry (3)
    admittance.py  admittance filter of the contact force (9)
    ik.py          2R inverse kinematics, elbow choice, reach clamp (9)
    joint_pid.py   joint PID with limits and anti-windup (9)
    controller.py  the composed tick (control_tick, compiled) and its typed wrapper Controller
    layout.py      index layout of the flat vectors the compiled tick works on
    _jit.py        numba njit(cache=True) and the stale-cache guard

Each law is one pure kernel (numba-compiled; plain Python under NUMBA_DISABLE_JIT=1) wrapped by a small
class with `reset()` / `update(...)` for use and tests on its own; the controller's tick calls the same
kernels. No I/O, no clock, no parameter-store reads inside the laws.
"""
