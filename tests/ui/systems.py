"""FRAM systems for the dashboard tests: a feed-water train of our own and large synthetic ones."""

from __future__ import annotations

import random
from typing import Any


def _unit(uid: str, name: str, **aspects: list[str]) -> dict[str, Any]:
    return {"id": uid, "name": name, **aspects,
            "variability": {"timing": [0.7, 0.2, 0.08, 0.02], "precision": [0.6, 0.25, 0.1, 0.05]}}


def feedwater_train() -> dict[str, Any]:
    """A boiler feed-water train: eight units with a control loop and a shared resource."""
    units = [
        _unit("w1", "Condensate extraction", input=["condensate"], output=["extracted condensate"],
              resource=["auxiliary power"]),
        _unit("w2", "Low-pressure heating", input=["extracted condensate"], output=["warm condensate"],
              resource=["bleed steam"]),
        _unit("w3", "Deaeration", input=["warm condensate"], output=["deaerated water"],
              control=["deaerator level setpoint"]),
        _unit("w4", "Feed pumping", input=["deaerated water"], output=["feed water flow", "pump vibration"],
              resource=["auxiliary power"], control=["feed flow demand"]),
        _unit("w5", "High-pressure heating", input=["feed water flow"], output=["hot feed water"],
              resource=["bleed steam"], precondition=["heater drains open"]),
        _unit("w6", "Drum level control", input=["hot feed water"],
              output=["feed flow demand", "deaerator level setpoint"], time=["load change"]),
        _unit("w7", "Condition monitoring", input=["pump vibration"], output=["heater drains open", "load change"]),
        _unit("w8", "Bleed steam supply", output=["bleed steam", "auxiliary power"]),
    ]
    return {"name": "feed-water train", "description": "Boiler feed-water train (test system).", "units": units}


def random_system(n: int, seed: int, extra_edges: int = 1) -> dict[str, Any]:
    """``n`` units; unit i feeds one or two later units and, now and then, an earlier one
    (feedback), each through a label entering a random aspect."""
    rng = random.Random(seed)
    aspects = ["input", "precondition", "resource", "time", "control"]
    units = [{"id": f"u{i}", "name": f"function number {i}", "output": [f"out{i}"], "input": [], "precondition": [],
              "resource": [], "time": [], "control": []} for i in range(n)]
    for i in range(n):
        targets = set()
        if i + 1 < n:
            targets.add(rng.randrange(i + 1, min(n, i + 6)))
        for _ in range(extra_edges):
            if rng.random() < 0.5:
                targets.add(rng.randrange(n))
        for t in targets - {i}:
            units[t][rng.choice(aspects)].append(f"out{i}")
    return {"name": f"random-{n}-{seed}", "units": units}


def chain_system(n: int) -> dict[str, Any]:
    units = [{"id": f"c{i}", "name": f"stage {i}", "input": [f"s{i - 1}"] if i else [], "output": [f"s{i}"]}
             for i in range(n)]
    return {"name": f"chain-{n}", "units": units}


def star_system(n: int) -> dict[str, Any]:
    units = [{"id": "hub", "name": "shared resource", "output": ["power"]}]
    units += [{"id": f"s{i}", "name": f"consumer {i}", "resource": ["power"], "output": [f"r{i}"]}
              for i in range(n - 1)]
    return {"name": f"star-{n}", "units": units}


def complete_system(n: int) -> dict[str, Any]:
    """``n`` units where every unit feeds every other (``n·(n − 1)`` couplings, all into I)."""
    units = [{"id": f"u{i}", "name": f"u{i}", "output": [f"o{i}"], "input": [f"o{j}" for j in range(n) if j != i]}
             for i in range(n)]
    return {"name": f"complete-{n}", "units": units}
