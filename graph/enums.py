"""String enums: closed sets of names (statuses, cache policies) that read as strings.

A member is a ``str`` equal to its value, so JSON output (``--report``,
``plan --json``, the studio's messages), f-strings and comparisons with the
plain strings of graph files and older callers all see the value, while
code names the member and a misspelt name fails at import, not at run time.
(:class:`enum.StrEnum` does this from Python 3.11; animsynth supports 3.10.)

>>> class Colour(StrEnum):
...     RED = "red"
>>> Colour.RED == "red", f"{Colour.RED}", Colour("red") is Colour.RED, {"a": Colour.RED}
(True, 'red', True, {'a': 'red'})
"""

from __future__ import annotations

from enum import Enum
from typing import TypeVar

_E = TypeVar("_E", bound="StrEnum")


class StrEnum(str, Enum):
    """An enum whose members are their string values wherever a string is wanted."""

    def __str__(self) -> str:
        return self.value

    def __repr__(self) -> str:
        # Shown in dicts of statuses, where the plain string reads best.
        return repr(self.value)

    @classmethod
    def parse(cls: type[_E], text: str, what: str) -> _E:
        """The member named by ``text``.

        Raises
        ------
        ValueError
            naming ``what`` and every allowed value, for anything else.
        """
        try:
            return cls(text)
        except ValueError:
            raise ValueError(f"{what} must be one of {cls.values()}, not {text!r}") from None

    @classmethod
    def values(cls) -> list[str]:
        """Every member's value, in declaration order."""
        return [member.value for member in cls]
