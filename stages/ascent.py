"""Block coordinate ascent: the loop shared by the 2D stage's block moves
(:func:`stages.union2d.union_block_map`) and the tracker's limb re-seating
(:func:`stages.limbs3d.reseat_limbs`)."""
from __future__ import annotations

from typing import Callable, Hashable, Sequence


def block_ascent(blocks: Sequence[Hashable], sweeps: int,
                 improve: Callable[[Hashable], bool]) -> None:
    """Visit ``blocks`` in turn, ``sweeps`` times; ``improve(block)`` moves the block to
    its best state with the others held fixed and says whether the state changed.

    A block is not tried again while nothing has changed since its last try (it would
    find the same best state), and the ascent stops after a sweep in which nothing
    changed.
    """
    changes, tried = 0, {}      # how often the state has changed; that count at each try
    for _ in range(sweeps):
        moved = False
        for block in blocks:
            if tried.get(block) == changes:
                continue
            if improve(block):
                changes += 1
                moved = True
            tried[block] = changes
        if not moved:
            return
