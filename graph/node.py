"""Node types: typed declarations around a ``compute`` function.

A node type is a class with a type id, an integer ``version``, typed input
and output ports, documented parameters and a ``compute`` that calls
kernels. The class is a declaration; instances in a graph are plain data
(:class:`animsynth.graph.model.NodeSpec`), so a graph can be saved, compared
and hashed without running anything.

``compute(ctx, **values)`` receives one keyword per connected input port and
one per parameter (names of ports and parameters must not collide) and
returns a dict of outputs by port name, or the bare value when the node has
one output.

Examples
--------
>>> from animsynth.graph import Node, Param, In, Out, types
>>> class Scale(Node):
...     '''Multiply a number by a factor.'''
...     type_id = "doc_scale"
...     inputs = {"x": In(types.Number)}
...     outputs = {"y": Out(types.Number)}
...     params = {"factor": Param("float", 2.0, range=(0, None), doc="multiplier")}
...     def compute(self, ctx, x, factor):
...         return x * factor
>>> Scale.params["factor"].check(-1.0)
'-1.0 is below the minimum 0'
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any as AnyValue
from typing import ClassVar

import numpy as np

from animsynth.graph.enums import StrEnum
from animsynth.graph.footprint import Written
from animsynth.graph.types import PortType

REQUIRED = object()
"""Default of a parameter the graph must set."""

PARAM_KINDS = ("float", "int", "bool", "str", "path", "output_path", "list", "json")


class CachePolicy(StrEnum):
    """How a node's outputs are cached (a node type's ``cache``, or a graph's ``"cache"``)."""

    DEFAULT = "default"          # looked up, kept in memory and on disk
    ALWAYS = "always"            # never looked up: computed at every run (a live preview)
    NEVER_STORE = "never_store"  # looked up and kept in memory, never written to disk


@dataclass(frozen=True)
class Param:
    """A node parameter: a JSON value with a kind, a default and a one-line doc.

    Parameters
    ----------
    kind : one of ``PARAM_KINDS``. ``path`` is a file, folder or glob the
        node reads, relative to the graph file; the engine keys the node on
        its content. ``output_path`` is a file the node writes.
    default : the value when the graph does not set it; ``REQUIRED`` if it must;
        None for an optional parameter that may stay unset.
    range : (low, high) inclusive bounds for numbers, either may be None.
    choices : the allowed values, for ``str``.
    items : the kind of each element, for ``list``.
    length : the number of elements, for ``list``, when fixed (an axis: 3).
    item_length : for a ``list`` of lists: each element is a list of this many
        values of kind ``items`` (spheres ``[x, y, z, radius]``: 4).
    doc : one line for the catalog.
    """

    kind: str
    default: AnyValue = REQUIRED
    range: tuple[float | None, float | None] | None = None
    choices: tuple | None = None
    items: str | None = None
    length: int | None = None
    item_length: int | None = None
    doc: str = ""

    def __post_init__(self) -> None:
        if self.kind not in PARAM_KINDS:
            raise ValueError(f"unknown parameter kind {self.kind!r}; use one of {PARAM_KINDS}")
        if self.choices is not None:
            object.__setattr__(self, "choices", tuple(self.choices))

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def coerce(self, value: AnyValue) -> AnyValue:
        """The canonical form of a valid value (ints given to a float become floats)."""
        if value is None:
            return None
        if self.kind == "float":
            return float(value)
        # Lists are copied whole, items as they are unless they are floats: a face-id list
        # (tens of thousands after some painting) is coerced at every run of its graph.
        if self.kind == "list" and self.item_length is not None:
            return [[float(v) for v in item] if self.items == "float" else list(item)
                    for item in value]
        if self.kind == "list":
            return [float(v) for v in value] if self.items == "float" else list(value)
        return value

    def check(self, value: AnyValue) -> str | None:
        """Why ``value`` is not valid for this parameter, or None when it is."""
        if value is None and self.default is None:
            return None  # an optional parameter left unset
        problem = _check_kind(self.kind, value)
        if problem:
            return problem
        if self.kind == "list" and self.length is not None and len(value) != self.length:
            return f"expected {self.length} values, got {len(value)}"
        if self.kind == "list" and self.item_length is not None:
            for i, item in enumerate(value):
                if not isinstance(item, list) or len(item) != self.item_length:
                    return f"item {i}: expected a list of {self.item_length} values"
                for j, element in enumerate(item):
                    problem = _check_kind(self.items, element) if self.items else None
                    if problem:
                        return f"item {i}[{j}]: {problem}"
        elif self.kind == "list" and self.items and not _all_of_kind(self.items, value):
            for i, item in enumerate(value):
                problem = _check_kind(self.items, item)
                if problem:
                    return f"item {i}: {problem}"
        if self.range is not None and self.kind in ("float", "int"):
            low, high = self.range
            if low is not None and value < low:
                return f"{value!r} is below the minimum {low}"
            if high is not None and value > high:
                return f"{value!r} is above the maximum {high}"
        if self.choices is not None and value not in self.choices:
            return f"{value!r} is not one of {list(self.choices)}"
        return None

    def describe(self) -> str:
        """The parameter's kind, default and limits in one line."""
        text = self.kind if not self.items else f"list of {self.items}"
        if self.item_length is not None:
            text = f"list of [{self.item_length} x {self.items}]"
        elif self.length is not None:
            text += f" ({self.length} values)"
        if not self.required:
            text += f", default {self.default!r}"
        else:
            text += ", required"
        if self.range is not None:
            low, high = self.range
            text += f", in [{'-inf' if low is None else low}, {'inf' if high is None else high}]"
        if self.choices is not None:
            text += f", one of {list(self.choices)}"
        return text


# Bounds on what a parameter value may hold, so that a hostile graph file cannot ask
# for unbounded work before a node has even looked at it.
MAX_NESTING = 16
MAX_ITEMS = 10_000_000
INT64 = (-(1 << 63), (1 << 63) - 1)
NAME_MAX = 255  # bytes in one file name on the usual file systems


def json_value_problem(value: AnyValue) -> str | None:
    """Why a JSON value cannot be a parameter: a NaN or infinite number, an integer
    beyond 64 bits, text that is not valid Unicode, nesting deeper than
    :data:`MAX_NESTING` or more than :data:`MAX_ITEMS` items; or None.

    Examples
    --------
    >>> json_value_problem([[0, 0, 0, float("nan")]])
    'item [0][3]: expected a finite number, got nan'
    >>> json_value_problem({"radius": 2 ** 70})
    "item ['radius']: 1180591620717411303424 does not fit in 64 bits"
    """
    if isinstance(value, list) and _flat_numbers(value):
        return _numbers_problem(value)
    stack, seen = [(value, "", 0)], 0
    while stack:
        item, where, depth = stack.pop()
        seen += 1
        if seen > MAX_ITEMS:
            return f"more than {MAX_ITEMS} items"
        prefix = f"item {where}: " if where else ""
        if isinstance(item, bool) or item is None:
            continue
        if isinstance(item, float) and not math.isfinite(item):
            return f"{prefix}expected a finite number, got {item!r}"
        if isinstance(item, int) and not INT64[0] <= item <= INT64[1]:
            return f"{prefix}{item} does not fit in 64 bits"
        if isinstance(item, str) and _not_unicode(item):
            return f"{prefix}text with a character that is not valid Unicode (a lone surrogate)"
        if isinstance(item, (list, dict)):
            if depth >= MAX_NESTING:
                return f"{prefix}nested more than {MAX_NESTING} levels deep"
            pairs = enumerate(item) if isinstance(item, list) else item.items()
            stack.extend((v, f"{where}[{k!r}]", depth + 1) for k, v in reversed(list(pairs)))
    return None


def _flat_numbers(values: list) -> bool:
    """Whether a list holds only ints and floats (not bools), as a face-id list does;
    such lists (20,000 ids after some painting) are checked in bulk."""
    return set(map(type, values)) <= {int, float}


def _numbers_problem(values: list) -> str | None:
    """:func:`json_value_problem` of a flat list of numbers, in a few passes at C speed."""
    if len(values) > MAX_ITEMS:
        return f"more than {MAX_ITEMS} items"
    integers = [v for v in values if type(v) is int] if float in set(map(type, values)) else values
    if integers and not (INT64[0] <= min(integers) and max(integers) <= INT64[1]):
        index = next(i for i, v in enumerate(values)
                     if type(v) is int and not INT64[0] <= v <= INT64[1])
        return f"item [{index}]: {values[index]} does not fit in 64 bits"
    if len(integers) < len(values):
        finite = np.isfinite(np.array([v for v in values if type(v) is float]))
        if not finite.all():
            index = [i for i, v in enumerate(values) if type(v) is float][int(np.argmin(finite))]
            return f"item [{index}]: expected a finite number, got {values[index]!r}"
    return None


def _not_unicode(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return True
    return False


def _check_kind(kind: str, value: AnyValue) -> str | None:
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"expected a number, got {_json_kind(value)}"
        if not math.isfinite(value):
            return f"expected a finite number, got {value!r}"
    elif kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            return f"expected an integer, got {_json_kind(value)}"
        if not INT64[0] <= value <= INT64[1]:
            return f"{value} does not fit in 64 bits"
    elif kind == "bool":
        if not isinstance(value, bool):
            return f"expected true or false, got {_json_kind(value)}"
    elif kind in ("str", "path", "output_path"):
        if not isinstance(value, str):
            return f"expected a string, got {_json_kind(value)}"
        if kind != "str" and not value:
            return "expected a path, got an empty string"
        if _not_unicode(value):
            return "text with a character that is not valid Unicode (a lone surrogate)"
        if kind != "str":
            if "\0" in value:
                return "a path cannot contain a NUL character"
            long = [part for part in value.replace("\\", "/").split("/")
                    if len(part.encode("utf-8")) > NAME_MAX]
            if long:
                return (f"the file name {long[0][:40]!r}... is longer than {NAME_MAX} bytes, "
                        "which file systems refuse")
    elif kind == "list":
        if not isinstance(value, list):
            return f"expected a list, got {_json_kind(value)}"
        return json_value_problem(value)
    elif kind == "json":
        return json_value_problem(value)
    return None


def _all_of_kind(kind: str, values: list) -> bool:
    """Whether every element is plainly of ``kind`` (checked in bulk; when not, the caller
    looks at each to say which one is wrong)."""
    types = set(map(type, values))
    if kind == "int":
        return types <= {int}
    if kind == "float":
        return types <= {int, float}
    if kind == "str":
        return types <= {str} and not any(map(_not_unicode, values))
    return False


def _json_kind(value: AnyValue) -> str:
    names = {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
             list: "a list", dict: "an object", type(None): "null"}
    return names.get(type(value), type(value).__name__)


@dataclass(frozen=True)
class In:
    """An input port. ``many`` inputs take a list of connections, in order."""

    type: PortType
    optional: bool = False
    many: bool = False
    doc: str = ""


@dataclass(frozen=True)
class Out:
    """An output port. ``memory_only`` values (factorizations) are never written to disk
    nor hashed by content: their fingerprint is the recipe that made them."""

    type: PortType
    memory_only: bool = False
    doc: str = ""


class Node:
    """Base class of node types; subclasses declare, :meth:`compute` computes.

    Class attributes
    ----------------
    type_id : str, the name used in graph files
    version : int, bumped whenever the algorithm's results change
    inputs, outputs : dict of port name -> :class:`In` / :class:`Out`
    params : dict of parameter name -> :class:`Param`
    cache : default :class:`CachePolicy` (or its value)
    """

    type_id: ClassVar[str] = ""
    version: ClassVar[int] = 1
    inputs: ClassVar[dict[str, In]] = {}
    outputs: ClassVar[dict[str, Out]] = {}
    params: ClassVar[dict[str, Param]] = {}
    cache: ClassVar[CachePolicy | str] = CachePolicy.DEFAULT

    def compute(self, ctx: Context, **values: AnyValue) -> AnyValue:
        raise NotImplementedError(f"node type {self.type_id!r} does not define compute")

    @classmethod
    def params_problem(cls, params: dict[str, AnyValue]) -> str | None:
        """What is wrong with a combination of parameter values, or None.

        Checked before anything runs, after each parameter passed its own
        checks; ``params`` holds every parameter, defaults included. Node
        types override it for rules across parameters or about a value's
        meaning (a file extension no writer knows).
        """
        return None

    @classmethod
    def written(cls, name: str, path: str) -> Written:
        """What the ``output_path`` parameter ``name`` writes when set to ``path``.

        ``path`` is absolute. By default the one file it names; node types
        whose outputs are groups of files (a frame sequence) override it, so
        that validation can refuse a run that would write over its own inputs
        and a sink whose files were deleted or changed runs again.
        """
        return Written((path,))

    @classmethod
    def summary(cls) -> str:
        """First line of the class docstring."""
        return (cls.__doc__ or "").strip().split("\n")[0]

    @classmethod
    def declaration_problems(cls) -> list[str]:
        """What is wrong with the declaration itself (checked at registration)."""
        problems = []
        if not cls.type_id or not isinstance(cls.type_id, str):
            problems.append("type_id must be a non-empty string")
        if not isinstance(cls.version, int) or cls.version < 1:
            problems.append("version must be a positive integer")
        if not cls.outputs:
            problems.append("a node needs at least one output port")
        clash = set(cls.inputs) & set(cls.params)
        if clash:
            problems.append(f"names used for both an input and a parameter: {sorted(clash)}")
        if cls.cache not in CachePolicy.values():
            problems.append(f"cache must be one of {CachePolicy.values()}")
        for name, param in cls.params.items():
            if not param.required and param.check(param.default):
                problems.append(f"default of {name}: {param.check(param.default)}")
        return problems

    @classmethod
    def default_output(cls) -> str:
        """The output a bare ``"node"`` reference means: the first declared one."""
        return next(iter(cls.outputs))


@dataclass
class Context:
    """What a running node may use besides its inputs: its id, a progress callback,
    and a list of warnings it reports."""

    node_id: str
    type_id: str
    report: AnyValue = None  # callable(done, total, message) or None
    warnings: list[str] = field(default_factory=list)

    def progress(self, done: int, total: int, message: str = "") -> None:
        """Tell the user how far a long node has got (e.g. frames solved)."""
        if self.report is not None:
            self.report(done, total, message)

    def warn(self, message: str) -> None:
        """Report a result that is valid but probably not what the user meant (an empty
        selection, weights that are all 0). The warning is kept with the node's cached
        outputs, so a cached node reports it again; it never changes the exit code."""
        if message not in self.warnings:
            self.warnings.append(message)
