"""Per-world random streams: which run's seed a world draws from, and its index among that run's worlds.

An env of R·N worlds may hold R runs (a population): block r is the worlds ``[r·N, (r+1)·N)`` and draws from the seed
``s_r`` of its run. Every random draw of the simulator and the sensors is keyed by the world's run seed
(``stream_seed``), its index within its block (``stream_world``) and the block's world count N
(``RandomStreams.block_world_count``), in place of an env-wide seed, the world's index in the env and the env's world
count, so that block r draws exactly what a solo env of N worlds with seed ``s_r`` draws. A solo env is one block:
the seed is its seed, a world's index within its block is its index, and N is its world count.

The module lives with the sensors because their kernels read it, and the simulator's draws (``arm_warp.sim``) use the
same streams; it imports neither.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import warp as wp

__all__ = ["RandomStreams", "random_streams", "stream_seed", "stream_world"]

_INT32 = (-(2**31), 2**31 - 1)


@wp.struct
class RandomStreams:
    """The runs of an env's worlds: one seed a block of ``block_world_count`` consecutive worlds."""

    seed: wp.array[wp.int32]
    """Seed of each block's run, shape ``(block_count,)``; block r is the worlds ``[r·N, (r+1)·N)``."""
    block_world_count: int
    """Worlds of a block (N): the world count of the solo env that each block reproduces."""


@wp.func
def stream_seed(streams: RandomStreams, world: int) -> int:
    """Seed of the run that ``world`` (an index into the env's worlds) belongs to."""
    return streams.seed[world // streams.block_world_count]


@wp.func
def stream_world(streams: RandomStreams, world: int) -> int:
    """Index of ``world`` among the worlds of its run, in ``[0, block_world_count)``."""
    return world % streams.block_world_count


def random_streams(seeds: Sequence[int], world_count: int, device) -> RandomStreams:
    """Streams of ``world_count`` worlds split into ``len(seeds)`` equal blocks, block r drawing from ``seeds[r]``.

    Args:
        seeds: One seed a run; ``[seed]`` for a solo env.
        world_count: Worlds of the env, a multiple of ``len(seeds)``.
        device: Warp device of the seed array.
    """
    seeds = [int(s) for s in seeds]
    if not seeds or world_count % len(seeds) != 0:
        raise ValueError(
            f"{world_count} worlds cannot be split into {len(seeds)} runs of equal size: pass a number of seeds "
            "that divides the world count"
        )
    if not all(_INT32[0] <= s <= _INT32[1] for s in seeds):
        raise ValueError(f"seeds must fit in 32 bits, got {seeds}")
    streams = RandomStreams()
    streams.seed = wp.array(np.array(seeds, dtype=np.int32), dtype=wp.int32, device=device)
    streams.block_world_count = world_count // len(seeds)
    return streams
