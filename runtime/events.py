"""What a run tells the outside world, as plain event records.

The executor calls every callback with each event; it never formats or
prints anything itself. The CLI's progress display and ``--report`` file
are two such callbacks (:class:`ProgressPrinter`, :class:`RunRecorder`), and
a studio or a test can add its own.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TextIO

from animsynth.graph.enums import StrEnum


class Status(StrEnum):
    """How a node fared in a run; a :class:`NodeFinished` carries any but ``pending``."""

    PENDING = "pending"    # not reached yet
    COMPUTED = "computed"
    CACHED = "cached"
    FAILED = "failed"
    BLOCKED = "blocked"    # an upstream node failed


FIRST_RUN = "not run before"  # the reason of most computed nodes, not worth a word on screen


@dataclass(frozen=True)
class NodeStarted:
    node_id: str
    type_id: str
    reason: str = ""


@dataclass(frozen=True)
class NodeProgress:
    node_id: str
    done: int
    total: int
    message: str = ""


@dataclass(frozen=True)
class NodeFinished:
    node_id: str
    type_id: str
    status: Status
    seconds: float
    key: str | None
    error: str | None = None
    reason: str = ""
    warnings: tuple[str, ...] = ()


Event = NodeStarted | NodeProgress | NodeFinished
Callback = Callable[[Event], None]


class RunRecorder:
    """Keeps the last :class:`NodeFinished` of every node, in the order nodes finished."""

    def __init__(self) -> None:
        self.finished: dict[str, NodeFinished] = {}

    def __call__(self, event: Event) -> None:
        if isinstance(event, NodeFinished):
            self.finished.pop(event.node_id, None)
            self.finished[event.node_id] = event

    def report(self) -> dict:
        """The ``--report`` JSON: one record per node the run needed."""
        return {"nodes": [{"id": e.node_id, "type": e.type_id, "status": str(e.status),
                           "seconds": round(e.seconds, 6), "key": e.key,
                           "warnings": list(e.warnings),
                           **({"error": e.error} if e.error else {}),
                           **({"reason": e.reason} if e.reason else {})}
                          for e in self.finished.values()]}

    def statuses(self) -> dict[str, Status]:
        return {node: e.status for node, e in self.finished.items()}


class ProgressPrinter:
    """One line per finished node and a live progress line for long nodes, on a stream."""

    SYMBOLS = {Status.COMPUTED: "+", Status.CACHED: "=", Status.FAILED: "!", Status.BLOCKED: "x"}

    def __init__(self, stream: TextIO = sys.stderr) -> None:
        self.stream = stream
        self.live = stream.isatty()
        self._last_draw = 0.0

    def __call__(self, event: Event) -> None:
        if isinstance(event, NodeProgress):
            now = time.monotonic()
            if self.live and now - self._last_draw > 0.1:
                self._last_draw = now
                text = f"  {event.node_id}: {event.done}/{event.total} {event.message}"
                self.stream.write("\r" + text[:100].ljust(100))
                self.stream.flush()
        elif isinstance(event, NodeFinished):
            if self.live:
                self.stream.write("\r" + " " * 100 + "\r")
            line = (f"{self.SYMBOLS[event.status]} {event.node_id:<24} {event.type_id:<18} "
                    f"{event.status:<9} {event.seconds:8.3f}s")
            if event.error:
                line += f"  {event.error}"
            elif event.reason and event.reason != FIRST_RUN:  # why it recomputed
                line += f"  ({event.reason})"
            self.stream.write(line + "\n")
            for warning in event.warnings:
                self.stream.write(f"  warning: {event.node_id}: {warning}\n")
            self.stream.flush()
