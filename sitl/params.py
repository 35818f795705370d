"""Parameters of the true plant as frozen dataclasses, loaded from TOML (paper-spec sections 2-5, 10).

Layers, later ones win: `sitl/config/default.toml`, an optional user TOML file (any subset of the same
sections and keys), then `section.key=value` overrides (the value in TOML syntax; a bare word is a string).
Every key must exist in the defaults; unknown keys, wrong types, wrong lengths, NaN/inf and values out of
their physical range raise `ConfigError` naming `section.key`.

Frames: world W = NWU, body B = FLU (spec section 1). Units are in the field names.
The true plant values here are kept apart from the controller's nominal values (`TruthParams` holds the
design-model values only so that the simulator can report the lumped disturbance the observers should see).
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import tomllib
import typing
from dataclasses import dataclass, field

from protocol.exitcodes import did_you_mean
from protocol.ids import SIM_STEP_US

DEFAULT_CONFIG_PATH = pathlib.Path(__file__).resolve().parent / "config" / "default.toml"

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]


class ConfigError(ValueError):
    """A simulator configuration value is unknown, of the wrong type or out of range; the message names it."""


def _pos(**kw):
    """Field metadata: value (every element) must be > 0."""
    return field(metadata={"min_exclusive": 0.0, **kw})


def _nonneg(**kw):
    """Field metadata: value (every element) must be >= 0."""
    return field(metadata={"min": 0.0, **kw})


@dataclass(frozen=True)
class BodyParams:
    """Rigid rotorcraft body (spec 2). Inertia about the body CoM in B axes."""

    mass_kg: float = _pos()
    inertia_diag_kg_m2: Vec3 = _pos()
    drag_trans_n_s_m: Vec3 = _nonneg()
    drag_rot_nm_s_rad: Vec3 = _nonneg()


@dataclass(frozen=True)
class RotorParams:
    """X-quad rotors (spec 3). Order: 1 rear-left CW, 2 rear-right CCW, 3 front-right CW, 4 front-left CCW."""

    thrust_coeff_n_s2: float = _pos()
    drag_torque_coeff_nm_s2: float = _pos()
    arm_length_m: float = _pos()
    omega_min_rad_s: float = _nonneg()
    omega_max_rad_s: float = _pos()
    lag_time_constant_s: float = _nonneg()


@dataclass(frozen=True)
class ArmParams:
    """Planar 2R arm in the body x-z plane (spec 4)."""

    link_length_m: Vec2 = _pos()
    link_mass_kg: Vec2 = _pos()
    mount_b_m: Vec3 = field()
    q_min_rad: Vec2 = field()
    q_max_rad: Vec2 = field()
    torque_max_nm: Vec2 = _pos()
    qdd_max_rad_s2: float = _pos()
    stowed_q_rad: Vec2 = field()
    joint_mode: str = field(metadata={"choices": ("servo", "free")})
    limit_stiffness_s2: float = _nonneg()
    limit_damping_s: float = _nonneg()
    limit_torque_stiffness_nm_rad: float = _nonneg()
    limit_torque_damping_nm_s_rad: float = _nonneg()


@dataclass(frozen=True)
class ContactParams:
    """Plane touched by the arm tip (spec 5)."""

    enabled: bool = field()
    plane_point_w_m: Vec3 = field()
    plane_normal_w: Vec3 = field()
    stiffness_n_m: float = _nonneg()
    damping_n_s_m: float = _nonneg()
    friction_coeff: float = _nonneg()
    stick_speed_m_s: float = _pos()


@dataclass(frozen=True)
class GroundParams:
    """Ground plane z = height_w_m and the landing gear's four contact points (+-s, +-s, -h) in B."""

    enabled: bool = field()
    height_w_m: float = field()
    gear_height_m: float = _pos()
    gear_half_span_m: float = _pos()
    stiffness_n_m: float = _nonneg()
    damping_n_s_m: float = _nonneg()
    friction_coeff: float = _nonneg()
    stick_speed_m_s: float = _pos()


@dataclass(frozen=True)
class DisturbanceParams:
    """External disturbances: constant wrench, steady wind, a 1-cosine gust and a sinusoidal wind."""

    force_w_n: Vec3 = field()
    torque_b_nm: Vec3 = field()
    wind_w_m_s: Vec3 = field()
    gust_peak_w_m_s: Vec3 = field()
    gust_start_s: float = _nonneg()
    gust_duration_s: float = _nonneg()
    gust_sine_amp_w_m_s: Vec3 = field()
    gust_sine_freq_hz: float = _nonneg()


@dataclass(frozen=True)
class SensorParams:
    """Standard deviations of white Gaussian sensor noise (0 = exact)."""

    accel_noise_m_s2: float = _nonneg()
    gyro_noise_rad_s: float = _nonneg()
    mag_noise_gauss: float = _nonneg()
    odom_pos_noise_m: float = _nonneg()
    odom_vel_noise_m_s: float = _nonneg()
    odom_att_noise_rad: float = _nonneg()
    odom_omega_noise_rad_s: float = _nonneg()
    encoder_noise_rad: float = _nonneg()
    encoder_rate_noise_rad_s: float = _nonneg()
    joint_torque_noise_nm: float = _nonneg()
    force_noise_n: float = _nonneg()
    baro_noise_m: float = _nonneg()
    gps_pos_noise_m: float = _nonneg()
    gps_vel_noise_m_s: float = _nonneg()


@dataclass(frozen=True)
class IntegratorParams:
    """Fixed-step integration."""

    method: str = field(metadata={"choices": ("rk4", "euler")})
    dt_us: int = field(metadata={"min_exclusive": 0})  # default protocol.ids.SIM_STEP_US (load_sim_config)


@dataclass(frozen=True)
class WorldParams:
    """Gravity, home position (origin of W, on the ground plane) and the ambient fields."""

    gravity_m_s2: float = _nonneg()
    home_lat_deg: float = field(metadata={"min": -90.0, "max": 90.0})
    home_lon_deg: float = field(metadata={"min": -180.0, "max": 180.0})
    home_alt_m: float = field()
    mag_field_ned_gauss: Vec3 = field()
    temperature_c: float = field()


@dataclass(frozen=True)
class TruthParams:
    """The controller's design-model (nominal) values, used only for the lumped-disturbance truth (spec 2)."""

    mass_nominal_kg: float = _pos()
    inertia_nominal_kg_m2: Vec3 = _pos()
    drag_trans_nominal_n_s_m: Vec3 = _nonneg()
    drag_rot_nominal_nm_s_rad: Vec3 = _nonneg()


@dataclass(frozen=True)
class SimConfig:
    """The whole simulator configuration, one frozen dataclass per TOML section."""

    body: BodyParams
    rotors: RotorParams
    arm: ArmParams
    contact: ContactParams
    ground: GroundParams
    disturbance: DisturbanceParams
    sensors: SensorParams
    integrator: IntegratorParams
    world: WorldParams
    truth: TruthParams

    @property
    def dt_s(self) -> float:
        """Integration step in s."""
        return self.integrator.dt_us * 1e-6

    def replace(self, **sections: dict[str, typing.Any]) -> SimConfig:
        """A copy with some keys changed, e.g. `cfg.replace(ground={"height_w_m": -100.0})`; validated."""
        raw = to_dict(self)
        for sec, kv in sections.items():
            if sec not in raw:
                raise ConfigError(f"unknown config section '{sec}'")
            for k, v in kv.items():
                if k not in raw[sec]:
                    raise ConfigError(f"unknown config key '{sec}.{k}'")
                raw[sec][k] = v
        return _build(raw)


def _section_types() -> dict[str, type]:
    hints = typing.get_type_hints(SimConfig)
    return dict(hints.items())


def to_dict(cfg: SimConfig) -> dict[str, dict[str, typing.Any]]:
    """Plain nested dict (section -> key -> value) of a configuration; lists for vectors."""
    out: dict[str, dict[str, typing.Any]] = {}
    for f in dataclasses.fields(cfg):
        sec = getattr(cfg, f.name)
        out[f.name] = {
            g.name: list(v) if isinstance(v := getattr(sec, g.name), tuple) else v for g in dataclasses.fields(sec)
        }
    return out


def _check_number(key: str, v: typing.Any, want_int: bool) -> float | int:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ConfigError(f"config key '{key}': expected a number, got {v!r}")
    if want_int:
        if isinstance(v, float):
            if not math.isfinite(v) or v != int(v):
                raise ConfigError(f"config key '{key}': expected an integer, got {v!r}")
            v = int(v)
        return v
    v = float(v)
    if not math.isfinite(v):
        raise ConfigError(f"config key '{key}': value must be finite, got {v!r}")
    return v


def _check_range(key: str, x: float, meta: typing.Mapping[str, typing.Any]) -> None:
    if "min_exclusive" in meta and not x > meta["min_exclusive"]:
        raise ConfigError(f"config key '{key}': must be > {meta['min_exclusive']}, got {x!r}")
    if "min" in meta and not x >= meta["min"]:
        raise ConfigError(f"config key '{key}': must be >= {meta['min']}, got {x!r}")
    if "max" in meta and not x <= meta["max"]:
        raise ConfigError(f"config key '{key}': must be <= {meta['max']}, got {x!r}")


def _convert(key: str, tp: typing.Any, meta: typing.Mapping[str, typing.Any], v: typing.Any) -> typing.Any:
    origin = typing.get_origin(tp)
    if origin is tuple:
        n = len(typing.get_args(tp))
        if not isinstance(v, list | tuple) or len(v) != n:
            raise ConfigError(f"config key '{key}': expected a list of {n} numbers, got {v!r}")
        out = tuple(_check_number(key, e, False) for e in v)
        for e in out:
            _check_range(key, e, meta)
        return out
    if tp is bool:
        if not isinstance(v, bool):
            raise ConfigError(f"config key '{key}': expected true or false, got {v!r}")
        return v
    if tp is str:
        if not isinstance(v, str):
            raise ConfigError(f"config key '{key}': expected a string, got {v!r}")
        if "choices" in meta and v not in meta["choices"]:
            raise ConfigError(f"config key '{key}': must be one of {list(meta['choices'])}, got {v!r}")
        return v
    x = _check_number(key, v, tp is int)
    _check_range(key, x, meta)
    return x


def _build(raw: dict[str, dict[str, typing.Any]]) -> SimConfig:
    sections = {}
    for sec_name, sec_type in _section_types().items():
        hints = typing.get_type_hints(sec_type)
        vals = raw[sec_name]
        kwargs = {}
        for f in dataclasses.fields(sec_type):
            key = f"{sec_name}.{f.name}"
            if f.name not in vals:
                raise ConfigError(f"config key '{key}' is missing")
            kwargs[f.name] = _convert(key, hints[f.name], f.metadata, vals[f.name])
        sections[sec_name] = sec_type(**kwargs)
    cfg = SimConfig(**sections)
    _check_cross(cfg)
    return cfg


def _check_cross(cfg: SimConfig) -> None:
    """Checks that involve more than one key."""
    r, a, c = cfg.rotors, cfg.arm, cfg.contact
    if r.omega_min_rad_s > r.omega_max_rad_s:
        raise ConfigError("config key 'rotors.omega_min_rad_s': must not exceed rotors.omega_max_rad_s")
    for i in range(2):
        if a.q_min_rad[i] >= a.q_max_rad[i]:
            raise ConfigError("config key 'arm.q_min_rad': each limit must be below arm.q_max_rad")
    if math.hypot(*c.plane_normal_w) < 1e-9:
        raise ConfigError("config key 'contact.plane_normal_w': must not be the zero vector")
    if cfg.integrator.dt_us > 100_000:
        raise ConfigError("config key 'integrator.dt_us': must be at most 100000 us")


def _merge(raw: dict, extra: dict, origin: str) -> None:
    for sec, kv in extra.items():
        if sec not in raw:
            raise ConfigError(f"unknown config section '{sec}' in {origin}{did_you_mean(sec, raw)}")
        if not isinstance(kv, dict):
            raise ConfigError(f"config section '{sec}' in {origin} must be a table")
        for k, v in kv.items():
            if k not in raw[sec]:
                known = [f"{s}.{kk}" for s, t in raw.items() if isinstance(t, dict) for kk in t]
                raise ConfigError(f"unknown config key '{sec}.{k}' in {origin}{did_you_mean(f'{sec}.{k}', known)}")
            raw[sec][k] = v


def parse_override(text: str) -> tuple[str, str, typing.Any]:
    """Split `section.key=value` into (section, key, value); the value is read as TOML, else as a string."""
    if "=" not in text:
        raise ConfigError(f"override '{text}': expected section.key=value")
    lhs, rhs = text.split("=", 1)
    lhs, rhs = lhs.strip(), rhs.strip()
    if lhs.count(".") != 1:
        raise ConfigError(f"override '{text}': key must be section.key, got '{lhs}'")
    sec, key = lhs.split(".")
    try:
        value = tomllib.loads(f"v = {rhs}")["v"]
    except tomllib.TOMLDecodeError:
        low = rhs.lower()
        if low in ("nan", "+nan", "-nan", "inf", "+inf", "-inf"):
            value = float(low)
        else:
            value = rhs
    return sec, key, value


def load_sim_config(path: str | pathlib.Path | None = None, overrides: typing.Sequence[str] = ()) -> SimConfig:
    """Defaults, then the TOML file at `path` (if any), then `section.key=value` overrides; validated.

    Raises ConfigError naming the offending key (unknown key, wrong type, NaN/inf, negative mass, ...).
    """
    with DEFAULT_CONFIG_PATH.open("rb") as fh:
        raw = tomllib.load(fh)
    raw["integrator"]["dt_us"] = SIM_STEP_US  # the system's step period, defined once (protocol.ids)
    if path is not None:
        try:
            with open(path, "rb") as fh:
                user = tomllib.load(fh)
        except OSError as exc:
            raise ConfigError(f"cannot read sim config '{path}': {exc}") from exc
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"sim config '{path}' is not valid TOML: {exc}") from exc
        _merge(raw, user, str(path))
    for text in overrides:
        sec, key, value = parse_override(text)
        _merge(raw, {sec: {key: value}}, f"override '{text}'")
    return _build(raw)
