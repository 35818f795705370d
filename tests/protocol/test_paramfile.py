"""The one parameter-file parser (protocol/paramfile.py), as the flight stack's --params and the ground CLI's
`param load` use it; the one PX4 mode decoder (protocol.ids.px4_mode_name)."""

from __future__ import annotations

import argparse

import pytest

from ground import commands, status
from protocol import ids
from protocol.paramfile import ParamFileError, parse_param_file


def test_mavproxy_and_qgc_lines():
    text = "# saved\nNTSM_X_LAM 6\n1\t1\tDOB_EN\t0\t6\nADM_MD,1.5  # comment\n\n"
    assert parse_param_file(text, "f") == [(2, "NTSM_X_LAM", 6.0), (3, "DOB_EN", 0.0), (4, "ADM_MD", 1.5)]


@pytest.mark.parametrize(("line", "what"), [
    ("NTSM_X_LAM", "expected NAME VALUE"),
    ("NTSM_X_LAM 6 7", "expected NAME VALUE"),
    ("A_NAME_LONGER_THAN_16 1", "longer than 16"),
    ("NTSM_X_LAM six", "is not a number"),
    ("NTSM_X_LAM nan", "is not finite"),
])  # fmt: skip
def test_bad_lines_name_file_and_line(line, what):
    with pytest.raises(ParamFileError, match=f"f.params: line 2: .*{what}"):
        parse_param_file("OK_NAME 1\n" + line + "\n", "f.params")


def test_the_flight_stack_and_the_cli_read_a_file_alike(tmp_path):
    from flightstack.__main__ import load_params

    f = tmp_path / "p.params"
    f.write_text("NTSM_X_LAM 6.5\n1 1 DOB_EN 0 6\n")
    args = argparse.Namespace(scenario=None, params=str(f), param=["ADM_MD=2"])
    store = load_params(args)
    assert (store.get("NTSM_X_LAM"), store.get("DOB_EN"), store.get("ADM_MD")) == (6.5, 0, 2.0)
    assert commands.parse_param_file(f.read_text(), str(f)) == [(1, "NTSM_X_LAM", 6.5), (2, "DOB_EN", 0.0)]
    f.write_text("NTSM_X_LAM 6.5 extra\n")
    with pytest.raises(ValueError, match="p.params: line 1: expected NAME VALUE"):
        load_params(args)


def test_the_px4_mode_decoder():
    assert ids.px4_mode_name(ids.px4_custom_mode(ids.PX4_MAIN_AUTO, ids.PX4_AUTO_LAND)) == "AUTO.LAND"
    assert ids.px4_mode_name(ids.px4_custom_mode(ids.PX4_MAIN_OFFBOARD)) == "OFFBOARD"
    assert ids.px4_mode_name(ids.px4_custom_mode(ids.PX4_MAIN_AUTO, ids.PX4_AUTO_CONTACT)) == "CONTACT"
    assert ids.px4_mode_name(ids.px4_custom_mode(9, 3)) == "main=9,sub=3"
    assert status.mode_name is ids.px4_mode_name
    for name, (main, sub) in ids.PX4_MODES.items():
        assert ids.px4_mode_name(ids.px4_custom_mode(main, sub)) == name
