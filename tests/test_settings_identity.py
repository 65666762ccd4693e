"""Every preset keeps its results' identity: its settings hash (``dqnrepro.identity.variant_hash``) is the
one its ledger rows and its pin hold, and the normalisation before hashing leaves a hash where it was for a
new key at its default, another spelling of a component and a component that moved."""

from __future__ import annotations

import copy
import json

import pytest

from analysis import ledger as ledger_module
from characterise import SETTINGS_HASHES, pinned_presets, preset_hashes
from dqnrepro import identity, registry
from dqnrepro.identity import settings_of, variant_hash
from dqnrepro.networks import MLP

PIN = "make characterise ARGS=--pin-hashes"
REPIN = f"if its settings changed on purpose, re-pin with `{PIN}`"


@pytest.fixture(scope="module")
def today() -> dict[str, str]:
    return preset_hashes()


def test_every_preset_hashes_as_pinned(today):
    pins = json.loads(SETTINGS_HASHES.read_text())
    unpinned = sorted(set(today) - set(pins))
    assert not unpinned, f"presets with no pinned settings hash: {unpinned}; pin them with `{PIN}`"
    moved = {p: (pins[p], h) for p, h in today.items() if pins[p] != h}
    assert not moved, (
        "settings hash moved (pinned, today) for "
        + "; ".join(f"{p}: {a} -> {b}" for p, (a, b) in moved.items())
        + f"; every ledger row of such a preset would count as missing; {REPIN}"
    )


def test_every_ledger_variant_hashes_as_its_newest_rows(today):
    """``make zoo`` and ``plan=true`` find a preset's rows by today's hash: its newest rows must carry it
    (older rows of a preset re-tuned since keep the hash of the settings they trained)."""
    agents = ledger_module.read(ledger_module.LEDGER).agents
    mine = agents[agents["peer"] == "dqnrepro"]
    orphaned = []
    for (study, variant), rows in mine.groupby(["study", "variant"]):
        newest = rows.sort_values("finished_at")["variant_hash"].iloc[-1]
        if today[variant] != newest:
            orphaned.append(f"{study}: {variant} ({newest} in the ledger, {today[variant]} today)")
    assert not orphaned, "ledger rows no longer found by their preset: " + "; ".join(orphaned)
    assert set(mine["variant"]) <= set(pinned_presets())


def _without(resolved: dict, *dotted: str) -> dict:
    out = copy.deepcopy(resolved)
    for key in dotted:
        section, _, leaf = key.rpartition(".")
        node = out
        for part in filter(None, section.split(".")):
            node = node[part]
        del node[leaf]
    return out


def _frozen_without(monkeypatch, *keys: str) -> None:
    """As if ``keys`` had been added after the hash was frozen (they leave the frozen list)."""
    frozen = identity.v1_keys() - set(keys)
    monkeypatch.setattr(identity, "v1_keys", lambda: frozen)


def test_a_new_key_at_its_default_leaves_the_hash_and_off_its_default_moves_it(monkeypatch):
    cartpole = settings_of(["+experiment=cartpole_corrected"])
    assert cartpole["replay"]["n_step"] == 1 and cartpole["budget"]["stop_score"] is None  # the defaults
    before = variant_hash(_without(cartpole, "replay.n_step", "budget.stop_score"))  # the code before them
    _frozen_without(monkeypatch, "replay.n_step", "budget.stop_score")
    assert variant_hash(cartpole) == before  # both new, both at their declared defaults
    three_step = copy.deepcopy(cartpole)
    three_step["replay"]["n_step"] = 3
    assert variant_hash(three_step) != before
    bar = copy.deepcopy(cartpole)
    bar["budget"]["stop_score"] = 490.0
    assert variant_hash(bar) != before


def test_a_new_group_at_its_default_option_leaves_the_hash(monkeypatch):
    """A component family added later (as an action-selection group would be): its default option, as the
    defaults list chooses it, is as if the group were absent; another option makes a new hash."""
    cartpole = settings_of(["+experiment=cartpole"])
    assert cartpole["reward_clip"]["_target_"] == "dqnrepro.reward_clip.NoClip"  # the group's default
    before = variant_hash({k: v for k, v in cartpole.items() if k != "reward_clip"})
    _frozen_without(
        monkeypatch, "reward_clip", *(k for k in identity.v1_keys() if k.startswith("reward_clip."))
    )
    assert variant_hash(cartpole) == before
    clipped = settings_of(["+experiment=cartpole", "reward_clip=sign"])
    assert variant_hash(clipped) != before


def test_a_name_a_component_once_had_hashes_as_its_name_now():
    plain = settings_of(["+experiment=cartpole"])
    assert plain["optimizer"]["_target_"] == "dqnrepro.fast.optimizers.AdamW"
    other = copy.deepcopy(plain)
    other["optimizer"]["_target_"] = "dqnrepro.optimizers.AdamW"  # its registered alias: where it was
    assert variant_hash(other) == variant_hash(plain)
    other["optimizer"]["_target_"] = "dqnrepro.fast.optimizers.Adam"
    assert variant_hash(other) != variant_hash(plain)


def test_a_component_that_moves_keeps_its_hash_by_its_registered_name(monkeypatch):
    plain = settings_of(["+experiment=cartpole"])
    before = variant_hash(plain)
    monkeypatch.setattr(MLP, "__module__", "dqnrepro.networks.mlp")  # as if moved to a module of its own
    assert variant_hash(plain) == before  # it is registered as dqnrepro.networks.MLP, where it was
    monkeypatch.setattr(registry, "_NAMES", {})  # known by the path of its definition alone, a move
    assert variant_hash(plain) != before  # would orphan the preset's ledger rows
