"""The behaviour guard's references: which fingerprints today's code must reproduce on this machine.

Interface (used by tests/test_characterisation.py; ``make characterise`` runs this file):
- ``machine_profile()``: what this box is, and the two keys it is known by: ``machine_key`` (CPU model,
  a hash of the whole CPU-flag list, library versions: one box) and ``kind_key`` (what decides the numerics:
  CPU vendor, torch's kernel level and the instruction sets its kernels dispatch on, library versions).
- ``Entries`` (``load`` / ``save``): the committed fingerprints, recorded from one reference commit.
  ``kinds`` holds, per kind of box, the configs on which every recorded box of that kind agrees;
  ``machines`` holds, per box, its profile and the configs on which it departs from its kind.
- ``reference_for(name, ...)``: the fingerprint ``name`` must match here, and where it came from: this
  box's recorded entry, its kind's, or the reference computed on the spot (``computed_reference``: the
  reference commit's code in a ``git worktree``, fingerprinted on this machine, cached under
  ``build/characterisation/``).

Fingerprints are never recorded from the code under test (that would compare the code with itself):
``make characterise`` computes this machine's entry from the reference commit and merges it in;
``make characterise ARGS="--reference <commit>"`` moves the reference after a change of numerics named
by its issue (every other box's entry is dropped: they were of the old code). docs/architecture.md,
"Behaviour is a contract", says when to do which.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
FINGERPRINTS = ROOT / "tests" / "fingerprints" / "characterisation.json"
SETTINGS_HASHES = ROOT / "tests" / "fingerprints" / "settings_hashes.json"  # every preset's variant_hash
CACHE = ROOT / "build" / "characterisation"
# The environment by which the guard asks a reference commit's own test file for its fingerprints: a
# reference with today's harness writes them to OUT; an older one (before the guard) records into its
# worktree's characterisation.json under its machine key.
OUT = "DQNREPRO_FINGERPRINTS_OUT"
OLD_RECORD = "DQNREPRO_RECORD_FINGERPRINTS"
# The tests of test_characterisation.py that fingerprint configs (both spellings of the harness have them)
# DQNREPRO_FINGERPRINT_SOURCE=computed: compare with the computed reference even where an entry is recorded
FORCE = "DQNREPRO_FINGERPRINT_SOURCE"
REFERENCE_TESTS = "test_presets_train or test_a_checkpoint"
REFERENCE_TIMEOUT_S = 1800
# The instruction sets that decide which kernels torch (ATen, oneDNN, MKL) runs for float32 and bfloat16
# on x86 and Arm: two boxes with the same vendor, kernel level and these, and the same libraries, are one
# kind. Cache sizes and core counts are left out (a box that differs by them from its kind falls back to
# the computed reference, and its own entry records it).
NUMERICS_ISA = (
    "avx",
    "avx2",
    "fma",
    "f16c",
    "avx512f",
    "avx512bw",
    "avx512dq",
    "avx512vl",
    "avx512_vnni",
    "avx512_bf16",
    "avx512_fp16",
    "avx_vnni",
    "amx_tile",
    "amx_bf16",
    "amx_int8",
    "asimd",
    "sve",
    "sve2",
    "bf16",
    "i8mm",
)


# ---------------------------------------------------------------- what this box is
def _cpuinfo() -> dict[str, str]:
    """The first processor's fields of /proc/cpuinfo (empty where there is none)."""
    info: dict[str, str] = {}
    path = Path("/proc/cpuinfo")
    if not path.is_file():
        return info
    for line in path.read_text().splitlines():
        if not line.strip():
            if info:
                break
            continue
        name, _, value = line.partition(":")
        info.setdefault(name.strip(), value.strip())
    return info


def machine_profile() -> dict[str, Any]:
    """This box as the guard knows it: its two keys and the facts they are made of."""
    import gymnasium as gym
    import numpy as np
    import torch

    info = _cpuinfo()
    cpu = platform.processor() or platform.machine()
    if cpu in ("", platform.machine(), platform.processor()) and info.get("model name"):
        cpu = info["model name"]
    flags = sorted((info.get("flags") or info.get("Features") or "").split())
    libraries = f"torch {torch.__version__} | numpy {np.__version__} | gymnasium {gym.__version__}"
    flags_hash = hashlib.sha256(" ".join(flags).encode()).hexdigest()[:12]
    vendor = info.get("vendor_id") or info.get("CPU implementer") or platform.machine()
    capability = torch.backends.cpu.get_cpu_capability()
    isa = [f for f in NUMERICS_ISA if f in flags]
    return {
        "machine_key": f"{cpu} | flags {flags_hash} | {libraries}",
        "kind_key": f"{vendor} | {capability} ({' '.join(isa) or 'no listed ISA'}) | {libraries}",
        "cpu": cpu,
        "vendor": vendor,
        "family": info.get("cpu family"),
        "model": info.get("model"),
        "flags_hash": flags_hash,
        "torch_cpu_capability": capability,
        "isa": isa,
        "flags": flags,
    }


# ---------------------------------------------------------------- the committed entries
@dataclass
class Entries:
    reference_commit: str
    kinds: dict[str, dict[str, Any]] = field(default_factory=dict)  # kind -> {config: fingerprint}
    # machine key -> {"kind": kind or None, "profile": {...}, "fingerprints": {config: fingerprint}}
    machines: dict[str, dict[str, Any]] = field(default_factory=dict)

    def full(self, machine: str) -> dict[str, Any]:
        """Every config recorded for ``machine``: its kind's shared ones and its own."""
        entry = self.machines[machine]
        return {**self.kinds.get(entry["kind"] or "", {}), **entry["fingerprints"]}

    def with_machine(
        self, machine: str, kind: str | None, profile: dict[str, Any], fingerprints: dict[str, Any]
    ) -> Entries:
        """These entries with ``machine`` recorded as ``fingerprints`` (replacing what it had)."""
        full = {m: self.full(m) for m in self.machines}
        full[machine] = dict(fingerprints)
        kind_of = {m: e["kind"] for m, e in self.machines.items()}
        kind_of[machine] = kind
        profiles = {m: e["profile"] for m, e in self.machines.items()}
        profiles[machine] = profile
        kinds, own = split_by_kind(full, kind_of)
        machines = {m: {"kind": kind_of[m], "profile": profiles[m], "fingerprints": own[m]} for m in full}
        return Entries(self.reference_commit, kinds, machines)


def split_by_kind(
    full: dict[str, dict[str, Any]], kind_of: dict[str, str | None]
) -> tuple[dict[str, dict[str, Any]], dict[str, dict[str, Any]]]:
    """(kinds, own): per kind, the configs every one of its boxes recorded alike; per box, the rest of its
    configs. A box of no known kind keeps all of its configs as its own."""
    kinds: dict[str, dict[str, Any]] = {}
    for kind in sorted({k for k in kind_of.values() if k}):
        members = [full[m] for m in full if kind_of[m] == kind]
        names = set.intersection(*(set(f) for f in members))
        kinds[kind] = {n: members[0][n] for n in sorted(names) if all(f[n] == members[0][n] for f in members)}
    own = {
        m: {n: fp for n, fp in sorted(f.items()) if kinds.get(kind_of[m] or "", {}).get(n) != fp}
        for m, f in full.items()
    }
    return kinds, own


def load(path: Path = FINGERPRINTS) -> Entries:
    data = json.loads(path.read_text())
    return Entries(data["reference_commit"], data.get("kinds", {}), data.get("machines", {}))


def save(entries: Entries, path: Path = FINGERPRINTS) -> None:
    data = {
        "reference_commit": entries.reference_commit,
        "kinds": entries.kinds,
        "machines": entries.machines,
    }
    path.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")


# ---------------------------------------------------------------- which reference holds here
@dataclass
class Reference:
    fingerprint: dict[str, Any]
    source: str  # said in the test's output: which reference it compared with, and its cost


def recorded(entries: Entries, profile: dict[str, Any], name: str) -> tuple[dict[str, Any] | None, str, bool]:
    """(fingerprint, source, of this very box) of ``name`` recorded for this box, else for its kind, else
    (None, "", False)."""
    if profile["machine_key"] in entries.machines:
        found = entries.full(profile["machine_key"]).get(name)
        if found is not None:
            return found, f"the recorded entry for this machine ({profile['machine_key']})", True
    found = entries.kinds.get(profile["kind_key"], {}).get(name)
    if found is not None:
        return found, f"the recorded entry for this kind of box ({profile['kind_key']})", False
    return None, "", False


def reference_for(name: str, found: dict[str, Any], entries: Entries, profile: dict[str, Any]) -> Reference:
    """What ``found`` (today's fingerprint of config ``name``) must equal here. A recorded entry of this
    box is the reference; a kind's entry is, where ``found`` matches it (a box may depart from its kind:
    then, as where nothing is recorded, the reference commit's code is run on this box)."""
    fingerprint, source, this_box = recorded(entries, profile, name)
    forced = os.environ.get(FORCE) == "computed"
    if fingerprint is not None and not forced and (this_box or found == fingerprint):
        return Reference(fingerprint, source)
    computed, how = computed_reference(entries.reference_commit, profile)
    if name not in computed:
        raise AssertionError(f"the reference commit {entries.reference_commit[:12]} has no config {name!r}")
    why = f"{FORCE}=computed" if forced else "no entry for this box"
    if fingerprint is not None and not forced:
        why = f"{source} did not hold here"
    return Reference(computed[name], f"the reference computed on this machine ({why}): {how}")


def differences(found: Any, expected: Any, path: str = "", limit: int = 12) -> list[str]:
    """The dotted places where two fingerprints differ (at most ``limit``), for a failure's message."""
    if isinstance(found, dict) and isinstance(expected, dict):
        out: list[str] = []
        for key in sorted(set(found) | set(expected), key=str):
            where = f"{path}.{key}" if path else str(key)
            if key not in found or key not in expected:
                out.append(f"{where}: only in {'today' if key in found else 'the reference'}")
            else:
                out += differences(found[key], expected[key], where, limit)
            if len(out) >= limit:
                break
        return out[:limit]
    return [] if found == expected else [f"{path}: {found!r} != {expected!r}"[:200]]


# ---------------------------------------------------------------- the reference computed on the spot
@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """One process at a time (the suite's workers wait for the one that computes)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def cache_path(commit: str, profile: dict[str, Any]) -> Path:
    box = hashlib.sha256(f"{profile['machine_key']}\n{profile['kind_key']}".encode()).hexdigest()[:16]
    return CACHE / commit[:12] / f"{box}.json"


def computed_reference(commit: str, profile: dict[str, Any]) -> tuple[dict[str, Any], str]:
    """(fingerprints, how): the reference commit's fingerprints on this box, cached or computed now."""
    cache = cache_path(commit, profile)
    with _locked(cache.with_suffix(".lock")):
        if cache.is_file():
            saved = json.loads(cache.read_text())
            how = (
                f"commit {commit[:12]}, cached in {cache.relative_to(ROOT)} (computed {saved['date']} in "
                f"{saved['seconds']:.0f} s)"
            )
            return saved["fingerprints"], how
        start = time.perf_counter()
        fingerprints = run_reference(commit, cache.parent)
        seconds = time.perf_counter() - start
        record = {
            "commit": commit,
            "machine_key": profile["machine_key"],
            "kind_key": profile["kind_key"],
            "date": time.strftime("%Y-%m-%d %H:%M"),
            "seconds": round(seconds, 1),
            "fingerprints": fingerprints,
        }
        partial = cache.with_suffix(".partial")
        partial.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
        partial.replace(cache)
    return fingerprints, f"commit {commit[:12]} in a git worktree, computed now in {seconds:.0f} s"


def _git(*args: str, cwd: Path = ROOT) -> str:
    done = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True)
    if done.returncode:
        raise RuntimeError(f"git {' '.join(args)}: {done.stderr.strip() or done.stdout.strip()}")
    return done.stdout.strip()


def run_reference(commit: str, folder: Path) -> dict[str, Any]:
    """The reference commit's own characterisation tests, run from a git worktree of it on this machine's
    interpreter, with its sources first on the path; returns the fingerprints they recorded."""
    try:
        _git("cat-file", "-e", f"{commit}^{{commit}}")
    except RuntimeError:
        raise RuntimeError(
            f"the characterisation reference commit {commit} is not in this clone (a shallow clone?): "
            "fetch the full history (git fetch --unshallow) so that it can be checked out and run"
        ) from None
    folder.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="worktree-", dir=folder))
    log = folder / f"{work.name}.log"
    _git("worktree", "add", "--detach", "--force", str(work), commit)
    try:
        (work / "tests" / "fingerprints" / "characterisation.json").write_text("{}\n")
        out = work / "found.json"
        env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTEST_", "DQNREPRO_"))}
        env.update(
            {
                "PYTHONPATH": os.pathsep.join([str(work / "src"), str(work)]),
                OUT: str(out),
                OLD_RECORD: "1",
                "MLFLOW_DISABLE_TELEMETRY": "true",
            }
        )
        where = subprocess.run(
            [sys.executable, "-c", "import dqnrepro; print(dqnrepro.__file__)"],
            cwd=work,
            env=env,
            capture_output=True,
            text=True,
        ).stdout.strip()
        if not where.startswith(str(work)):
            raise RuntimeError(f"the reference's dqnrepro did not import from its worktree ({where!r})")
        cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", "-o", "addopts="]
        cmd += ["tests/test_characterisation.py", "-k", REFERENCE_TESTS]
        with open(log, "w") as handle:
            done = subprocess.run(
                cmd, cwd=work, env=env, stdout=handle, stderr=subprocess.STDOUT, timeout=REFERENCE_TIMEOUT_S
            )
        if done.returncode:
            tail = log.read_text()[-3000:]
            raise RuntimeError(f"the reference commit {commit[:12]}'s characterisation run failed:\n{tail}")
        return _recorded_by_reference(work, out)
    finally:
        with contextlib.suppress(RuntimeError):
            _git("worktree", "remove", "--force", str(work))
        shutil.rmtree(work, ignore_errors=True)
        with contextlib.suppress(RuntimeError):
            _git("worktree", "prune")


def _recorded_by_reference(work: Path, out: Path) -> dict[str, Any]:
    if out.is_file():  # a harness with the guard: {config: fingerprint}
        return json.loads(out.read_text())
    # an older harness: {machine key: {config: fingerprint}}, this machine's entry the only one
    old = json.loads((work / "tests" / "fingerprints" / "characterisation.json").read_text())
    if len(old) != 1:
        raise RuntimeError(f"the reference run recorded {len(old)} machine entries, not one")
    return next(iter(old.values()))


# ---------------------------------------------------------------- the settings hashes pinned
def pinned_presets() -> list[str]:
    """The overrides whose settings hash is pinned: every experiment preset, and every variant the results
    ledger holds rows of (the ablations' options included)."""
    from analysis import ledger  # its reader: a cell that starts like a formula (+experiment=...) unescaped

    presets = [f"+experiment={p.stem}" for p in sorted((ROOT / "conf" / "experiment").glob("*.yaml"))]
    agents = ledger.read(ROOT / "results").agents
    return sorted({*presets, *agents.loc[agents["peer"] == "dqnrepro", "variant"]})


def preset_hashes() -> dict[str, str]:
    """Today's settings hash of every pinned preset (as a job given those overrides tags its runs)."""
    from dqnrepro.identity import settings_of, variant_hash

    return {overrides: variant_hash(settings_of(overrides.split())) for overrides in pinned_presets()}


# ---------------------------------------------------------------- make characterise
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--reference",
        help="move the reference to this commit (after a change of numerics that its issue names); every "
        "other box's entry is dropped",
    )
    parser.add_argument(
        "--pin-hashes",
        action="store_true",
        help=f"write every preset's settings hash to {SETTINGS_HASHES.relative_to(ROOT)} (after a change of "
        "a preset's settings made on purpose: its ledger rows no longer stand for it)",
    )
    args = parser.parse_args(argv)
    if args.pin_hashes:
        pins = preset_hashes()
        SETTINGS_HASHES.write_text(json.dumps(pins, indent=1, sort_keys=True) + "\n")
        print(f"pinned {len(pins)} presets' settings hashes in {SETTINGS_HASHES.relative_to(ROOT)}")
        return 0
    entries = load()
    profile = machine_profile()
    if args.reference:
        commit = _git("rev-parse", "--verify", f"{args.reference}^{{commit}}")
        dropped = sorted(m for m in entries.machines if m != profile["machine_key"])
        entries = Entries(commit)
        print(f"reference moved to {commit[:12]}; dropped the entries of {len(dropped)} other box(es)")
    fingerprints, how = computed_reference(entries.reference_commit, profile)
    print(f"this machine: {profile['machine_key']}\nits kind: {profile['kind_key']}\nreference: {how}")
    before = entries.full(profile["machine_key"]) if profile["machine_key"] in entries.machines else None
    kept = {k: v for k, v in profile.items() if k != "flags"}
    updated = entries.with_machine(profile["machine_key"], profile["kind_key"], kept, fingerprints)
    save(updated)
    own = updated.machines[profile["machine_key"]]["fingerprints"]
    print(
        f"recorded {len(fingerprints)} configs: {len(fingerprints) - len(own)} shared with its kind, "
        f"{len(own)} its own ({', '.join(own) or 'none'})"
    )
    if before is not None:
        changed = sorted(n for n in fingerprints if before.get(n) != fingerprints[n])
        print(f"against its earlier entry: {'changed ' + ', '.join(changed) if changed else 'unchanged'}")
    print(f"commit {FINGERPRINTS.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
