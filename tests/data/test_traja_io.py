"""Round trips with traja, the trajectory library users may already have."""

from __future__ import annotations

import numpy as np
import pytest

import dbnoil
from dbnoil.data.traja_io import from_traja, to_traja
from dbnoil.errors import DataFormatError

traja = pytest.importorskip("traja")


def test_demonstrations_round_trip_through_traja_and_traja_reads_them() -> None:
    demos = dbnoil.simulate_demonstrations(4, seed=2)
    frame = to_traja(demos)
    assert isinstance(frame, traja.TrajaDataFrame)
    back = from_traja(frame)
    assert back.ids == demos.ids
    for a, b, ta, tb in zip(back.positions, demos.positions, back.times, demos.times, strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(ta, tb)
    # traja's own analysis on one of them: its step lengths are ours
    one = frame[frame["id"] == demos.ids[0]].reset_index(drop=True)
    steps = traja.TrajaDataFrame(one).traja.calc_displacement().to_numpy()[1:]
    np.testing.assert_allclose(steps, np.linalg.norm(np.diff(demos.positions[0], axis=0), axis=1))


def test_labels_survive_and_3d_is_refused() -> None:
    z = [np.column_stack([np.arange(4.0), np.zeros(4)]), np.column_stack([np.zeros(3), np.arange(3.0)])]
    demos = dbnoil.Demonstrations.from_arrays(z, dt=1.0, ids=["boat-007", "7"])
    assert from_traja(to_traja(demos)).ids == ("boat-007", "7")
    flat = dbnoil.Demonstrations.from_arrays([np.zeros((3, 3)) + np.arange(3.0)[:, None]], dt=1.0)
    with pytest.raises(DataFormatError, match="plane"):
        to_traja(flat)
