"""ColorIDs from HSV hue ranges."""

from __future__ import annotations

import numpy as np
import pytest

from perception.color import UNKNOWN, ColorTable


def _image(rgb_floats):
    return np.array([[np.round(np.array(c) * 255) for c in rgb_floats]], dtype=np.uint8)


def test_scene_colors_and_their_shades_get_their_ids():
    table = ColorTable()
    # the scene's materials, and the same colors at a third of the light (a shaded side)
    lit = [(0.85, 0.08, 0.08), (0.08, 0.65, 0.12), (0.08, 0.22, 0.90)]
    shaded = [tuple(v / 3 for v in c) for c in lit]
    labels = table.labels(_image(lit + shaded))[0]
    assert [table.name(int(label)) for label in labels] == ["red", "green", "blue"] * 2


def test_red_wraps_around_the_hue_circle():
    table = ColorTable()
    labels = table.labels(_image([(0.9, 0.1, 0.3), (0.9, 0.3, 0.1)]))[0]  # hue ~ 172 and ~ 7
    assert [table.name(int(label)) for label in labels] == ["red", "red"]


def test_grey_white_black_and_other_hues_have_no_id():
    table = ColorTable()
    others = [(0.78, 0.78, 0.76), (1.0, 1.0, 1.0), (0.02, 0.02, 0.02), (0.9, 0.9, 0.1)]
    assert np.all(table.labels(_image(others)) == UNKNOWN)
    assert table.name(UNKNOWN) is None


def test_custom_table_and_bad_tables():
    table = ColorTable({"yellow": ((20, 35),)}, min_saturation=50)
    assert table.names == ("yellow",)
    assert table.name(int(table.labels(_image([(0.9, 0.9, 0.1)]))[0, 0])) == "yellow"
    with pytest.raises(ValueError, match="identifier"):
        ColorTable({"Red": ((0, 10),)})
    with pytest.raises(ValueError, match="overlaps"):
        ColorTable({"red": ((0, 10),), "orange": ((5, 20),)})
    with pytest.raises(ValueError, match="bad interval"):
        ColorTable({"red": ((10, 5),)})
    with pytest.raises(ValueError, match="min_value"):
        ColorTable(min_value=300)
    with pytest.raises(ValueError, match="rgb"):
        ColorTable().labels(np.zeros((4, 4, 3), dtype=float))
