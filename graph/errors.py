"""Exceptions of the engine, each carrying what a user needs to act on it."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a graph, at a location such as ``nodes.warp.params.weight``."""

    location: str
    message: str

    def __str__(self) -> str:
        return f"{self.location}: {self.message}"


class GraphError(Exception):
    """A graph that cannot run; carries every problem found, not just the first."""

    def __init__(self, problems: list[Problem], source: str | None = None) -> None:
        self.problems = list(problems)
        self.source = source
        prefix = f"{source}: " if source else ""
        super().__init__("\n".join(prefix + str(p) for p in self.problems))


class InputError(ValueError):
    """Bad input found while running (a file, a value): reported without a traceback."""


class UnhashableValueError(TypeError):
    """A value the engine cannot fingerprint, so it cannot be cached or compared."""


class NotSerializable(TypeError):
    """A value the disk cache cannot store; it stays in memory only."""


class NodeFailed(Exception):
    """A node's compute raised; names the node so the user knows where to look."""

    def __init__(self, node_id: str, type_id: str, error: BaseException, bad_input: bool) -> None:
        self.node_id = node_id
        self.type_id = type_id
        self.error = error
        self.bad_input = bad_input
        super().__init__(f"node '{node_id}' ({type_id}): {error}")


# Exceptions that mean "the input is bad" (exit code 2) rather than "animsynth has a bug".
# Exceptions that mean "the input is bad" (exit code 2) rather than "animsynth has a bug".
# MemoryError is among them because the work that exhausts memory is the work a graph's
# parameters asked for (frames, sizes): the user can act on it, a traceback helps no one.
# A library's own exception class joins them by a class attribute ``bad_input = True``,
# so that kernels need not import the engine to be understood by it.
INPUT_ERRORS: tuple[type[BaseException], ...] = (InputError, OSError, MemoryError)


def is_input_error(error: BaseException) -> bool:
    """Whether an exception means bad input (reported without a traceback, exit code 2)."""
    return isinstance(error, INPUT_ERRORS) or getattr(error, "bad_input", False) is True
