"""Block sorting's hand-written checker (the oracle): re-states the rules of rules.kb."""

from __future__ import annotations

from collections import Counter


def _sorted(obs, block) -> bool:
    accepts = {b.name: b.accepts for b in obs.bins}
    return block.bin is not None and accepts.get(block.bin) == block.color


def conflicts(obs) -> list[str]:
    found = set()
    found |= {
        f"two blocks named {n}" for n, k in Counter(b.name for b in obs.blocks).items() if k > 1
    }
    found |= {f"two bins named {n}" for n, k in Counter(b.name for b in obs.bins).items() if k > 1}
    bins = {b.name for b in obs.bins}
    accepted = {b.accepts for b in obs.bins}
    for block in obs.blocks:
        if block.bin is not None and block.bin not in bins:
            found.add(f"block {block.name} is in unknown bin {block.bin}")
        if block.color not in accepted:
            found.add(f"no bin accepts the color of block {block.name}")
    last = obs.last_action
    if last is not None and last.block is not None:
        if last.block not in {b.name for b in obs.blocks}:
            found.add(f"last_action names unknown block {last.block}")
        held = next((b for b in obs.blocks if b.name == last.block), None)
        if (
            obs.hand.holding
            and held is not None
            and held.bin is not None
            and (last.name, last.status) == ("pick", "done")
        ):
            found.add(f"block {last.block} is held and in a bin")
    return sorted(found)


def _next(obs):
    return next(
        (b.name for b in sorted(obs.blocks, key=lambda b: b.name) if not _sorted(obs, b)), None
    )


def check(obs, decision) -> list[str]:
    if conflicts(obs):
        return [f"observation is inconsistent: {c}" for c in conflicts(obs)]
    last = obs.last_action
    state = None if last is None else (last.name, last.status)
    holding = obs.hand.holding
    nxt = _next(obs)
    pick = (
        not holding
        and nxt is not None
        and (
            last is None
            or state == ("place", "done")
            or (state in (("pick", "failed"), ("pick", "running")) and last.block == nxt)
        )
    )
    place_bins = []
    if holding and last is not None and (state in (("pick", "done"), ("place", "running"))):
        color = next((b.color for b in obs.blocks if b.name == last.block), None)
        place_bins = sorted(b.name for b in obs.bins if b.accepts == color)
    end = not holding and all(_sorted(obs, b) for b in obs.blocks)
    if decision.action == "hold":
        applies = [
            name for name, ok in (("pick", pick), ("place", bool(place_bins)), ("end", end)) if ok
        ]
        return [f"hold, but rule {name} applies" for name in applies]
    if decision.action == "pick":
        return (
            [] if pick and decision.block == nxt else [f"pick({decision.block}) is not prescribed"]
        )
    if decision.action == "place":
        ok = decision.block == last.block and decision.bin in place_bins if place_bins else False
        return [] if ok else [f"place({decision.block}, {decision.bin}) is not prescribed"]
    if decision.action == "end":
        return [] if end else ["end is not prescribed"]
    return [f"unknown action {decision.action}"]
