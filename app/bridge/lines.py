"""Where each key of a TOML file is written: ``tomllib`` reads values but keeps no line numbers,
so the mapping's problems are placed by reading the text once more, line by line.

Only what a mapping file uses is understood: ``[table]`` and ``[[array]]`` headers (dotted and
quoted names too), ``key = value`` and dotted keys, inline tables on one line, and values that
run over several lines (arrays, multi-line strings), whose inner lines are skipped. A path that
cannot be placed falls back to the nearest enclosing key or table that can.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

#: a path into the parsed document: table names, keys and array indices
Path = tuple[str | int, ...]

_BARE = re.compile(r"[A-Za-z0-9_-]+")


def split_key(text: str) -> list[str] | None:
    """``a."b.c".d`` as ``["a", "b.c", "d"]``; ``None`` when it does not read as a key."""
    parts: list[str] = []
    i, n = 0, len(text)
    while True:
        while i < n and text[i] in " \t":
            i += 1
        if i >= n:
            return None
        if text[i] in "\"'":
            quote = text[i]
            end = text.find(quote, i + 1)
            while quote == '"' and end > 0 and text[end - 1] == "\\":
                end = text.find(quote, end + 1)
            if end < 0:
                return None
            parts.append(text[i + 1:end])
            i = end + 1
        else:
            found = _BARE.match(text, i)
            if not found:
                return None
            parts.append(found.group())
            i = found.end()
        while i < n and text[i] in " \t":
            i += 1
        if i >= n:
            return parts
        if text[i] != ".":
            return None
        i += 1


def _key_part(line: str) -> str | None:
    """The text before the first ``=`` that is outside quotes, or ``None``."""
    quote: str | None = None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote and (quote == "'" or line[i - 1] != "\\"):
                quote = None
        elif ch in "\"'":
            quote = ch
        elif ch == "=":
            return line[:i]
        elif ch == "#":
            return None
    return None


def _open_brackets(text: str) -> int:
    """How many ``[``/``{`` the value text leaves open (quotes and comments skipped)."""
    depth, quote, i = 0, None, 0
    while i < len(text):
        ch = text[i]
        if quote:
            if text.startswith(quote, i) and (len(quote) == 3 or text[i - 1] != "\\" or quote == "'"):
                i += len(quote) - 1
                quote = None
        elif text.startswith('"""', i) or text.startswith("'''", i):
            quote = text[i:i + 3]
            i += 2
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            break
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        i += 1
    return depth


def _opens_multiline_string(text: str) -> str | None:
    """The delimiter of a multi-line string the value text opens and does not close."""
    for delim in ('"""', "'''"):
        if text.count(delim) % 2 == 1:
            return delim
    return None


class KeyLines:
    """The line (1-based) of every table header and key of a TOML text."""

    def __init__(self, text: str) -> None:
        self.lines: dict[Path, int] = {}
        self._arrays: dict[tuple[str, ...], int] = {}
        self._read(text.splitlines())

    @classmethod
    def known(cls, lines: dict[Path, int]) -> KeyLines:
        """Lines already found by a reader that keeps them (the YAML mapping's): no text to read."""
        found = cls("")
        found.lines = dict(lines)
        return found

    def _resolve(self, names: Sequence[str]) -> Path:
        """A header's dotted name as a path, with the current index of every array of tables in it."""
        path: list[str | int] = []
        for k in range(len(names)):
            path.append(names[k])
            prefix = tuple(names[:k + 1])
            if prefix in self._arrays:
                path.append(self._arrays[prefix])
        return tuple(path)

    def _read(self, lines: list[str]) -> None:
        table: Path = ()
        skip_until: str | None = None  # a multi-line string's delimiter
        depth = 0  # brackets a multi-line value leaves open
        for number, raw in enumerate(lines, start=1):
            if skip_until is not None:
                if raw.count(skip_until) % 2 == 1:
                    skip_until = None
                continue
            if depth > 0:
                depth += _open_brackets(raw)
                continue
            line = raw.strip()
            if not line or line.startswith("#"):
                continue
            array = re.match(r"^\[\[(.+?)\]\]\s*(#.*)?$", line)
            header = re.match(r"^\[([^\[\]]+)\]\s*(#.*)?$", line)
            if array:
                names = split_key(array.group(1))
                if names is None:
                    continue
                key = tuple(names)
                self._arrays[key] = self._arrays.get(key, -1) + 1
                table = self._resolve(names)
                self.lines.setdefault(table[:-1], number)
                self.lines[table] = number
                continue
            if header:
                names = split_key(header.group(1))
                if names is None:
                    continue
                table = self._resolve(names)
                self.lines.setdefault(table, number)
                continue
            before = _key_part(line)
            if before is None:
                continue
            names = split_key(before)
            if names is None:
                continue
            path = table
            for name in names:
                path = (*path, name)
                self.lines.setdefault(path, number)
            value = line[len(before) + 1:]
            self._inline_keys(path, value, number)
            skip_until = _opens_multiline_string(value)
            if skip_until is None:
                depth = max(0, _open_brackets(value))

    def _inline_keys(self, path: Path, value: str, number: int) -> None:
        """The keys of an inline table written on the line (``fields = { a = 1, b = 2 }``)."""
        text = value.strip()
        if not text.startswith("{"):
            return
        for found in re.finditer(r"[{,]\s*([A-Za-z0-9_-]+)\s*=", text):
            self.lines.setdefault((*path, found.group(1)), number)

    def line_of(self, path: Path) -> int | None:
        """The line of ``path``, else of its nearest ancestor that has one."""
        probe = tuple(path)
        while probe:
            if probe in self.lines:
                return self.lines[probe]
            probe = probe[:-1]
        return None


def dotted(path: Path) -> str:
    """``("sources", 1, "unit")`` as ``sources[1].unit``."""
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out
