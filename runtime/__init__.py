"""Executing graphs: sessions, the executor, caches, events and the CLI."""

from animsynth.runtime.cache import DiskCache, MemoryCache
from animsynth.runtime.events import NodeFinished, NodeProgress, NodeStarted, RunRecorder
from animsynth.runtime.session import PlanItem, RunResult, Session

__all__ = ["DiskCache", "MemoryCache", "NodeFinished", "NodeProgress", "NodeStarted",
           "RunRecorder", "PlanItem", "RunResult", "Session"]
