"""Bulk tokenizing and number parsing of text mesh files with numpy.

Text formats (OBJ, OFF, ASCII PLY, marker files) are split into
whitespace-separated tokens in one pass over the file's bytes: a byte mask of
whitespace (and of ``#`` comments where the format has them) gives every
token's start and end offset and its line number, all as arrays. Readers then
select tokens with index arithmetic and convert them to numbers in one numpy
call, so no reader loops over lines in Python. Errors name the file and the
line of the offending token.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from animsynth.nodes.errors import InvalidInput
from animsynth.nodes.formats.common import PathLike

_WHITESPACE = np.zeros(256, dtype=bool)
_WHITESPACE[list(b" \t\r\n\v\f")] = True
_NEWLINE = ord("\n")
_HASH = ord("#")
_SPACE = ord(" ")


@dataclass(frozen=True, eq=False)
class Tokens:
    """The whitespace-separated tokens of a text file.

    Attributes
    ----------
    path : the file, for messages
    buf : (L,) uint8 array, the file's bytes
    starts, ends : (t,) int64 arrays; token i is ``buf[starts[i]:ends[i]]``
    lines : (t,) int64 array, 1-based line number of every token
    """

    path: PathLike
    buf: np.ndarray
    starts: np.ndarray
    ends: np.ndarray
    lines: np.ndarray

    def __len__(self) -> int:
        return len(self.starts)

    def text(self, i: int) -> str:
        """Token ``i`` as a string for messages, shortened if long."""
        raw = self.buf[self.starts[i] : min(self.ends[i], self.starts[i] + 40)].tobytes()
        return raw.decode("utf-8", errors="replace")

    def error(self, i: int, message: str) -> InvalidInput:
        """An InvalidInput naming the file and the line of token ``i``."""
        return InvalidInput(f"{self.path}: line {int(self.lines[i])}: {message}")

    def statements(self) -> tuple[np.ndarray, np.ndarray]:
        """Group tokens by line: the first token and the token count of every non-empty line.

        Returns
        -------
        first : (s,) int64 array, index of the first token of each non-empty line
        count : (s,) int64 array, number of tokens on that line
        """
        new_line = np.ones(len(self), dtype=bool)
        new_line[1:] = self.lines[1:] != self.lines[:-1]
        first = np.flatnonzero(new_line)
        count = np.diff(np.append(first, len(self)))
        return first, count

    def is_word(self, indices: np.ndarray, word: bytes) -> np.ndarray:
        """Which of the given tokens are exactly ``word``.

        Parameters
        ----------
        indices : (q,) int array of token indices
        word : bytes, a short keyword such as ``b"v"``

        Returns
        -------
        (q,) bool array
        """
        starts = self.starts[indices]
        match = (self.ends[indices] - starts) == len(word)
        last = len(self.buf) - 1
        for offset, char in enumerate(word):
            match &= self.buf[np.minimum(starts + offset, last)] == char
        return match

    def parse(
        self, indices: np.ndarray, dtype: type, what: str, ends: np.ndarray | None = None
    ) -> np.ndarray:
        """Convert the given tokens to numbers in one call.

        Parameters
        ----------
        indices : (q,) int array of token indices, in the order wanted
        dtype : numpy dtype, np.float64 or np.int64
        what : str, what the tokens are, for the message ("vertex coordinate")
        ends : (q,) int array, optional end offsets that cut tokens short
            (OBJ's ``v/vt/vn``), each greater than its token's start

        Returns
        -------
        (q,) array of ``dtype``

        Raises
        ------
        InvalidInput
            naming the line of the first token that is not a number.
        """
        indices = np.asarray(indices, dtype=np.int64)
        if len(indices) == 0:
            return np.zeros(0, dtype=dtype)
        starts = self.starts[indices]
        ends = self.ends[indices] if ends is None else ends
        # Blank out every byte outside the chosen tokens, then let bytes.split cut them in C.
        inside = np.zeros(len(self.buf) + 1, dtype=np.int8)
        inside[starts] += 1
        inside[ends] -= 1
        keep = np.cumsum(inside[:-1], dtype=np.int8).astype(bool)
        strings = np.array(np.where(keep, self.buf, _SPACE).tobytes().split())
        try:
            return strings.astype(dtype)
        except (ValueError, OverflowError):
            bad = _first_unparsable(strings, dtype)
            token = bytes(strings[bad]).decode("utf-8", errors="replace")[:40]
            raise self.error(indices[bad], f"{what} '{token}' is not a valid number") from None


def _first_unparsable(strings: np.ndarray, dtype: type) -> int:
    """Index of the first string that does not convert, by bisection (O(log q) numpy calls).

    Parameters
    ----------
    strings : (q,) bytes array, at least one of which does not convert
    dtype : the target numpy dtype

    Returns
    -------
    int
    """
    low, high = 0, len(strings)  # invariant: the first bad string is in [low, high)
    while high - low > 1:
        middle = (low + high) // 2
        try:
            strings[low:middle].astype(dtype)
            low = middle
        except (ValueError, OverflowError):
            high = middle
    return low


def tokenize(data: bytes, path: PathLike, comments: bool) -> Tokens:
    """Split a text file into whitespace-separated tokens.

    Parameters
    ----------
    data : bytes, the file's content
    path : the file, for messages
    comments : bool, whether ``#`` starts a comment that runs to the end of its line

    Returns
    -------
    Tokens
    """
    buf = np.frombuffer(data, dtype=np.uint8)
    newlines = np.flatnonzero(buf == _NEWLINE)
    blank = _WHITESPACE[buf]
    if comments:
        blank |= _comment_mask(buf, newlines)
    # A token starts where a blank byte is followed by a non-blank one, and ends at the reverse.
    padded = np.zeros(len(buf) + 2, dtype=np.int8)
    padded[1:-1] = ~blank
    edges = np.diff(padded)
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1)
    lines = np.searchsorted(newlines, starts) + 1
    return Tokens(path=path, buf=buf, starts=starts, ends=ends, lines=lines)


def _comment_mask(buf: np.ndarray, newlines: np.ndarray) -> np.ndarray:
    """Bytes from the first ``#`` of each line to that line's end.

    Parameters
    ----------
    buf : (L,) uint8 array
    newlines : (w,) int array, offsets of the newline bytes

    Returns
    -------
    (L,) bool array
    """
    hashes = np.flatnonzero(buf == _HASH)
    line = np.searchsorted(newlines, hashes)
    first_on_line = np.ones(len(hashes), dtype=bool)
    first_on_line[1:] = line[1:] != line[:-1]
    hashes, line = hashes[first_on_line], line[first_on_line]
    line_ends = np.append(newlines, len(buf))[line]
    inside = np.zeros(len(buf) + 1, dtype=np.int8)
    inside[hashes] = 1
    inside[line_ends] -= 1
    return np.cumsum(inside[:-1], dtype=np.int8).astype(bool)
