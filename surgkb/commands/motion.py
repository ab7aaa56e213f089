"""``surgkb plot ...``: figures. ``plot dmp`` draws the paper's Fig. 6 for a gesture.

``plot`` is a group so other areas can add ``plot <thing>`` here later.
"""

from __future__ import annotations

import argparse

from surgkb.commands._args import file_with_suffix, positive_int

GESTURES = ("move_and_grasp", "carry_and_leave")


def _plot_dmp(args: argparse.Namespace) -> int:
    from motion.plots import plot_dmp

    path = plot_dmp(args.gesture, args.out, dpi=args.dpi)
    print(f"wrote {path}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    plot = subparsers.add_parser("plot", help="draw figures")
    figures = plot.add_subparsers(dest="figure", required=True, metavar="FIGURE")
    dmp = figures.add_parser(
        "dmp", help="demonstrations, learned DMP re-targeted, pegs and potentials (Fig. 6)"
    )
    dmp.add_argument("--gesture", choices=GESTURES, default="carry_and_leave")
    dmp.add_argument(
        "--out",
        type=file_with_suffix(".png", ".pdf", ".svg"),
        default="out/fig6_dmp.png",
        help="image file (.png, .pdf, .svg)",
    )
    dmp.add_argument("--dpi", type=positive_int, default=200)
    dmp.set_defaults(handler=_plot_dmp)
