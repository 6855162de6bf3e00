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


class NodeFailed(Exception):
    """A node's compute raised; names the node so the user knows where to look."""

    def __init__(self, node_id: str, type_id: str, error: BaseException, bad_input: bool) -> None:
        self.node_id = node_id
        self.type_id = type_id
        self.error = error
        self.bad_input = bad_input
        super().__init__(f"node '{node_id}' ({type_id}): {error}")


# Exceptions that mean "the input is bad" (exit code 2) rather than "animsynth has a bug".
# MemoryError is there because the work that exhausts memory is the work a graph's
# parameters asked for (frames, sizes): the user can act on it, and a traceback helps no one.
INPUT_ERRORS: list[type[BaseException]] = [InputError, OSError, MemoryError]


def treat_as_input_error(error_type: type[BaseException]) -> None:
    """Report exceptions of this type as bad input: no traceback, exit code 2."""
    if error_type not in INPUT_ERRORS:
        INPUT_ERRORS.append(error_type)
