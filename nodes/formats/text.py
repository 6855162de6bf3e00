"""Bulk tokenizing and number parsing of text mesh files with numpy.

Text formats (OBJ, OFF, ASCII PLY, marker files) are split into
whitespace-separated tokens in one pass over the file's bytes: a byte mask of
whitespace (and of ``#`` comments where the format has them) gives every
token's start and end offset and its line number, all as arrays. Readers then
select tokens with index arithmetic and convert them to numbers in a few numpy
calls, so no reader loops over lines in Python. Numbers are converted in groups
of similar length (see :meth:`Tokens.parse`), so the memory used stays within a
few times the file's size whatever its tokens, and a token longer than
``MAX_NUMBER_LENGTH`` where a number belongs is rejected. Errors name the file
and the line of the offending token.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from animsynth.nodes.formats.common import PathLike
from animsynth.nodes.kernels.errors import InvalidInput

_WHITESPACE = np.zeros(256, dtype=bool)
_WHITESPACE[list(b" \t\r\n\v\f")] = True
_NEWLINE = ord("\n")
_HASH = ord("#")
_BANG = ord("!")
# No writer prints a number longer than this (float64 needs at most 24 characters).
MAX_NUMBER_LENGTH = 128
_WIDTHS = (8, 16, 32, 64, MAX_NUMBER_LENGTH)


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

    @cached_property
    def _padded(self) -> np.ndarray:
        """The file's bytes followed by ``MAX_NUMBER_LENGTH`` zeros, so that a window of any
        width up to that limit can start at every token."""
        return np.concatenate([self.buf, np.zeros(MAX_NUMBER_LENGTH, dtype=np.uint8)])

    def parse(
        self, indices: np.ndarray, dtype: type, what: str, ends: np.ndarray | None = None
    ) -> np.ndarray:
        """Convert the given tokens to numbers, a few numpy calls whatever their lengths.

        Tokens are grouped by length into widths of 8, 16, 32, 64 and 128 bytes and each
        group is converted as one fixed-width bytes array, so memory and time stay within
        a few times the tokens' total length (no array is as wide as the longest token).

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
            naming the line of the first token that is not a number, or that is longer
            than ``MAX_NUMBER_LENGTH`` bytes (no writer prints such numbers: the file is
            corrupt).
        """
        indices = np.asarray(indices, dtype=np.int64)
        values = np.zeros(len(indices), dtype=dtype)
        if len(indices) == 0:
            return values
        starts = self.starts[indices]
        lengths = (self.ends[indices] if ends is None else ends) - starts
        too_long = np.flatnonzero(lengths > MAX_NUMBER_LENGTH)
        if len(too_long):
            i = too_long[0]
            raise self.error(indices[i], f"{what} '{self.text(indices[i])}...' is {lengths[i]} "
                                         f"characters long; numbers have at most "
                                         f"{MAX_NUMBER_LENGTH} (corrupt file: repair or re-export it)")
        first_bad = len(indices)
        for narrowest, width in zip((0, *_WIDTHS[:-1]), _WIDTHS):
            chosen = np.flatnonzero((lengths > narrowest) & (lengths <= width))
            if len(chosen) == 0:
                continue
            strings = self._fixed_width(starts[chosen], lengths[chosen], width)
            try:
                values[chosen] = strings.astype(dtype)
            except (ValueError, OverflowError):
                first_bad = min(first_bad, int(chosen[_first_unparsable(strings, dtype)]))
        if first_bad < len(indices):
            i = indices[first_bad]
            token = self.buf[starts[first_bad] : starts[first_bad] + min(lengths[first_bad], 40)]
            text = token.tobytes().decode("utf-8", errors="replace")
            raise self.error(i, f"{what} '{text}' is not a valid number")
        return values

    def _fixed_width(self, starts: np.ndarray, lengths: np.ndarray, width: int) -> np.ndarray:
        """Tokens as a fixed-width bytes array.

        Parameters
        ----------
        starts, lengths : (c,) int arrays, each length in 1..width
        width : int, at most ``MAX_NUMBER_LENGTH``

        Returns
        -------
        (c,) ``S{width}`` array; a NUL byte inside a token becomes ``!``, so that it fails
        to convert instead of ending the string early.
        """
        windows = sliding_window_view(self._padded, width)[starts]
        inside = np.arange(width) < lengths[:, None]
        windows = np.where(inside, np.where(windows == 0, _BANG, windows), 0).astype(np.uint8)
        return windows.view(f"S{width}").reshape(-1)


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


def tokenize(data: bytes, path: PathLike, comments: bool, first_line: int = 1) -> Tokens:
    """Split a text file into whitespace-separated tokens.

    Parameters
    ----------
    data : bytes, the file's content (or the part of it after a header)
    path : the file, for messages
    comments : bool, whether ``#`` starts a comment that runs to the end of its line
    first_line : int, the line number of the first byte of ``data`` in the file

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
    lines = np.searchsorted(newlines, starts) + first_line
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
