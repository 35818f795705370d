"""PlantState flattens in one place, with slices from the field shapes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sitl.state import N_STATE, SLICES, PlantState


def test_round_trip_and_layout():
    s = PlantState(
        pos_w_m=(1, 2, 3),
        vel_w_m_s=(4, 5, 6),
        quat_w_b=(0.5, 0.5, 0.5, 0.5),
        omega_b_rad_s=(7, 8, 9),
        q_rad=(0.1, 0.2),
        qd_rad_s=(0.3, 0.4),
        rotor_omega_rad_s=(600, 601, 602, 603),
    )
    x = s.to_vector()
    assert x.shape == (N_STATE,) and x.dtype == np.float64
    assert PlantState.from_vector(x) == s
    for f in dataclasses.fields(PlantState):
        assert tuple(x[SLICES[f.name]]) == getattr(s, f.name)
    # slices tile the vector without gaps
    covered = sorted(i for sl in SLICES.values() for i in range(sl.start, sl.stop))
    assert covered == list(range(N_STATE))


def test_wrong_lengths_rejected():
    with pytest.raises(ValueError, match="pos_w_m"):
        PlantState(pos_w_m=(0.0, 0.0))
    with pytest.raises(ValueError, match="state vector"):
        PlantState.from_vector(np.zeros(N_STATE - 1))
