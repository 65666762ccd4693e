"""Which keys decide what the agents learn and which are bookkeeping: the ``variant`` tag, the settings
hash (``identity.py``), what a resume may change and the plan's cost key leave the same keys out.

Interface:
- ``BOOKKEEPING_KEYS``: where a job runs and how it reports, never what it learns.
- ``NON_VARIANT_KEYS``: the bookkeeping, the seeds, and how the same update is computed.
- ``is_under(key, sections)``: a dotted key is one of ``sections`` or inside one.
- ``settings_text(resolved, left_out)``: the resolved config as sorted JSON, without the keys ``left_out``.
"""

from __future__ import annotations

# Where a job runs and how it reports, never what it learns.
BOOKKEEPING_KEYS = (
    "study",
    "tracking_uri",
    "output_dir",
    "device",
    "torch_threads",
    "objective",
    "logging",
    "resume",
    "checkpoint",
    "divergence",
    "max_memory_fraction",
    "ray_accept_exposure",
    "plan",
    # videos of the final evaluation: what is recorded, never what is played
    "eval.video",
    "eval.video_episodes",
    "eval.video_max_frames",
    "eval.video_max_width",
    "eval.keep_best",  # which policy is kept besides the last, never what is learned
)
# Overrides left out of the `variant` tag: the bookkeeping, the seeds (and how many train at once),
# flush_denormal and fast_paths (how the same update is computed, not which).
NON_VARIANT_KEYS = (
    "seed",
    "num_seeds",
    "population_size",
    "flush_denormal",
    "fast_paths",
    *BOOKKEEPING_KEYS,
)


def settings_text(resolved: dict, left_out: tuple[str, ...]) -> str:
    """The resolved config as sorted JSON, without the dotted keys ``left_out`` (and what is under them)."""
    import json

    def kept(section: dict, prefix: str = "") -> dict:
        out = {}
        for key, value in section.items():
            dotted = f"{prefix}{key}"
            if not is_under(dotted, left_out):
                out[key] = kept(value, f"{dotted}.") if isinstance(value, dict) else value
        return out

    return json.dumps(kept(resolved), sort_keys=True, default=str)


def is_under(key: str, sections: tuple[str, ...]) -> bool:
    """``key`` (dotted) is one of ``sections`` or inside one: "logging.progress" is under "logging"."""
    return any(key == s or key.startswith(f"{s}.") for s in sections)
