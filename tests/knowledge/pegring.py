"""Peg-and-ring's package modules (scenarios, state space, checker) for the tests."""

from __future__ import annotations

from knowledge.tasks import get_task

TASK = get_task("peg_and_ring")
scenarios = TASK.module("scenarios")
space = TASK.module("space")
checker = TASK.module("checker")


def start_observation(sequence=None):
    """At start, move_to_start done: R1 chains into R2."""
    return scenarios.full_task(sequence).steps[2].observation


def relabel(observation, colors: dict[str, str]):
    """The same observation with ring/peg colors renamed by ``colors`` (old -> new), built
    in code without the parser's checks (for injection tests)."""
    from dataclasses import replace

    last = observation.last_action
    return replace(
        observation,
        rings=tuple(replace(r, color=colors.get(r.color, r.color)) for r in observation.rings),
        pegs=tuple(replace(p, color=colors.get(p.color, p.color)) for p in observation.pegs),
        sequence=None
        if observation.sequence is None
        else tuple(colors.get(c, c) for c in observation.sequence),
        last_action=last
        if last is None or last.ring is None
        else replace(last, ring=colors.get(last.ring, last.ring)),
    )
