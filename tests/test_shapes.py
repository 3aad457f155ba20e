"""The size properties of :mod:`rotorfdi_bench.utils.shapes` against the arrays they read."""

from __future__ import annotations

import numpy as np
import pytest

from rotorfdi_bench.utils.shapes import axis_length


class _Holder:
    rows = axis_length("M", 0, "Rows of M.")
    cols = axis_length("M", 1, "Columns of M.")

    def __init__(self, M: np.ndarray):
        self.M = M


def test_axis_length_reads_the_current_array():
    h = _Holder(np.zeros((3, 5)))
    assert (h.rows, h.cols) == (3, 5)
    assert isinstance(h.rows, int)
    h.M = np.zeros((7, 2))  # replaced array: the size follows it
    assert (h.rows, h.cols) == (7, 2)


def test_axis_length_is_read_only_and_documented():
    h = _Holder(np.zeros((2, 2)))
    with pytest.raises(AttributeError):
        h.rows = 4
    assert _Holder.rows.__doc__ == "Rows of M."


def test_model_and_recording_sizes_match_their_arrays():
    from rotorfdi_bench.physics.rig import paper_rig
    from rotorfdi_bench.physics.statespace import modal_state_space

    rotor = paper_rig(4)
    model = modal_state_space(rotor, 8)
    assert (rotor.n_inputs, rotor.n_sensors) == (rotor.Bq.shape[1], rotor.Cq.shape[0]) == (2, 4)
    assert (model.n_states, model.n_inputs, model.n_outputs) == (16, 2, 4)
