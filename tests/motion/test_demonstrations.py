"""The shipped demonstrations: what the generator makes, human-like, loadable by name."""

from __future__ import annotations

import numpy as np
import pytest

from motion.demonstrations import DT, GESTURES, fitted_dmp, load
from motion.demonstrations.generate import generate


@pytest.mark.parametrize("gesture", GESTURES)
def test_shipped_files_equal_a_fresh_generation(gesture):
    shipped, fresh = load(gesture), generate(gesture)
    assert len(shipped) == len(fresh) == 15
    # Equal to the last bit on the CPU that wrote them; numpy's SIMD kernels round some
    # functions differently on others (5.6e-17 m apart without AVX-512, an AMD EPYC).
    for a, b in zip(shipped, fresh, strict=True):
        np.testing.assert_allclose(a, b, rtol=0.0, atol=1e-12)


@pytest.mark.parametrize("gesture", GESTURES)
def test_demonstrations_are_smooth_and_varied(gesture):
    demos = load(gesture)
    for demo in demos:
        assert demo.ndim == 2 and demo.shape[1] == 3
        speed = np.linalg.norm(np.diff(demo, axis=0), axis=1) / DT
        assert speed[0] < 0.01 and speed[-1] < 0.01  # start and end at rest
        assert speed.max() < 1.0
        assert demo[:, 2].min() >= 0.0  # never through the board
    assert np.std([len(d) for d in demos]) > 5  # timing varies
    assert np.std([d[:, 2].max() for d in demos]) > 0.002  # height varies


def test_carry_lifts_over_the_pegs_and_grasp_descends_vertically():
    for demo in load("carry_and_leave"):
        assert demo[:, 2].max() > 0.14  # above a 10 cm peg with a ring hanging below
    for demo in load("move_and_grasp"):
        last = demo[-20:]
        horizontal = np.linalg.norm(last[-1, :2] - last[0, :2])
        assert horizontal < 0.3 * (last[0, 2] - last[-1, 2])  # mostly downwards at the end


def test_unknown_gesture_is_refused():
    with pytest.raises(ValueError, match="gesture"):
        load("juggle")
    with pytest.raises(ValueError, match="gesture"):
        generate("juggle")


def test_fitted_dmp_is_cached():
    assert fitted_dmp("move_and_grasp") is fitted_dmp("move_and_grasp")
