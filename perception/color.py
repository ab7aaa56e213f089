"""ColorIDs from RGB pixels: hue ranges in OpenCV's HSV space.

OpenCV's 8-bit HSV has hue in ``[0, 180)`` (degrees / 2) and saturation and value in
``[0, 255]``. A pixel gets a color when its saturation and value are high enough (grey board,
white robot, black shadows get none) and its hue falls in one of the color's ranges. An
achromatic color (ring_transfer's dark grey start pegs) is a value range of the unsaturated
pixels instead: darker than the board, lighter than black.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping

import cv2
import numpy as np

__all__ = ["DEFAULT_HUE_RANGES", "UNKNOWN", "ColorTable"]

UNKNOWN = -1
"""Label of a pixel with no color."""

DEFAULT_HUE_RANGES: dict[str, tuple[tuple[int, int], ...]] = {
    "red": ((0, 10), (170, 180)),
    "green": ((40, 85),),
    "blue": ((100, 135),),
}
"""Half-open hue intervals ``[low, high)`` per color, OpenCV units (0..180)."""

_COLOR_ID = re.compile(r"^[a-z][a-z0-9_]{0,31}$")


@dataclasses.dataclass(frozen=True)
class ColorTable:
    """Named hue ranges and the saturation/value floor a colored pixel must reach.

    Parameters
    ----------
    hue_ranges : mapping of color name to ((low, high), ...)
        Names are DESIGN's identifiers (``^[a-z][a-z0-9_]{0,31}$``); intervals are
        ``[low, high)`` within ``[0, 180]`` and must not overlap between colors.
    min_saturation, min_value : int
        0..255.
    achromatic : mapping of color name to (low, high)
        Colors without a hue: the ``[low, high)`` value range of the pixels whose saturation
        is below ``min_saturation``. Their labels follow the hue colors'.
    """

    hue_ranges: Mapping[str, tuple[tuple[int, int], ...]] = dataclasses.field(
        default_factory=lambda: dict(DEFAULT_HUE_RANGES)
    )
    min_saturation: int = 90
    min_value: int = 40
    achromatic: Mapping[str, tuple[int, int]] = dataclasses.field(default_factory=dict)
    _lut: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.hue_ranges:
            raise ValueError("hue_ranges must name at least one color")
        for name in (*self.hue_ranges, *self.achromatic):
            if not _COLOR_ID.match(name):
                raise ValueError(f"color name {name!r} is not an identifier")
        if set(self.hue_ranges) & set(self.achromatic):
            raise ValueError(f"colors {set(self.hue_ranges) & set(self.achromatic)} twice")
        values = np.zeros(256, dtype=bool)
        for name, (low, high) in self.achromatic.items():
            if not 0 <= low < high <= 256 or values[low:high].any():
                raise ValueError(f"achromatic[{name!r}]: bad or overlapping range ({low}, {high})")
            values[low:high] = True
        for name, value in (("min_saturation", self.min_saturation), ("min_value", self.min_value)):
            if not 0 <= value <= 255:
                raise ValueError(f"{name} must be in [0, 255], got {value}")
        object.__setattr__(self, "_lut", self._hue_lookup())  # frozen: set once, here

    @property
    def names(self) -> tuple[str, ...]:
        """Color names; label ``i`` is ``names[i]``."""
        return (*self.hue_ranges, *self.achromatic)

    def _hue_lookup(self) -> np.ndarray:
        lut = np.full(256, UNKNOWN, dtype=np.int8)
        for label, (name, intervals) in enumerate(self.hue_ranges.items()):
            for low, high in intervals:
                if not 0 <= low < high <= 180:
                    raise ValueError(f"hue_ranges[{name!r}]: bad interval ({low}, {high})")
                if np.any(lut[low:high] != UNKNOWN):
                    raise ValueError(f"hue_ranges[{name!r}]: ({low}, {high}) overlaps a color")
                lut[low:high] = label
        return lut

    def labels(self, rgb: np.ndarray) -> np.ndarray:
        """Per-pixel color labels.

        Parameters
        ----------
        rgb : ndarray, shape (height, width, 3), uint8

        Returns
        -------
        labels : ndarray, shape (height, width), int8
            Index into ``names``, or ``UNKNOWN``.
        """
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"rgb must be a (height, width, 3) uint8 image, got {rgb.shape}")
        hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
        labels = self._lut[hsv[:, :, 0]]
        unsaturated = hsv[:, :, 1] < self.min_saturation
        labels[unsaturated | (hsv[:, :, 2] < self.min_value)] = UNKNOWN
        for offset, (low, high) in enumerate(self.achromatic.values()):
            value = hsv[:, :, 2]
            labels[unsaturated & (value >= low) & (value < high)] = len(self.hue_ranges) + offset
        return labels

    def name(self, label: int) -> str | None:
        """The color name of ``label``; None for ``UNKNOWN``."""
        return None if label == UNKNOWN else self.names[label]
