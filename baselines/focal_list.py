"""ECBS's FOCAL list: the open nodes within a bound, fewest conflicts first, kept lazily."""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable, Sized
from typing import Generic, Protocol, TypeVar

__all__ = ["FocalList", "FocalNode"]


class FocalNode(Protocol):
    """What the list reads and marks on a node."""

    closed: bool
    in_focal: bool

    @property
    def conflicts(self) -> Sized:
        """The node's conflicts (FOCAL orders by their number)."""


N = TypeVar("N", bound=FocalNode)


class FocalList(Generic[N]):
    """Nodes whose ``key(node) <= bound``, ordered by (conflicts, key); a lazy structure.

    Nodes above the bound wait in integer buckets by key; raising the bound moves the
    buckets in; a lowered bound is enforced when a node is popped.
    """

    def __init__(self, key: Callable[[N], int]) -> None:
        self.key = key
        self.heap: list[tuple[int, int, int, N]] = []
        self.buckets: dict[int, list[N]] = {}
        self.bound = -1
        self.tie = itertools.count()

    def add(self, node: N) -> None:
        k = self.key(node)
        if k <= self.bound:
            node.in_focal = True
            heapq.heappush(self.heap, (len(node.conflicts), k, next(self.tie), node))
        else:
            node.in_focal = False
            self.buckets.setdefault(k, []).append(node)

    def set_bound(self, bound: int) -> None:
        if bound > self.bound:
            lo = self.bound
            self.bound = bound
            if len(self.buckets) < bound - lo:
                ks = [k for k in self.buckets if lo < k <= bound]
            else:
                ks = [k for k in range(lo + 1, bound + 1) if k in self.buckets]
            for k in ks:
                for node in self.buckets.pop(k):
                    if not node.closed:
                        self.add(node)
        else:
            self.bound = bound

    def top(self) -> N | None:
        heap = self.heap
        while heap:
            _, k, _, node = heap[0]
            if node.closed:
                heapq.heappop(heap)
            elif k > self.bound:
                heapq.heappop(heap)
                node.in_focal = False
                self.buckets.setdefault(k, []).append(node)
            else:
                return node
        return None
