"""One root seed per agent, split into named, independent random streams.

Agent k of a population uses root seed ``seed + k``. Every consumer of randomness draws from its own
stream, so adding a consumer (or changing K) never shifts another one's numbers: seed 3 trains the
same way alone as inside a population of ten.
"""

from __future__ import annotations

import hashlib
import random
from typing import Any, cast

import numpy as np
import torch

# Stream names are part of the reproducibility contract: never renumber them.
STREAMS = {"env": 0, "exploration": 1, "replay": 2, "network": 3, "eval": 4, "noise": 5, "taus": 6}


def stream_number(stream: str) -> int:
    """The stream's number: the table's, or, for a name a component declares (a learner's
    ``RANDOM_STREAMS``), one derived from the name itself, beyond the table's range (>= 2**32), so a
    plugin's stream needs no entry here and never meets a numbered one."""
    if stream in STREAMS:
        return STREAMS[stream]
    return 2**32 + int.from_bytes(hashlib.sha256(stream.encode()).digest()[:4], "big")


def stream_seed(root_seed: int, stream: str) -> int:
    """A 63-bit seed for ``stream`` derived from ``root_seed`` (stable across runs and platforms)."""
    seq = np.random.SeedSequence([root_seed, stream_number(stream)])
    return int(seq.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


def env_seeds(root_seed: int, num_envs: int, stream: str = "env") -> list[int]:
    """The first-reset seeds of an agent's ``num_envs`` training envs, from its env stream (``stream="eval"``:
    its evaluation envs): env 0 takes the stream's own seed (so one env per agent trains and evaluates as
    it always did), env e > 0 a child of it."""
    first = stream_seed(root_seed, stream)
    children = np.random.SeedSequence([root_seed, stream_number(stream)]).spawn(num_envs)[1:]
    return [first] + [int(c.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1)) for c in children]


def numpy_generators(root_seeds: list[int], stream: str) -> list[np.random.Generator]:
    return [np.random.default_rng(stream_seed(s, stream)) for s in root_seeds]


def torch_generators(root_seeds: list[int], stream: str) -> list[torch.Generator]:
    return [torch.Generator().manual_seed(stream_seed(s, stream)) for s in root_seeds]


# --- the process-wide generators (torch, CUDA, numpy's legacy one, Python's): nothing of a job draws
# from them, but a checkpoint keeps them so that code which does (a third-party env, say) resumes exactly.
def global_rng_state(device: torch.device) -> dict[str, Any]:
    """The process-wide RNG states as tensors, numbers and lists (``torch.load(weights_only=True)``)."""
    np_state = cast(tuple, np.random.get_state(legacy=True))
    return {
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if device.type == "cuda" else [],
        "numpy": [np_state[0], torch.from_numpy(np_state[1].astype(np.int64)), *np_state[2:]],
        "python": random.getstate(),
    }


def set_global_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    if state["cuda"]:
        torch.cuda.set_rng_state_all(state["cuda"])
    name, key, *rest = state["numpy"]
    np.random.set_state((name, key.numpy().astype(np.uint32), *rest))
    random.setstate(_tuples(state["python"]))


def _tuples(value: Any) -> Any:
    """random.getstate() comes back from a checkpoint with its tuples intact, or as lists: make tuples."""
    return tuple(_tuples(v) for v in value) if isinstance(value, (list, tuple)) else value
