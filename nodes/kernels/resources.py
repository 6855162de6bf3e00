"""Memory the machine can still give: checked before work that allocates a lot."""

from __future__ import annotations

from animsynth.nodes.kernels.errors import InvalidInput


def available_memory() -> int | None:
    """Bytes of memory the system can still give this process, or None when unknown."""
    try:
        with open("/proc/meminfo") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def check_memory(nbytes: int, what: str) -> None:
    """Refuse, before allocating, work whose arrays would not fit in memory.

    Parameters
    ----------
    nbytes : int, what the work will allocate
    what : str, the work, for the message

    Raises
    ------
    InvalidInput
        when ``nbytes`` exceeds the memory available now.
    """
    available = available_memory()
    if available is not None and nbytes > available:
        raise InvalidInput(f"{what} needs {nbytes / 2**30:.1f} GB of memory but "
                           f"{available / 2**30:.1f} GB is available; use fewer frames or "
                           "a coarser mesh")
