"""The system's one geodetic projection (protocol/geodetic.py): what the simulator sends as HIL_GPS and what
the flight stack reports as GLOBAL_POSITION_INT for the same position agree, 100 m from home; the projection
against an independent WGS-84 reference; the ground CLI's goto uses it too."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.gcs import streams
from flightstack.params import ParamStore
from flightstack.vehicle import VehicleApp
from ground import commands
from protocol import codec, fastcodec, geodetic
from protocol.mav import dialect
from sitl import hil_messages, wire
from sitl.params import load_sim_config
from sitl.plant import Plant
from sitl.state import PlantState

INST = 141  # (no sockets: the instance only names the system id)
HOME = (47.397742, 8.545594, 488.0)


def test_the_earth_radius_is_wgs84_and_the_projection_round_trips():
    assert geodetic.EARTH_RADIUS_M == 6_378_137.0
    pr = geodetic.LocalProjection(*HOME)
    ned = (70.71, -70.71, -12.5)
    lat, lon, alt = pr.to_global(ned)
    # independent reference: arc lengths on the WGS-84 equatorial sphere
    assert (lat - HOME[0]) * math.pi / 180 * 6_378_137.0 == pytest.approx(70.71, abs=1e-6)
    east_m = (lon - HOME[1]) * math.pi / 180 * 6_378_137.0 * math.cos(math.radians(HOME[0]))
    assert east_m == pytest.approx(-70.71, abs=1e-6)
    assert alt == pytest.approx(500.5)
    assert pr.to_ned(lat, lon, alt) == pytest.approx(ned, abs=1e-6)


def test_hil_gps_and_global_position_int_agree_100_m_from_home():
    cfg = load_sim_config(overrides=[f"world.home_lat_deg={HOME[0]}", f"world.home_lon_deg={HOME[1]}",
                                     f"world.home_alt_m={HOME[2]}"])  # fmt: skip
    plant = Plant(cfg, np.random.default_rng(0))
    plant.reset(PlantState(pos_w_m=(70.71, 70.71, 12.5)))  # NWU: 100 m north-west of home, 12.5 m up
    # the simulator's HIL_GPS, as its bridge encodes it
    vec = np.zeros(fastcodec.SENSOR_VECTOR_LEN)
    wire.sensor_frame_vector(plant, vec)
    gps = np.zeros(hil_messages.N_HIL_GPS)
    hil_messages.hil_gps_vector(vec, *wire.geodetic(plant), gps)
    ss = codec.SeqState(1, 51)
    mav = dialect.MAVLink(None)
    hil = mav.parse_buffer(fastcodec.HIL_GPS_ENCODER.encode(gps, ss))[0]
    # the flight stack's GLOBAL_POSITION_INT of the same sensor frame
    app = VehicleApp(ParamStore(), gcs_urls=[], instance=INST, home=HOME)
    try:
        app.on_sensor_frame(wire.sensor_frame(plant))
        gpi = streams.global_position_int(app)
    finally:
        app.close()
    assert math.hypot(70.71, 70.71) == pytest.approx(100.0, abs=0.01)
    assert abs(hil.lat - gpi.lat) <= 1 and abs(hil.lon - gpi.lon) <= 1  # 1e-7 deg: 1 cm (truncation vs rounding)
    assert abs(hil.alt - gpi.alt) <= 1  # mm
    # and the ground CLI's goto sends that position for the same local NED point
    home = commands.Home(HOME[0], HOME[1], HOME[2], (0.0, 0.0, 0.0))
    lat, lon, _ = commands.local_to_global(home, None, 70.71, -70.71, -12.5)
    assert abs(round(lat * 1e7) - gpi.lat) <= 1 and abs(round(lon * 1e7) - gpi.lon) <= 1
