"""The studio's undo and redo: a history of the graph's node specs around each edit.

A :class:`Step` keeps the graph's nodes before and after one edit. Undoing
puts the ``before`` nodes back, parameters and wiring exactly as they were,
so that every recipe key is one the session has seen and its caches answer:
the result after an undo is the earlier result, bit for bit, and nothing
recomputes unless the memory cache let the values go.

Snapshots copy each spec and its ``params`` and ``inputs`` dicts, not the
values in them: the studio and :meth:`animsynth.graph.Graph.set` replace a
parameter's value and never change one in place, so a face list is shared
by every snapshot that holds it instead of being copied at every stroke.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from animsynth.graph.model import NodeSpec

# How many edits can be undone; older ones are forgotten.
HISTORY_LIMIT = 100


def copied(nodes: dict[str, NodeSpec]) -> dict[str, NodeSpec]:
    """The specs, each with its own ``params`` and ``inputs`` dicts (values shared), so
    that setting a parameter of one copy leaves the others as they are."""
    return {node_id: NodeSpec(spec.id, spec.type, dict(spec.params), dict(spec.inputs), spec.cache)
            for node_id, spec in nodes.items()}


@dataclass(frozen=True)
class Step:
    """One edit: its name (``paint 120 faces of legs_scribble``), the node it is about,
    and the graph's nodes before and after it."""

    name: str
    node_id: str
    before: dict[str, NodeSpec]
    after: dict[str, NodeSpec]


@dataclass
class History:
    """The edits that can be undone (oldest first) and those undone that can be redone
    (the next to redo last). A new edit forgets what was undone."""

    done: list[Step] = field(default_factory=list)
    undone: list[Step] = field(default_factory=list)
    limit: int = HISTORY_LIMIT

    def record(self, step: Step) -> None:
        """A new edit: it can be undone; what was undone can no longer be redone."""
        self.done = [*self.done, step][-self.limit:]
        self.undone = []

    def undo(self) -> Step | None:
        """Move the last edit to the undone ones and return it (None when there is none)."""
        if not self.done:
            return None
        step = self.done.pop()
        self.undone.append(step)
        return step

    def redo(self) -> Step | None:
        """Move the last undone edit back to the done ones and return it (None when none)."""
        if not self.undone:
            return None
        step = self.undone.pop()
        self.done.append(step)
        return step

    def names(self, count: int) -> tuple[list[str], list[str]]:
        """The names of the last ``count`` edits, newest first, and of the edits that
        can be redone, next first."""
        return [step.name for step in reversed(self.done[-count:])], \
            [step.name for step in reversed(self.undone[-count:])]
