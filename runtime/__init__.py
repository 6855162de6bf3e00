"""Executing graphs: sessions, the executor, caches, events and the CLI."""

from animsynth.runtime.cache import DiskCache, MemoryCache, Store
from animsynth.runtime.events import NodeFinished, NodeProgress, NodeStarted, RunRecorder, Status
from animsynth.runtime.records import RunRecords
from animsynth.runtime.resolver import Decision
from animsynth.runtime.session import PlanItem, RunResult, Session

__all__ = ["Decision", "DiskCache", "MemoryCache", "NodeFinished", "NodeProgress", "NodeStarted",
           "PlanItem", "RunRecorder", "RunRecords", "RunResult", "Session", "Status", "Store"]
