"""One root seed per agent, split into named, independent random streams.

Agent k of a population uses root seed ``seed + k``. Every consumer of randomness draws from its own
stream, so adding a consumer (or changing K) never shifts another one's numbers: seed 3 trains the
same way alone as inside a population of ten.
"""

from __future__ import annotations

import numpy as np
import torch

# Stream names are part of the reproducibility contract: never renumber them.
STREAMS = {"env": 0, "exploration": 1, "replay": 2, "network": 3, "eval": 4}


def stream_seed(root_seed: int, stream: str) -> int:
    """A 63-bit seed for ``stream`` derived from ``root_seed`` (stable across runs and platforms)."""
    seq = np.random.SeedSequence([root_seed, STREAMS[stream]])
    return int(seq.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


def numpy_generators(root_seeds: list[int], stream: str) -> list[np.random.Generator]:
    return [np.random.default_rng(stream_seed(s, stream)) for s in root_seeds]


def torch_generators(root_seeds: list[int], stream: str) -> list[torch.Generator]:
    return [torch.Generator().manual_seed(stream_seed(s, stream)) for s in root_seeds]
