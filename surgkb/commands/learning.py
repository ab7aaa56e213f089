"""``surgkb dataset``: seeded expert episodes recorded as a Minari dataset."""

from __future__ import annotations

import argparse
import signal
import sys

from surgkb.commands._args import (
    UsageError,
    choice_list,
    nonnegative_int,
    output_folder,
    positive_int,
)
from surgkb.commands.episode import BACKENDS, INJECTIONS

TASKS = ("peg_and_ring",)
"""The tasks with a simulated scene (``ring_transfer`` has none yet)."""
LEVELS = ("motion", "task")


def _dataset(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from sim.envs.dataset import DATASET_IDS, plan_episodes, record

    out = args.out
    target = out / DATASET_IDS[args.level]
    if target.exists():
        raise UsageError(
            f"--out {out} already holds {DATASET_IDS[args.level]} ({target}); "
            "choose another --out or remove it"
        )
    plan = plan_episodes(args.episodes, args.seed, args.inject)
    # SIGTERM stops a recording the way Ctrl-C does: complete episodes stay readable.
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    with tqdm(total=len(plan), desc="episodes", unit="ep", file=sys.stderr) as bar:

        def progress(metadata: dict) -> None:
            bar.set_postfix_str(
                f"seed {metadata['seed']} {metadata['inject']}: "
                f"{'success' if metadata['success'] else 'FAILURE'}, "
                f"{metadata['steps']} steps, {metadata['recoveries']} recoveries"
            )
            bar.update()

        def stepping(seed: int, inject: str, steps: int) -> None:
            bar.set_postfix_str(f"seed {seed} {inject}: step {steps}")

        recording = record(
            out,
            plan,
            level=args.level,
            backend=args.backend,
            max_steps=args.max_steps,
            on_episode=progress,
            on_step=stepping,
        )
    print(
        f"{recording.episodes} episodes ({recording.successes} successful, {recording.steps} "
        f"steps, {recording.sim_time:.1f} s simulated) in {recording.wall_time:.1f} s: "
        f"{recording.steps_per_second:.2f} steps/s"
    )
    print(f"dataset {recording.dataset_id} in {recording.path}")
    print(
        f'load it: MINARI_DATASETS_PATH={out} python -c "import minari; '
        f"print(minari.load_dataset('{recording.dataset_id}'))\""
    )
    if recording.interrupted:
        print("interrupted: the complete episodes above were kept", file=sys.stderr)
        return 130
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    dataset = subparsers.add_parser(
        "dataset",
        help="record seeded expert episodes (reasoner + DMPs) as a Minari dataset",
        description=(
            "Record expert episodes of the Gymnasium environments as a Minari dataset with "
            "--out as its datasets root (MINARI_DATASETS_PATH=OUT minari.load_dataset(ID))."
        ),
    )
    dataset.add_argument("--task", choices=TASKS, default="peg_and_ring")
    dataset.add_argument(
        "--episodes", type=positive_int, default=10, help="episodes per fault (default 10)"
    )
    dataset.add_argument("--seed", type=nonnegative_int, default=0, help="first seed (default 0)")
    dataset.add_argument(
        "--inject",
        type=choice_list(INJECTIONS),
        default=list(INJECTIONS),
        help="faults, each with the same seeds (default none,drop,move)",
    )
    dataset.add_argument(
        "--out", type=output_folder, required=True, help="the Minari datasets root to write into"
    )
    dataset.add_argument(
        "--level",
        choices=LEVELS,
        default="motion",
        help="motion: PegAndRingMotion-v0 (default); task: PegAndRing-v0",
    )
    dataset.add_argument("--backend", choices=BACKENDS, default="asp", help="the reasoner")
    dataset.add_argument(
        "--max-steps",
        type=positive_int,
        default=None,
        help="truncate every episode after this many steps (default: the environment's limit)",
    )
    dataset.set_defaults(handler=_dataset)
