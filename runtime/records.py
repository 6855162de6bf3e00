"""The record of each graph's last run: node id -> its recipe, for ``plan`` to explain.

``plan`` says why a node recomputes ("parameter weight changed (1.0 -> 2.0)")
by comparing its recipe with the one of the graph's last run. Those recipes
are not cache entries (they are not keyed by content, and a graph's record
changes at every run), so they live apart from them: one JSON file per graph,
``runs/<name>.json``, in the disk cache's folder. Writes are atomic and a
malformed record, or a malformed recipe in it, is dropped: it only ever
costs an explanation ("not run before"), never a run.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from animsynth.graph.scratch import atomic_write, remove_leftovers
from animsynth.runtime.cache import read_json


class RunRecords:
    """The run records under ``root/runs``, one per graph ``name``."""

    def __init__(self, root: str | Path) -> None:
        self.folder = Path(root) / "runs"

    def read(self, name: str) -> dict[str, Any]:
        """The record of a graph's last run: node id -> its recipe; malformed ones dropped."""
        try:
            record = read_json(self.folder / f"{name}.json")
        except (OSError, ValueError):
            return {}
        if not isinstance(record, dict):
            return {}
        return {node: recipe for node, recipe in record.items() if is_recipe_record(recipe)}

    def write(self, name: str, record: dict[str, Any]) -> None:
        """Replace a graph's record, atomically.

        Raises
        ------
        OSError
            the folder cannot be written.
        """
        self.folder.mkdir(parents=True, exist_ok=True)
        remove_leftovers(self.folder)  # of writers killed mid-record
        with atomic_write(self.folder / f"{name}.json", durable=False) as file:
            file.write(json.dumps(record).encode())

    def clear(self) -> int:
        """Remove every record.

        Returns
        -------
        int, the number of records removed.
        """
        records = list(self.folder.glob("*.json"))
        for path in records:
            path.unlink(missing_ok=True)
        return len(records)


def is_recipe_record(recipe: Any) -> bool:
    """Whether a record's value has the shape of :meth:`Recipe.record`'s."""
    return (isinstance(recipe, dict) and isinstance(recipe.get("key"), str)
            and all(isinstance(recipe.get(part), dict) for part in ("params", "inputs", "files")))
