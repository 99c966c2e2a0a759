"""The region cache of [`OptimalQ`][torch_mapirl.OptimalQ]: an LRU of optimality regions (Algorithm 1).

A region is a deterministic policy with the factorization of its ``I − γT^π``; every reward
whose greedy test passes against it shares its ``Q^π``. The cache is bounded by a count and by
the memory of the factorizations it holds.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import torch
from torch import Tensor

from torch_mapirl.mdp import Factorization

__all__ = ["Region", "CacheInfo", "RegionCache", "policy_key", "CACHE_COUNTERS"]

#: The fields of [`CacheInfo`][] that count events (they add up across runs); the others
#: (``regions``, ``capacity``, ``held_bytes``) describe the cache's state.
CACHE_COUNTERS = ("hits", "misses", "solves", "factorizations", "tests", "sweeps")


@dataclass
class Region:
    """One reward-optimality region: a policy and the factorization of its ``I − γT^π``."""

    policy: Tensor
    factorization: Factorization
    key: bytes


@dataclass(frozen=True)
class CacheInfo:
    """Counters of an [`OptimalQ`][].

    Attributes:
        hits: Evaluations answered from a cached region (no MDP solve).
        misses: Evaluations that ran policy iteration.
        solves: Policy-iteration runs (equal to ``misses``).
        factorizations: Factorizations of ``I − γT^π`` made by those runs.
        tests: Region tests performed (each one solve with a cached factorization).
        regions: Regions currently held.
        capacity: Maximum regions held (0 when the cache is off).
        held_bytes: Memory of the factorizations held (bytes).
        sweeps: Bellman sweeps made before policy iteration on misses (large MDPs only).
    """

    hits: int
    misses: int
    solves: int
    factorizations: int
    tests: int
    regions: int
    capacity: int
    held_bytes: int = 0
    sweeps: int = 0

    @property
    def hit_rate(self) -> float:
        """``hits / (hits + misses)``, 0 before the first evaluation."""
        total = self.hits + self.misses
        return self.hits / total if total else 0.0


class RegionCache:
    """A bounded LRU of [`Region`][] entries keyed by the policy's bytes.

    Args:
        capacity: Most regions kept; the least recently used is dropped beyond it.
        max_bytes: Most memory of factorizations kept (``None``: no limit); the least
            recently used are dropped beyond it, but the newest region is always kept. At 10⁶
            states one sparse LU holds about a gigabyte, so a count alone would not bound memory.
    """

    def __init__(self, capacity: int, max_bytes: int | None = None) -> None:
        self.capacity = capacity
        self.max_bytes = max_bytes
        self.held_bytes = 0
        self._entries: OrderedDict[bytes, Region] = OrderedDict()

    def __len__(self) -> int:
        return len(self._entries)

    def most_recent(self, limit: int) -> list[Region]:
        """Up to ``limit`` regions, most recently used first."""
        out = []
        for key in reversed(self._entries):
            if len(out) == limit:
                break
            out.append(self._entries[key])
        return out

    def touch(self, region: Region) -> None:
        """Mark a region as most recently used."""
        self._entries.move_to_end(region.key)

    def insert(self, region: Region) -> Region:
        """Add a region (or refresh an equal one already held); returns the held entry."""
        held = self._entries.get(region.key)
        if held is not None:
            self._entries.move_to_end(region.key)
            return held
        self._entries[region.key] = region
        self.held_bytes += region.factorization.nbytes
        while len(self._entries) > self.capacity or (
            self.max_bytes is not None and self.held_bytes > self.max_bytes and len(self._entries) > 1
        ):
            _, dropped = self._entries.popitem(last=False)
            self.held_bytes -= dropped.factorization.nbytes
        return region

    def clear(self) -> None:
        """Drop every region."""
        self._entries.clear()
        self.held_bytes = 0


def policy_key(policy: Tensor) -> bytes:
    """The bytes a deterministic policy is cached under (int16 when its actions fit)."""
    return policy.to(torch.int16 if policy.max() < 2**15 else torch.int64).cpu().numpy().tobytes()
