"""`surgkb plot dmp` writes the Fig. 6 image."""

from __future__ import annotations

import pytest

from surgkb.cli import main


def test_plot_dmp_command_writes_a_png(tmp_path):
    out = tmp_path / "fig6.png"
    assert (
        main(["plot", "dmp", "--gesture", "move_and_grasp", "--out", str(out), "--dpi", "60"]) == 0
    )
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert width > 2 * height > 300


def test_plot_dmp_refuses_an_unknown_gesture(tmp_path):
    from motion.plots import plot_dmp

    with pytest.raises(ValueError, match="gesture"):
        plot_dmp("juggle", tmp_path / "x.png")
