"""MQTT topic filters with named captures: ``plant/unit3/{component}/crack`` subscribes to
``plant/unit3/+/crack`` and reads the third level of a matching topic as ``component``."""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass

_CAPTURE = re.compile(r"^\{([A-Za-z_][A-Za-z0-9_]*)\}$")


@dataclass(frozen=True)
class TopicPattern:
    """A topic filter of the mapping: levels that are literal, ``+``, ``#`` (last only) or ``{name}``."""

    text: str
    levels: tuple[str, ...]
    #: level index -> capture name
    captures: tuple[tuple[int, str], ...]

    @classmethod
    def parse(cls, text: str) -> TopicPattern:
        """The pattern, or a ``ValueError`` saying what is wrong with it."""
        if not text:
            raise ValueError("a topic filter cannot be empty")
        if "\x00" in text or len(text.encode("utf-8")) > 65535:
            raise ValueError("a topic filter holds no NUL character and at most 65,535 bytes")
        levels = tuple(text.split("/"))
        captures: list[tuple[int, str]] = []
        for i, level in enumerate(levels):
            found = _CAPTURE.match(level)
            if found:
                name = found.group(1)
                if any(name == other for _, other in captures):
                    raise ValueError(f"the capture {{{name}}} appears twice in {text!r}")
                captures.append((i, name))
                continue
            if level == "#":
                if i != len(levels) - 1:
                    raise ValueError(f"'#' must be the last level of {text!r}")
                continue
            if level == "+":
                continue
            if "+" in level or "#" in level or "{" in level or "}" in level:
                raise ValueError(f"the level {level!r} of {text!r} mixes a wildcard or capture with other text; "
                                 "'+', '#' and '{name}' stand for whole levels")
        return cls(text, levels, tuple(captures))

    @property
    def filter(self) -> str:
        """The MQTT subscription filter (each capture a ``+``)."""
        return "/".join("+" if _CAPTURE.match(level) else level for level in self.levels)

    @property
    def capture_names(self) -> tuple[str, ...]:
        return tuple(name for _, name in self.captures)

    def match(self, topic: str) -> dict[str, str] | None:
        """The captures of ``topic`` when the filter matches it (MQTT's rules: ``#`` matches its parent
        level too, and a wildcard in the first level never matches a ``$`` topic), else ``None``."""
        parts = topic.split("/")
        names = dict(self.captures)
        if topic.startswith("$") and (self.levels[0] in ("+", "#") or 0 in names):
            return None
        got: dict[str, str] = {}
        for i, level in enumerate(self.levels):
            if level == "#":
                return got
            if i >= len(parts):
                return None
            if i in names:
                got[names[i]] = parts[i]
            elif level != "+" and level != parts[i]:
                return None
        return got if len(parts) == len(self.levels) else None


def validate_publish_topic(text: str) -> None:
    """A topic the bridge publishes to: no wildcards, not empty."""
    if not text or "+" in text or "#" in text or "\x00" in text:
        raise ValueError(f"{text!r} is not a topic to publish to: no '+' or '#', not empty")


_PLACEHOLDER = re.compile(r"\{([^{}]*)\}")


@dataclass(frozen=True)
class TopicTemplate:
    """A topic the bridge publishes results to, with placeholders such as ``{asset}`` that each
    message fills in (``resonance/{tenant}/{asset}/{component}/rul``)."""

    text: str
    #: the placeholders it uses, in order of appearance
    names: tuple[str, ...]

    @classmethod
    def parse(cls, text: str, allowed: tuple[str, ...]) -> TopicTemplate:
        """The template, or a ``ValueError`` saying what is wrong with it: an unknown or empty
        placeholder, a brace outside one, a wildcard, an empty topic."""
        if not text:
            raise ValueError("a topic to publish to cannot be empty")
        if "+" in text or "#" in text or "\x00" in text:
            raise ValueError(f"{text!r} is not a topic to publish to: no '+', '#' or NUL")
        known = ", ".join("{" + a + "}" for a in allowed)
        names: list[str] = []
        for found in _PLACEHOLDER.finditer(text):
            name = found.group(1)
            if name not in allowed:
                close = difflib.get_close_matches(name, allowed, n=1)
                hint = f" (did you mean {{{close[0]}}}?)" if close else ""
                what = "an empty placeholder {}" if not name else f"the unknown placeholder {{{name}}}"
                raise ValueError(f"{what} in {text!r}{hint}; this topic may use {known}")
            names.append(name)
        if "{" in _PLACEHOLDER.sub("", text) or "}" in _PLACEHOLDER.sub("", text):
            raise ValueError(f"{text!r} has a brace outside a placeholder; write whole placeholders, {known}")
        return cls(text, tuple(names))

    def render(self, values: dict[str, str]) -> str:
        """The topic for ``values`` (every placeholder of the template must have one)."""
        return _PLACEHOLDER.sub(lambda found: values[found.group(1)], self.text)


def check_topic_value(name: str, value: str) -> None:
    """A value a template puts into a topic: not empty, no level separator, wildcard or NUL
    (``ValueError`` otherwise), so a rendered topic has the levels its template shows."""
    if not value or any(ch in value for ch in "/+#\x00"):
        raise ValueError(f"the {name} {value!r} cannot go into a topic: not empty, no '/', '+', '#' or NUL")
