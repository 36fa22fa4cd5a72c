"""Where settled bins are kept: the shipped benchmark bins (package data) and the user's cache.

A bin poured on one CPU is not the bin poured on another: pouring is chaotic and floating-point paths differ between
CPUs and libraries, so the same seed gives a different pile on each machine. The bins that tests, benchmarks,
documented figures and the Standard task's refills use are therefore poured once, on one machine, and shipped with
the package as data: **the same bin on every machine**. Everything else (other counts, seeds, harness files, cell
layouts or filling settings) is poured on first use and cached in ``$HARNESSPICK_CACHE`` (default
``~/.cache/harnesspick``).

One store, versioned by recipe: ``src/harnesspick/bins/<recipe>/`` holds one compressed ``.npz`` per bin (the harness
joint state by joint name and a JSON header: harness name and spec digest, filling version, count, seed, pour
statistics) and ``index.json`` listing them. A bin is found by its *scene key*, a hash of everything that defines
it (recipe, harness spec digest, count, seed, bin geometry, filling settings), so an edited harness or setting never
loads a bin made for another one. A new filling procedure is a new recipe: its bins go in a new folder, and the old
folder stays until nothing refers to it.

``harnesspick bins list`` shows what is shipped; ``harnesspick bins build`` (maintainers) pours :data:`SHIPPED` into
the store.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harnesspick.devices.errors import InputError

log = logging.getLogger(__name__)

STORE_DIR = Path(__file__).resolve().parent.parent / "bins"
"""The shipped store: package data, one folder per recipe."""

SHIPPED: dict[tuple[str, int], tuple[int, ...]] = {
    # (harness preset, count): seeds. The paper's counts (Table I: 15, 25 and 40 medium, 8 long), and the small
    # counts the tests and benchmarks use. A Standard row refills from this pool (``bin_filling.refill_seed``), so a
    # pool holds at least a row's attempts plus its first bin of distinct bins: 36 at 15 and 35 at 25 medium (the
    # paper's 30 attempts; two 12-attempt chains apart, bench/bench_bins.py), 24 for 8 long (20 attempts); six at 40
    # (the slowest to pour), whose 30-attempt rows still cycle them (the report says so). Seed 14 of 25 medium is
    # left out: in the cell one link of harness 7 buzzes against the floor at 1-8 cm/s for as long as it was watched
    # (2 s), which tests/test_bin_store.py rejects as not at rest (the pour's own rest check had passed it).
    ("medium", 15): tuple(range(36)),
    ("medium", 25): tuple(s for s in range(36) if s != 14),
    ("medium", 40): tuple(range(6)),
    ("long", 8): tuple(range(24)),
    ("medium", 1): tuple(range(4)),
    ("medium", 2): tuple(range(4)),
    ("medium", 3): tuple(range(4)),
    ("medium", 4): tuple(range(4)),
    ("medium", 5): tuple(range(4)),
    ("medium", 6): tuple(range(4)),
    ("medium", 10): tuple(range(4)),
    ("long", 1): tuple(range(4)),
    ("long", 2): tuple(range(4)),
}
"""What the shipped store holds for the current recipe, with the default cell layout and filling settings."""


def recipe_name(filling_version: int) -> str:
    """The store folder of a filling procedure version."""
    return f"pour-v{filling_version}"


def scene_key(recipe: str, harness_digest: str, n: int, seed: int, bin_geometry: dict, fill_settings: dict) -> str:
    """A 16-hex-digit hash of everything that defines a settled bin."""
    blob = json.dumps([recipe, harness_digest, n, seed, bin_geometry, fill_settings], sort_keys=True)
    return hashlib.sha1(blob.encode()).hexdigest()[:16]


def bin_file_name(harness_name: str, n: int, seed: int, key: str) -> str:
    return f"bin_{harness_name}_{n}_{seed}_{key}.npz"


def cache_dir(path: str | Path | None = None) -> Path:
    """The user's bin cache: ``path``, else ``$HARNESSPICK_CACHE``, else ``~/.cache/harnesspick`` (created)."""
    p = Path(path or os.environ.get("HARNESSPICK_CACHE") or Path.home() / ".cache" / "harnesspick")
    p.mkdir(parents=True, exist_ok=True)
    return p


@dataclass(frozen=True)
class StoredBin:
    """One bin file's header: what it is and where it lies."""

    path: Path
    harness: str
    harness_digest: str
    n: int
    seed: int
    key: str
    recipe: str


class ShippedBins:
    """The read-only store of one recipe's shipped bins (``STORE_DIR/<recipe>``)."""

    def __init__(self, recipe: str, root: Path = STORE_DIR):
        self.recipe = recipe
        self.dir = Path(root) / recipe

    def path(self, harness_name: str, n: int, seed: int, key: str) -> Path | None:
        """The shipped file of a scene key, or None."""
        p = self.dir / bin_file_name(harness_name, n, seed, key)
        return p if p.exists() else None

    def entries(self) -> list[StoredBin]:
        """Every bin of this recipe, from ``index.json`` (empty where the recipe has no store)."""
        index = self.dir / "index.json"
        if not index.exists():
            return []
        rows = json.loads(index.read_text())["bins"]
        return [StoredBin(self.dir / r["file"], r["harness"], r["harness_digest"], r["n"], r["seed"], r["key"],
                          self.recipe) for r in rows]

    def size_bytes(self) -> int:
        return sum(p.stat().st_size for p in self.dir.glob("*") if p.is_file()) if self.dir.exists() else 0

    def write_index(self) -> Path:
        """Rewrite ``index.json`` from the bin files present (their headers)."""
        rows = []
        for p in sorted(self.dir.glob("bin_*.npz")):
            meta = read_header(p)
            rows.append({"file": p.name, "harness": meta["harness"], "harness_digest": meta["harness_digest"],
                         "n": meta["n"], "seed": meta["seed"], "key": meta["key"],
                         "pour_wall_s": round(float(meta["stats"].get("wall_s", 0.0)), 2)})
        index = self.dir / "index.json"
        index.write_text(json.dumps({"recipe": self.recipe, "bins": rows}, indent=1) + "\n")
        return index


def read_header(path: Path) -> dict:
    """The JSON header of a bin file."""
    with np.load(path) as z:
        return json.loads(str(z["__meta__"]))


def write_bin_file(path: Path, meta: dict, qpos: dict[str, np.ndarray]) -> None:
    """Write a bin file atomically (a killed write never leaves a half file under the final name): the header, the
    joint names with their sizes, and every joint position in one float64 array (exact: the same bin bit for bit)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    # One per writer (parallel test workers share caches); hidden, so no ``bin_*.npz`` glob (the index, the cache)
    # takes a bin still being written for a bin.
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.npz")
    names = list(qpos)
    header = dict(meta, joints=[[k, int(np.size(qpos[k]))] for k in names])
    flat = np.concatenate([np.asarray(qpos[k], np.float64).ravel() for k in names]) if names else np.zeros(0)
    np.savez_compressed(tmp, __meta__=np.array(json.dumps(header)), qpos=flat)
    tmp.replace(path)


def read_bin_file(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """(header, harness joint positions by joint name) of a bin file; raises ValueError if it is unreadable."""
    try:
        with np.load(path) as z:
            meta = json.loads(str(z["__meta__"]))
            flat = np.array(z["qpos"], np.float64)
        sizes = [int(k) for _, k in meta["joints"]]
        if sum(sizes) != flat.size:
            raise ValueError(f"{flat.size} joint positions for joints of {sum(sizes)}")
        parts = np.split(flat, np.cumsum(sizes)[:-1]) if sizes else []
        qpos = {name: q.copy() for (name, _), q in zip(meta["joints"], parts, strict=True)}
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile) as e:  # a damaged file
        raise InputError(f"unreadable bin file {path}: {e}") from e
    if not np.isfinite(flat).all():
        raise InputError(f"bin file {path} has non-finite joint positions")
    return meta, qpos
