"""Caches of node outputs, keyed by recipe key.

Two tiers with one interface, the :class:`Store` protocol: ``get`` looks an
:class:`Entry` up (its output hashes, not its values), ``load`` reads its
values, ``put`` keeps an entry and says which outputs the tier now holds,
``discard`` drops one. The resolver and the executor use nothing else.

- :class:`MemoryCache`, bounded in bytes (sizes from
  :func:`animsynth.graph.values.nbytes`), holding values of any kind
  (factorizations included);
- :class:`DiskCache`, a content-addressed folder that survives the process
  and is shared between processes, holding the values the codec can store
  (:mod:`animsynth.runtime.codec`). Each entry is two files under
  ``objects/<2 hex>/``: ``<key>.npz`` with the serializable values, then
  ``<key>.json`` with the output hashes. Both are written to a temp file and
  renamed, the JSON last, so a reader sees a whole entry or none; two
  processes writing the same key write the same bytes, and the last rename
  wins. A file that fails to parse is deleted and treated as a miss, so a
  truncated entry costs a recomputation, never a crash.

An entry's *hashes* are enough to key downstream nodes, so a cached node's
values are loaded only when a node that recomputes needs them. What each
graph's last run did (for ``plan`` to explain changes) is not a cache entry:
it is kept beside them by :mod:`animsynth.runtime.records`.
"""

from __future__ import annotations

import json
import os
import warnings
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from animsynth.graph.hashing import content_hash
from animsynth.graph.scratch import atomic_write, remove_leftovers
from animsynth.graph.values import nbytes, storable
from animsynth.runtime import codec


@dataclass
class Entry:
    """What a node's run left: output hashes, values (when at hand), files written, the
    warnings the node reported, and which outputs the disk cache stored.

    ``files`` maps each written path to ``[size, mtime_ns]`` so that a hit can
    check the file is still the one this entry wrote.
    """

    hashes: dict[str, str]
    values: dict[str, Any] = field(default_factory=dict)
    files: dict[str, list[int]] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    stored: frozenset[str] = frozenset()  # the outputs the disk cache holds

    def files_intact(self) -> bool:
        for path, (size, mtime) in self.files.items():
            try:
                stat = os.stat(path)
            except OSError:
                return False
            if (stat.st_size, stat.st_mtime_ns) != (size, mtime):
                return False
        return True


@runtime_checkable
class Store(Protocol):
    """A tier of the cache: entries by recipe key, with the values the tier can hold."""

    def get(self, key: str) -> Entry | None:
        """The entry of ``key`` (hashes, files, warnings, stored outputs; values when the
        tier holds them at hand), or None; a lookup, not a read of its values."""

    def load(self, key: str, hashes: dict[str, str]) -> dict[str, Any] | None:
        """The values the tier keeps of the entry whose outputs have these ``hashes``
        (possibly not every output), or None; a read of them."""

    def put(self, key: str, entry: Entry, seconds: float = 0.0) -> frozenset[str]:
        """Keep ``entry``, whose values took ``seconds`` to compute or load.

        Returns
        -------
        frozenset of the outputs whose values the tier now holds.
        """

    def discard(self, key: str) -> None:
        """Forget the entry of ``key``, if any."""


# What losing any entry costs beyond its own compute time: making it again may
# first mean making its inputs again (a mesh evicted for 1 MB can cost a 50 MB
# animation's reload). Counting it keeps small values ahead of large ones.
RECOMPUTE_OVERHEAD_S = 0.05


@dataclass
class _Held:
    """A memory cache entry with its size in bytes, what losing it would cost, and
    when its values were last read (run, then read count)."""

    entry: Entry
    size: int
    cost_per_byte: float
    last_run: int = 0
    last_read: int = 0


class MemoryCache:
    """Entries held in memory up to ``max_bytes``; what is least likely to be missed goes first.

    Eviction order: first the values the current run has not read, oldest
    run first (a value superseded by an edit, such as the blend of the
    previous scribble, is read no more) and, within a run, the cheapest to
    make again per byte they hold (a 300 MB blend goes before a 30 MB
    factorization that took as long); then the values the current run has
    read, least recently read first. A run reads in dependency order, so
    the values it read last are nearest its results, where the next edit's
    recomputation most likely starts: at Elephant size a cold run cannot
    hold both the source's and the mapped gradients (420 MB each), and it
    is the source's, needed again only if the markers change, that go.
    Only reading a value counts (:meth:`load`); looking up an entry's hashes
    (:meth:`get`) does not, since a run looks up every node but reads the
    values of few.

    Evicting drops an entry's values but keeps its output hashes (a few
    hundred bytes), up to ``max_hashes`` of them: the hashes are all a cached
    node contributes to the keys downstream, so a node whose values were
    evicted still counts as cached, and only a node that needs its values
    recomputes it.
    """

    def __init__(self, max_bytes: int = 1 << 30, max_hashes: int = 100_000) -> None:
        self.max_bytes = max_bytes
        self.max_hashes = max_hashes
        self._entries: dict[str, _Held] = {}
        self._hashes: OrderedDict[str, Entry] = OrderedDict()
        self._run = 0
        self._reads = 0
        self.nbytes = 0

    def start_run(self) -> None:
        """Begin a run: from now on, reads count as this run's."""
        self._run += 1

    def get(self, key: str) -> Entry | None:
        """The entry (values included, when still held), without counting as a read."""
        held = self._entries.get(key)
        if held is not None:
            return held.entry
        stub = self._hashes.get(key)
        if stub is not None:
            self._hashes.move_to_end(key)  # hashes serve lookups: keep the looked-up ones
        return stub

    def load(self, key: str, hashes: dict[str, str]) -> dict[str, Any] | None:
        """The values held for ``key``, counted as a read; None when evicted or never held.
        They were computed here or checked when loaded, so only the entry's ``hashes``
        are compared, not the values hashed again."""
        held = self._entries.get(key)
        if held is None or held.entry.hashes != hashes:
            return None
        self._read(held)
        return held.entry.values

    def put(self, key: str, entry: Entry, seconds: float = 0.0) -> frozenset[str]:
        """Hold ``entry``, which took ``seconds`` to compute (or load), evicting as needed;
        every value is held (the budget may evict it later)."""
        self.discard(key)
        size = nbytes(entry.values)
        held = _Held(entry, size, (seconds + RECOMPUTE_OVERHEAD_S) / max(size, 1))
        self._read(held)
        self._entries[key] = held
        self.nbytes += size
        while self.nbytes > self.max_bytes and len(self._entries) > 1:
            victim = min((k for k in self._entries if k != key), key=self._eviction_order)
            self._evict(victim)
        return frozenset(entry.values)

    def _eviction_order(self, key: str) -> tuple[int, float, int]:
        held = self._entries[key]
        stale = held.last_run < self._run
        return held.last_run, held.cost_per_byte if stale else 0.0, held.last_read

    def _read(self, held: _Held) -> None:
        self._reads += 1
        held.last_run, held.last_read = self._run, self._reads

    def _evict(self, key: str) -> None:
        held = self._entries.pop(key)
        self.nbytes -= held.size
        held_entry = held.entry
        self._hashes[key] = Entry(held_entry.hashes, {}, held_entry.files, held_entry.warnings,
                                  held_entry.stored)
        if len(self._hashes) > self.max_hashes:
            self._hashes.popitem(last=False)

    def discard(self, key: str) -> None:
        """Forget the entry of ``key``, values and hashes."""
        held = self._entries.pop(key, None)
        if held is not None:
            self.nbytes -= held.size
        self._hashes.pop(key, None)

    def __contains__(self, key: str) -> bool:
        return key in self._entries

    def __len__(self) -> int:
        return len(self._entries)


class DiskCache:
    """A content-addressed folder of entries, bounded by ``max_bytes`` (oldest use evicted).

    Use :func:`open_disk_cache` to get one that falls back to None (memory
    only) with a warning when the folder cannot be written.
    """

    def __init__(self, root: str | Path, max_bytes: int = 10 << 30) -> None:
        self.root = Path(root)
        self.max_bytes = max_bytes
        (self.root / "objects").mkdir(parents=True, exist_ok=True)

    def _paths(self, key: str) -> tuple[Path, Path]:
        folder = self.root / "objects" / key[:2]
        return folder / f"{key}.json", folder / f"{key}.npz"

    def get(self, key: str) -> Entry | None:
        """The entry's hashes and files (values are read by :meth:`load`); None when
        absent, and a malformed entry is discarded as if it were absent. A lookup
        counts as a use: what the next runs look up stays longest."""
        meta_path, _ = self._paths(key)
        try:
            entry = _entry_from_meta(read_json(meta_path))
            os.utime(meta_path)  # recency for eviction
        except FileNotFoundError:
            return None
        except (OSError, ValueError):
            self.discard(key)
            return None
        return entry

    def load(self, key: str, hashes: dict[str, str]) -> dict[str, Any] | None:
        """The stored values of an entry, each checked against its content hash.

        Parameters
        ----------
        key : the entry's recipe key
        hashes : port -> the content hash the entry promised for it

        Returns
        -------
        dict of port -> value, or None when absent, unreadable or not what the
        hashes say (then the entry is discarded, with a warning, and the node
        is computed again).
        """
        _, data_path = self._paths(key)
        try:
            values = codec.loads(data_path.read_bytes())
        except FileNotFoundError:
            return None
        except (OSError, ValueError):
            self.discard(key)
            return None
        if not isinstance(values, dict):
            values = {"(all)": None}
        wrong = sorted(port for port, value in values.items()
                       if port not in hashes or _safe_hash(value) != hashes[port])
        if wrong:
            warnings.warn(f"cache entry {key[:12]} in {str(self.root)!r} does not hold what "
                          f"its hashes say (output {', '.join(wrong)}); discarded, computing "
                          "it again", RuntimeWarning, stacklevel=2)
            self.discard(key)
            return None
        return values

    def put(self, key: str, entry: Entry, seconds: float = 0.0) -> frozenset[str]:
        """Store the entry with those of its values the codec can store; the others
        (a solver) are kept in memory only. ``seconds`` does not matter here: the disk
        evicts by last use alone.

        Raises
        ------
        OSError
            the folder cannot be written (full, vanished).
        """
        stored = {port: value for port, value in entry.values.items() if storable(value)}
        meta_path, data_path = self._paths(key)
        meta_path.parent.mkdir(parents=True, exist_ok=True)
        remove_leftovers(meta_path.parent)  # of writers killed mid-entry
        _atomic_write(data_path, codec.dumps(stored))
        _atomic_write(meta_path, json.dumps({"hashes": entry.hashes, "files": entry.files,
                                             "warnings": entry.warnings,
                                             "stored": sorted(stored)}).encode())
        return frozenset(stored)

    def discard(self, key: str) -> None:
        """Delete the entry's files, if any."""
        for path in self._paths(key):
            try:
                path.unlink()
            except OSError:
                pass

    def entries(self) -> list[tuple[float, str, int]]:
        """(last use, key, bytes) of every complete entry."""
        found = []
        for meta_path in (self.root / "objects").glob("*/*.json"):
            key = meta_path.stem
            try:
                used = meta_path.stat().st_mtime
                size = sum(p.stat().st_size for p in self._paths(key) if p.exists())
            except OSError:
                continue
            found.append((used, key, size))
        return found

    def clear(self) -> int:
        """Remove every entry (only the files this cache writes).

        Returns
        -------
        int, the number of entries removed.
        """
        entries = self.entries()
        for _, key, _ in entries:
            self.discard(key)
        return len(entries)

    def trim(self) -> int:
        """Evict least recently used entries until the folder is within ``max_bytes``, and
        remove the temporary files of killed writers.

        Returns
        -------
        int, the number of entries evicted.
        """
        for folder in (self.root / "objects").glob("??"):
            remove_leftovers(folder)  # of processes killed while writing an entry
        entries = sorted(self.entries())
        total = sum(size for _, _, size in entries)
        evicted = 0
        for _, key, size in entries:
            if total <= self.max_bytes:
                break
            self.discard(key)
            total -= size
            evicted += 1
        return evicted


def open_disk_cache(root: str | Path, max_bytes: int = 10 << 30) -> DiskCache | None:
    """A disk cache at ``root``, or None with a warning when it cannot be written there."""
    try:
        cache = DiskCache(root, max_bytes)
        probe = cache.root / "objects" / ".write-test"
        _atomic_write(probe, b"")
        probe.unlink()
        return cache
    except OSError as error:
        warnings.warn(f"cache folder {str(root)!r} is not writable ({error.strerror or error}); "
                      "caching in memory only", RuntimeWarning, stacklevel=2)
        return None


# Entry metadata and run records are small; a bigger file is not one this cache wrote.
MAX_JSON_BYTES = 64 << 20


def read_json(path: Path) -> Any:
    """A JSON file of the cache, refused (ValueError) when oversized or nested too deeply."""
    with open(path, "rb") as handle:
        data = handle.read(MAX_JSON_BYTES + 1)
    if len(data) > MAX_JSON_BYTES:
        raise ValueError(f"{path}: larger than any file this cache writes")
    try:
        return json.loads(data)
    except RecursionError:
        raise ValueError(f"{path}: nested too deeply") from None


def _entry_from_meta(meta: Any) -> Entry:
    """An :class:`Entry` from its JSON, every field checked (ValueError when malformed)."""
    if not isinstance(meta, dict):
        raise ValueError("entry metadata is not an object")
    hashes, files = meta.get("hashes"), meta.get("files", {})
    notes, stored = meta.get("warnings", []), meta.get("stored", [])
    if not (isinstance(hashes, dict) and hashes
            and all(isinstance(k, str) and isinstance(v, str) for k, v in hashes.items())):
        raise ValueError("entry hashes malformed")
    if not (isinstance(files, dict) and all(
            isinstance(k, str) and isinstance(v, list) and len(v) == 2
            and all(isinstance(n, int) for n in v) for k, v in files.items())):
        raise ValueError("entry files malformed")
    if not (isinstance(notes, list) and all(isinstance(w, str) for w in notes)):
        raise ValueError("entry warnings malformed")
    if not (isinstance(stored, list) and all(port in hashes for port in stored)):
        raise ValueError("entry's stored outputs malformed")
    return Entry(dict(hashes), {}, dict(files), list(notes), frozenset(stored))


def _safe_hash(value: Any) -> str | None:
    try:
        return content_hash(value)
    except (TypeError, ValueError, RecursionError):
        return None


def _atomic_write(path: Path, data: bytes) -> None:
    with atomic_write(path, durable=False) as file:
        file.write(data)
