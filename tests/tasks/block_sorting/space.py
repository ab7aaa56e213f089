"""The toy task's finite state space: hand x last action x where each of two blocks lies."""

from __future__ import annotations

import itertools

from . import scenarios


def exhaustive():
    lasts = [None] + [
        (n, b, s)
        for n in ("pick", "place")
        for b in ("a", "b")
        for s in ("running", "done", "failed")
    ]
    lasts += [("end", None, s) for s in ("running", "done", "failed")]
    places = (None, "left", "right")
    for holding, last, a, b in itertools.product((False, True), lasts, places, places):
        yield scenarios.observation({"a": a, "b": b}, holding=holding, last=last)
