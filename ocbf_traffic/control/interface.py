"""What a controller sees of one simulation step, and what it commands.

The study layer's runner reads SUMO's state (:mod:`ocbf_traffic.sim.session`), puts it in
path coordinates (:mod:`ocbf_traffic.sim.traffic`) and hands a :class:`StepInput` to the
controller; the controller answers with :class:`Commands`, which the runner sends to SUMO.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np


@dataclass
class StepInput:
    """What a controller sees of one step (arrays aligned over vehicles in the network)."""

    time: float
    ids: list[str]
    veh: np.ndarray      # index into the demand table
    path: np.ndarray     # path code
    lane: np.ndarray     # lane code
    x: np.ndarray        # distance along the own path from the CZ entry (m)
    v: np.ndarray        # speed (m/s)
    a: np.ndarray        # realised acceleration over the last step (m/s^2)
    departed: list[str]
    arrived: np.ndarray  # demand indices of vehicles that left the network this step


class StepColumns(Mapping):
    """Per-vehicle step columns by name, held as 2-D blocks (a row per column) so that the
    recorder copies a block in one call instead of a column at a time."""

    _where_cache: dict[tuple, dict[str, tuple[int, int]]] = {}

    def __init__(self, names: Sequence[tuple[str, ...]], blocks: Sequence[np.ndarray]):
        """``names[b]``: the columns that are the rows of ``blocks[b]``, in order."""
        try:  # the layout is the same every step: looked up, built once
            where = StepColumns._where_cache.get(names)
        except TypeError:  # lists: not a key
            where = None
        if where is None:
            names = tuple(tuple(n) for n in names)
            where = {name: (b, r) for b, group in enumerate(names)
                     for r, name in enumerate(group)}
            StepColumns._where_cache[names] = where
        self.names = names
        self.blocks = tuple(blocks)
        self._where = where

    def __getitem__(self, name: str) -> np.ndarray:
        b, r = self._where[name]
        return self.blocks[b][r]

    def __iter__(self) -> Iterator[str]:
        return iter(self._where)

    def __len__(self) -> int:
        return len(self._where)

    def block(self, names: Sequence[str]) -> np.ndarray | None:
        """The 2-D block whose rows are exactly ``names``, in order (None if there is none)."""
        names = tuple(names)
        for have, arr in zip(self.names, self.blocks, strict=True):
            if have == names:
                return arr
        return None


@dataclass
class Commands:
    """Accelerations to hold over the next step for the controlled vehicles."""

    take: list[str]      # vehicles to put under external control now
    release: list[str]   # vehicles to hand back to SUMO now
    pos: np.ndarray      # positions (in the step arrays) of the vehicles commanded
    u: np.ndarray        # their accelerations (m/s^2)
    extra: Mapping[str, np.ndarray]  # per-vehicle step columns (aligned with the step arrays)
    # (SUMO's driver, CAV) pairs: the CAV waits for that driver, who is not to wait for it
    yields: list[tuple[str, str]] = field(default_factory=list)


class Controller(Protocol):
    """A CAV controller: the OCBF arm; the SUMO-default arm has none."""

    step_columns: dict[str, Any]
    coordinator_ns: int  # time spent in the coordinator so far (the runner's cost split)

    def admission(self, s: StepInput) -> tuple[np.ndarray, np.ndarray]: ...

    def step(self, s: StepInput) -> Commands: ...

    def vehicle_columns(self) -> dict[str, np.ndarray]: ...

    def summary(self) -> dict[str, Any]: ...
