"""The vehicle core: one object that runs one 1 kHz tick per sensor frame.

    on_sensor_frame(frame), every tick:
        scheduler.on_sensor_frame (estimator + NTSM/DOB controller) -> SimActuatorFrame
    and, on every SERVICE_EVERY_TICKS-th tick (100 Hz, the first tick one of them), around it:
        poll the GCS links (bounded) -> services (params, commands, missions, offboard, timesync)
        commander.update (landed state, auto-disarm, failsafes)  -> navigator.update -> Setpoint
        telemetry streams due at this simulated time, STATUSTEXTs, mission reports -> GCS links

The laws run at 1 kHz, the services at 100 Hz, as PX4 runs its rate and attitude loops faster than its
commander (whose loop runs every 10 ms, COMMANDER_MONITORING_INTERVAL), navigator and mavlink module: a
setpoint or command takes effect within 10 ms of simulated time, a stream runs at 100 Hz at most. The sim
link hands over the sensor vector (on_sensor_vector) instead of a frame: the same tick, without building the
frame object unless the services run; it runs the ticks without services in its compiled loop
(flightstack.fast_loop) and tells them here (note_vector_tick).

Simulated time (`frame.time_usec`) is the only clock for behaviour: streams, timeouts, failsafes and missions
run on it. The wall clock is read only for log stamps (tlog), the signing timestamp and SYSTEM_TIME's Unix
time origin. The process loop (flightstack/__main__.py, sim_link.py) owns the sockets of the sim link and
calls this object; nothing here blocks.
"""

from __future__ import annotations

import logging
import math
import os
import time

import numpy as np

import flightstack.px4_params  # noqa: F401  (registers the PX4 names before a store is built)
from flightstack.commander import Commander, FlightMode
from flightstack.gcs import commands as gcs_commands
from flightstack.gcs import streams
from flightstack.gcs.endpoint import GcsEndpoint, default_gcs_urls
from flightstack.gcs.missions_service import MissionService
from flightstack.gcs.offboard import Offboard
from flightstack.gcs.params_service import ParamService
from flightstack.navigator import Navigator, Scenario, nav_state_from_frame
from flightstack.params import ParamStore
from flightstack.scheduler import Scheduler
from flightstack.status import N_STATUS
from protocol import fastcodec, ids
from protocol.geodetic import LocalProjection
from protocol.mav import dialect
from protocol.simlink import SimActuatorFrame, SimSensorFrame

log = logging.getLogger(__name__)

M = dialect
DEFAULT_HOME = (47.397742, 8.545594, 488.0)  # PX4 SITL's default home (Zurich), lat deg, lon deg, alt m AMSL
MAX_MESSAGES_PER_TICK = 64
_V_T = fastcodec.SENSOR_VECTOR_SLICES["time_usec"][0]
SERVICE_EVERY_TICKS = 10  # GCS input, commander, navigator and GCS output: 100 Hz; the control laws: 1 kHz
# Wall time one poll may spend reading and handling GCS input (ArduPilot bounds GCS_MAVLINK::update_receive the
# same way): a flood costs the 1 kHz loop at most this per poll; what is left waits in the kernel's buffer,
# which drops the excess as a congested radio would. Messages already decoded wait in `_pending`.
GCS_INPUT_BUDGET_S = 150e-6


class VehicleApp:
    """Flight stack of one vehicle (sysid = instance + 1, compid 1).

    params: a ParamStore (None: defaults); gcs_urls: GCS link URLs (None: PX4's two UDP links of the
    instance; [] for none); scenario: a flightstack.scenarios name, armed and started at the first frame;
    log_dir: where gcs.tlog goes (None: no tlog); signing_key: 32-byte MAVLink 2 key (None: signing off);
    home: (lat deg, lon deg, alt m AMSL) of the local origin, the ground under the world origin;
    mission_file: a .plan or QGC WPL 110 file, validated here (ValueError), armed and started at t = 0;
    apply_scenario_params: set the scenario's parameter overrides into params here (False: the caller has set
    them, under the user's own values, as flightstack.__main__ does); speed: the run's speed factor (simulated s
    per wall s), by which the link-loss timeouts scale above real time (px4_params.link_loss_scale).
    """

    def __init__(
        self,
        params: ParamStore | None = None,
        gcs_urls: list[str] | None = None,
        instance: int = 0,
        scenario: str | None = None,
        log_dir: str | None = None,
        signing_key: bytes | None = None,
        home: tuple[float, float, float] = DEFAULT_HOME,
        scheduler: Scheduler | None = None,
        mission_file: str | None = None,
        apply_scenario_params: bool = True,
        speed: float = 1.0,
    ) -> None:
        self.params = params if params is not None else ParamStore()
        self.instance = instance
        self.sysid = ids.vehicle_sysid(instance)
        self.compid = ids.VEHICLE_COMPID
        if "MAV_SYS_ID" in self.params and self.params.get("MAV_SYS_ID") != self.sysid:
            self.params.set("MAV_SYS_ID", self.sysid)
        self.scheduler = scheduler if scheduler is not None else Scheduler(self.params)
        self.projection = LocalProjection(*home)
        self.navigator = Navigator(self.params, self.projection)
        self.offboard = Offboard(self.params, flightstack.px4_params.link_loss_scale(speed))
        self.commander = Commander(self.params, self.navigator, self.scheduler, self.offboard)
        self.commander.link_time_scale = self.offboard.time_scale
        self._frame: SimSensorFrame | None = None
        self._frame_vec = np.zeros(fastcodec.SENSOR_VECTOR_LEN)  # the last tick's, when it came as a vector
        self.now_us = 0
        self.ticks = 0
        self._unix_origin_us = int(time.time() * 1e6)
        self._scenario = None
        if scenario is not None:
            from flightstack.scenarios import get_scenario  # noqa: PLC0415

            self._scenario = get_scenario(scenario)
            if apply_scenario_params:
                self._scenario.apply_params(self.params)
        self._start_mission = False
        if mission_file is not None:
            from flightstack.mission_file import load_mission_items  # noqa: PLC0415

            self.navigator.mission = load_mission_items(mission_file, self.params)  # ValueError: bad file
            self._start_mission = True
        urls = default_gcs_urls(instance) if gcs_urls is None else list(gcs_urls)
        tlog = os.path.join(log_dir, "gcs.tlog") if log_dir else None
        if tlog is not None:
            try:
                os.makedirs(log_dir, exist_ok=True)
                open(tlog, "ab").close()  # noqa: SIM115 - only checks that gcs.tlog can be written
            except OSError as exc:
                log.error("cannot write %s: %s; flying without gcs.tlog", tlog, exc)
                tlog = None
        self.endpoint = GcsEndpoint(urls, self.sysid, self.compid, signing_key, tlog)
        self.streams = {id(lk): streams.StreamSet() for lk in self.endpoint.links}
        self.param_service = ParamService(self)
        self.missions = MissionService(self)
        self.commands = gcs_commands.CommandService(self)
        self._stream_cache: dict[int, object] = {}
        self._closed = False
        self.messages_in = 0
        self.messages_deferred = 0
        self._pending: list = []
        self._last_sp_reject: str | None = None
        self.faults: dict[str, int] = {}
        self._reported_mode: FlightMode | None = None  # the mode the last CURRENT_MODE told

    # --- process-loop interface --------------------------------------------------------------------
    @property
    def frame(self) -> SimSensorFrame | None:
        """The last tick's sensor frame (None before the first)."""
        if self._frame is None and self.ticks:
            self._frame = fastcodec.sensor_frame_from_vector(self._frame_vec)
        return self._frame

    @property
    def service_due(self) -> bool:
        """The next tick runs the services (GCS input and output, commander, navigator)."""
        return self.ticks % SERVICE_EVERY_TICKS == 0

    def on_sensor_vector(self, vec: np.ndarray) -> SimActuatorFrame:
        """One tick from a sensor vector (protocol.fastcodec layout, as the sim link's compiled parser leaves
        it; its time below 2**53): exactly on_sensor_frame of the frame it holds, without building the frame
        object unless the services run."""
        self.note_vector_tick(vec)
        return self._tick(None, vec)

    def note_vector_tick(self, vec: np.ndarray, n: int = 1) -> None:
        """The vehicle's part of n ticks, the last from sensor vector `vec`, whose scheduler ticks the caller
        runs (on_sensor_vector, or the sim link's compiled loop, flightstack.fast_loop, for ticks without
        services)."""
        self._frame = None
        self._frame_vec[:] = vec
        self.ticks += n
        self.now_us = int(vec[_V_T])

    def on_sensor_frame(self, frame: SimSensorFrame) -> SimActuatorFrame:
        """One tick at frame.time_usec (with the services when service_due). Never blocks; GCS input work is
        bounded per service tick."""
        self._frame = frame
        self.now_us = frame.time_usec
        self.ticks += 1
        return self._tick(frame, None)

    def _tick(self, frame: SimSensorFrame | None, vec: np.ndarray | None) -> SimActuatorFrame:
        """The tick counted by the caller: the services around it when it is a service tick (the first tick
        one of them), the scheduler's tick of the frame or the vector."""
        sched = self.scheduler
        service = (self.ticks - 1) % SERVICE_EVERY_TICKS == 0
        if not service:
            return sched.on_sensor_frame(frame) if vec is None else sched.on_sensor_vector(vec)
        s = nav_state_from_frame(self.frame)
        if self.ticks == 1:
            self.commander.s = s
            self.commander.sensors_ok = True
            # home at the first position (PX4 sets it once the estimate is valid, and again at arming)
            self.navigator.home_ned = (s.pos_w_m[0], -s.pos_w_m[1], -s.pos_w_m[2])
            if self._scenario is not None:
                self.commander.start_scenario(self._scenario)
            elif self._start_mission:  # --mission FILE: armed and started at t = 0
                result, reason = self.commander.request_arm()
                if result == 0:
                    result, reason = self.commander.set_mode(FlightMode.MISSION, "mission file")
                if result != 0:
                    self.text(2, f"Mission file not started: {reason}")
        try:
            self._handle_gcs_input()
        except Exception:  # noqa: BLE001 - a fault in a service must never stop the control tick
            self._fault("GCS input")
        try:
            self._guidance(s, sched)
        except Exception:  # noqa: BLE001 - the last accepted setpoint stays in force
            self._fault("commander/navigator")
        out = sched.on_sensor_frame(frame) if vec is None else sched.on_sensor_vector(vec)
        try:
            self.missions.update()
            self._send_reports()
            self._send_streams()
            self.endpoint.flush()
        except Exception:  # noqa: BLE001
            self._fault("GCS output")
        return out

    def _fault(self, where: str) -> None:
        """Log a fault outside the control path (first time with its traceback, then every 1000th)."""
        self.faults[where] = n = self.faults.get(where, 0) + 1
        if n == 1 or n % 1000 == 0:
            log.exception("fault in %s at t = %d us (%d so far); the control tick goes on", where, self.now_us, n)

    def _guidance(self, s, sched) -> None:
        self.commander.update(s)
        nav = self.navigator
        b = nav.behaviour
        if isinstance(b, Scenario):
            # a scenario's reference goes to the scheduler as its vector source, exactly as in the in-process
            # closed loop (scripts/closed_loop.py), so that both fly the same bits
            sched.setpoint_vector_source = b.scenario.vector_at_us
            if nav.setpoint_provider is None:
                nav.setpoint_provider = lambda: sched.setpoint
        else:
            sched.setpoint_vector_source = None
            sp = nav.update(s)
            if sp is not sched.setpoint:
                reason = sched.set_setpoint(sp)
                if reason is not None and reason != self._last_sp_reject:
                    self.text(4, f"Setpoint rejected: {reason}")
                self._last_sp_reject = reason

    def on_sim_link_lost(self, reason: str) -> None:
        """The process loop lost the simulator: tell the ground stations; the vehicle cannot fly on."""
        self.commander.on_sim_link_lost(reason)
        if self.scheduler.armed:
            self.scheduler.disarm()
        self._send_reports()
        self.send_now(M.MAVLINK_MSG_ID_HEARTBEAT)
        self.endpoint.flush()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.endpoint.close()

    # --- what the sim link carries back besides actuators -------------------------------------------
    def controller_status_vector(self) -> np.ndarray:
        """The tick's CONTROLLER_STATUS values (flightstack.status: XML field order, arrays flattened, wire
        frames, non-finite values as 0): the status part of the scheduler's answer vector, which the step
        computed; the sim link sends them with every answer. A view, read-only by convention: the next tick
        overwrites it."""
        return self.scheduler.answer[:N_STATUS]

    def controller_status_fields(self) -> tuple:
        """CONTROLLER_STATUS fields (time_usec, pos_ref, vel_ref, att_ref, sliding, dob_force, dob_torque,
        wrench, saturated, dob_enabled) of controller_status_vector, as the message constructor takes them."""
        v = self.controller_status_vector().tolist()
        return (self.now_us, v[1:4], v[4:7], v[7:10], v[10:16], v[16:19], v[19:22], v[22:26], int(v[26]), int(v[27]))

    def controller_status_message(self):
        return M.MAVLink_controller_status_message(*self.controller_status_fields())

    # --- helpers used by streams and services ------------------------------------------------------------
    def time_boot_ms(self) -> int:
        return (self.now_us // 1000) & 0xFFFFFFFF

    def unix_time_us(self) -> int:
        return self._unix_origin_us + self.now_us

    def battery(self) -> tuple[float, float]:
        frac = max(0.5, 1.0 - self.now_us * 1e-6 / streams.BAT_CAPACITY_S * 0.5)
        volt = streams.BAT_CELLS * (streams.BAT_EMPTY_V + (streams.BAT_FULL_V - streams.BAT_EMPTY_V) * frac)
        return volt, frac * 100.0

    def throttle_pct(self) -> float:
        out = self.scheduler.last_output
        if out is None or not self.commander.armed:
            return 0.0
        w = out.rotor_omega_cmd_rad_s
        return min(100.0, 100.0 * sum(w) / (4 * ids.ROTOR_OMEGA_MAX_RAD_S))

    def load_permille(self) -> float:
        return 0.0

    def endpoint_drop_count(self) -> int:
        return min(65535, sum(lk.stats.rx_bad_frames + lk.stats.rx_rejected_signing for lk in self.endpoint.links))

    def text(self, severity: int, msg: str) -> None:
        self.navigator.outbox.text(severity, msg)

    def send(self, msg, link=None) -> None:
        self.endpoint.send(msg, link)

    def send_now(self, msg_id: int, link=None, param2: float | None = None) -> bool:
        """Build and send one message by id (REQUEST_MESSAGE). False if we cannot produce it."""
        if msg_id == M.MAVLINK_MSG_ID_PARAM_VALUE:
            return False
        multi = streams.MULTI_BUILDERS.get(msg_id)
        if multi is not None:
            msgs = multi(self, int(param2 or 0))
            for msg in msgs:
                self.endpoint.send(msg, link)
            return bool(msgs)
        b = streams.BUILDERS.get(msg_id)
        if b is None:
            return False
        msg = b(self)
        if msg is None:
            return False
        self.endpoint.send(msg, link)
        return True

    # --- input -------------------------------------------------------------------------------------------------
    def _handle_gcs_input(self) -> None:
        deadline = time.perf_counter() + GCS_INPUT_BUDGET_S
        msgs = self._pending + self.endpoint.poll(deadline=deadline)
        self._pending = []
        if len(msgs) > MAX_MESSAGES_PER_TICK:
            self._pending = msgs[MAX_MESSAGES_PER_TICK:]
            msgs = msgs[:MAX_MESSAGES_PER_TICK]
        for k, (msg, link) in enumerate(msgs):
            if k and time.perf_counter() > deadline:  # the budget is spent: the rest waits for the next tick
                self._pending = msgs[k:] + self._pending
                break
            self.messages_in += 1
            try:
                self._dispatch(msg, link)
            except Exception:  # noqa: BLE001 - hostile input must never stop the control loop
                log.exception(
                    "GCS message %s from %d/%d raised; ignored",
                    msg.get_type(),
                    msg.get_srcSystem(),
                    msg.get_srcComponent(),
                )
        if self._pending:
            self.messages_deferred += len(self._pending)
            if len(self._pending) > 4 * MAX_MESSAGES_PER_TICK:  # a flood: drop the oldest rest
                self._pending = self._pending[-4 * MAX_MESSAGES_PER_TICK :]

    def _for_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        return ts in (0, self.sysid)

    def _dispatch(self, msg, link) -> None:
        t = msg.get_type()
        if t == "HEARTBEAT":
            if msg.type == M.MAV_TYPE_GCS:  # PX4 counts ground stations only for the data-link-loss failsafe
                self.commander.on_gcs_heartbeat(self.now_us)
            return
        if not self._for_us(msg):
            return
        tc = getattr(msg, "target_component", 0)
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            if tc not in (0, self.compid):
                return
            self.commands.handle(msg, link)
        elif t.startswith("PARAM_"):
            self.param_service.handle(msg, link)
        elif t.startswith("MISSION_"):
            self.missions.handle(msg, link)
        elif t in ("SET_POSITION_TARGET_LOCAL_NED", "SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_GLOBAL_INT"):
            self.offboard.handle(msg, self)
        elif t == "TIMESYNC":
            if msg.tc1 == 0:
                self.endpoint.send(M.MAVLink_timesync_message(self.now_us * 1000, msg.ts1), link)
        elif t == "FORCE_TARGET":
            f = msg.force
            if math.isfinite(f) and 0.0 <= f <= self.params.get("ADM_F_MAX"):
                self.navigator.force_target_n = f
                ct = self.navigator.contact_task()
                if ct is not None:
                    ct.force_n = f

    # --- output --------------------------------------------------------------------------------------------
    def _send_reports(self) -> None:
        ob = self.navigator.outbox
        for seq in ob.items_reached:
            self.endpoint.send(M.MAVLink_mission_item_reached_message(seq))
        ob.items_reached.clear()
        for sev, txt in ob.texts:
            raw = txt.encode("utf-8", "replace")
            if len(raw) <= 50:
                self.endpoint.send(M.MAVLink_statustext_message(sev, raw))
            else:  # PX4's chunking: same id, chunk_seq 0.., the last chunk shorter than 50 (NUL-terminated)
                self._text_id = (getattr(self, "_text_id", 0) % 65535) + 1
                chunks = [raw[i : i + 50] for i in range(0, len(raw), 50)]
                if len(chunks[-1]) == 50:
                    chunks.append(b"")
                for k, c in enumerate(chunks):
                    self.endpoint.send(M.MAVLink_statustext_message(sev, c, self._text_id, k))
        ob.texts.clear()
        if self.commander.mode is not self._reported_mode:  # the standard modes protocol: on every change
            self._reported_mode = self.commander.mode
            self.endpoint.send(streams.current_mode(self))
        if ob.mission_current_changed:
            ob.mission_current_changed = False
            m = self.missions.mission_current_msg()
            if m is not None:
                self.endpoint.send(m)

    def _send_streams(self) -> None:
        cache = self._stream_cache
        cache.clear()
        now = self.now_us
        for link in self.endpoint.links:
            ss = self.streams[id(link)]
            for mid in ss.due(now):
                msg = cache.get(mid)
                if msg is None:
                    b = streams.BUILDERS.get(mid)
                    if b is None:
                        continue
                    msg = b(self)
                    if msg is None:
                        continue
                    cache[mid] = msg
                self.endpoint.send(msg, link)
        self.param_service.update()

    @property
    def mode(self) -> FlightMode:
        return self.commander.mode
