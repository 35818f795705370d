"""Configuration: defaults load, layers apply, and every bad value is an error that names its key."""

from __future__ import annotations

import math
import re

import pytest

from sitl.params import DEFAULT_CONFIG_PATH, ConfigError, load_sim_config


def test_defaults_match_the_spec():
    cfg = load_sim_config()
    assert cfg.body.mass_kg == 2.05
    assert cfg.body.inertia_diag_kg_m2 == (0.125, 0.125, 0.25)
    assert cfg.rotors.thrust_coeff_n_s2 == 1.5e-5 and cfg.rotors.drag_torque_coeff_nm_s2 == 2.5e-7
    assert cfg.rotors.arm_length_m == 0.275
    assert (cfg.rotors.omega_min_rad_s, cfg.rotors.omega_max_rad_s) == (100.0, 1100.0)
    assert cfg.rotors.lag_time_constant_s == 0.0
    assert cfg.arm.link_length_m == (0.20, 0.15) and cfg.arm.link_mass_kg == (0.25, 0.15)
    assert cfg.arm.mount_b_m == (0.0, 0.0, -0.05)
    assert (cfg.contact.stiffness_n_m, cfg.contact.damping_n_s_m) == (500.0, 10.0)
    assert (cfg.contact.friction_coeff, cfg.contact.stick_speed_m_s) == (0.3, 0.01)
    assert cfg.integrator.method == "rk4" and cfg.integrator.dt_us == 1000
    assert cfg.truth.mass_nominal_kg == 2.4 and cfg.truth.inertia_nominal_kg_m2 == (0.13, 0.13, 0.24)
    assert cfg.dt_s == 1e-3
    s = cfg.sensors
    assert all(getattr(s, f) == 0.0 for f in s.__dataclass_fields__), "noise must be zero by default"


def test_every_default_line_has_a_unit():
    """Each key either names its unit (suffix) or is unit-less by nature / says so in its comment."""
    unit_suffix = re.compile(
        r"_(kg|kg_m2|m|m_s|m_s2|n|nm|n_s_m|nm_s_rad|n_s2|nm_s2|rad|rad_s|rad_s2|s|s2|hz|us|deg|gauss|c|"
        r"n_m|nm_rad|nm_s_rad|w)$"
    )
    unitless = {"enabled", "joint_mode", "method", "friction_coeff", "plane_normal_w"}
    for line in DEFAULT_CONFIG_PATH.read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#") or line.startswith("["):
            continue
        key = line.split("=", 1)[0].strip()
        assert unit_suffix.search(key) or key in unitless or "#" in line, f"no unit on '{line}'"


def test_file_and_overrides_layer(tmp_path):
    f = tmp_path / "user.toml"
    f.write_text("[body]\nmass_kg = 2.2\n[rotors]\nlag_time_constant_s = 0.02\n")
    cfg = load_sim_config(str(f), ["body.mass_kg=2.3", "integrator.method=euler", "arm.q_max_rad=[1.0, 2.0]"])
    assert cfg.body.mass_kg == 2.3  # override beats file
    assert cfg.rotors.lag_time_constant_s == 0.02
    assert cfg.integrator.method == "euler"
    assert cfg.arm.q_max_rad == (1.0, 2.0)


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("body.mass=2.0", "body.mass"),  # unknown key
        ("bodyy.mass_kg=2.0", "bodyy"),  # unknown section
        ("body.mass_kg=-1.0", "body.mass_kg"),  # negative mass
        ("arm.link_mass_kg=[0.25, -0.1]", "arm.link_mass_kg"),
        ("body.mass_kg=nan", "body.mass_kg"),
        ("rotors.thrust_coeff_n_s2=inf", "rotors.thrust_coeff_n_s2"),
        ("body.inertia_diag_kg_m2=[0.1, nan, 0.2]", "body.inertia_diag_kg_m2"),
        ("body.mass_kg=heavy", "body.mass_kg"),  # wrong type
        ("contact.enabled=1", "contact.enabled"),
        ("arm.link_length_m=[0.2]", "arm.link_length_m"),  # wrong length
        ("integrator.method=midpoint", "integrator.method"),
        ("integrator.dt_us=0.5", "integrator.dt_us"),
        ("rotors.omega_min_rad_s=2000", "rotors.omega_min_rad_s"),
    ],
)
def test_bad_values_name_the_key(override, key):
    with pytest.raises(ConfigError, match=re.escape(key)):
        load_sim_config(None, [override])


def test_bad_file_names_the_key(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[ground]\nstiffnes_n_m = 100.0\n")
    with pytest.raises(ConfigError, match=r"ground\.stiffnes_n_m"):
        load_sim_config(str(f))
    f.write_text("[body]\nmass_kg = nan\n")
    with pytest.raises(ConfigError, match=r"body\.mass_kg"):
        load_sim_config(str(f))
    with pytest.raises(ConfigError, match="cannot read"):
        load_sim_config(str(tmp_path / "missing.toml"))


def test_replace_validates():
    cfg = load_sim_config()
    c2 = cfg.replace(ground={"height_w_m": -100.0})
    assert c2.ground.height_w_m == -100.0 and cfg.ground.height_w_m == 0.0
    with pytest.raises(ConfigError, match=r"body\.mass_kg"):
        cfg.replace(body={"mass_kg": -2.0})
    with pytest.raises(ConfigError, match=r"body\.nope"):
        cfg.replace(body={"nope": 1.0})
    assert math.isclose(cfg.replace(body={"mass_kg": 3}).body.mass_kg, 3.0)
