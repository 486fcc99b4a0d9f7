"""A YAML mapping file: the same tables and keys as the TOML one, read with PyYAML's safe loader.

PyYAML's node graph keeps where each key was written, so the mapping's problems name the same
lines as they do for TOML. A key written twice in one table is refused (YAML would keep the last
silently; TOML refuses it too), and so are anchors' merge keys, tags and other than a mapping at the
top: a mapping file holds plain tables, lists, strings and numbers.
"""

from __future__ import annotations

from typing import Any

from app.bridge.lines import KeyLines, dotted
from app.bridge.lines import Path as KeyPath


class YamlProblem(ValueError):
    """The text is not a YAML mapping file (its 1-based line, when known)."""

    def __init__(self, line: int | None, message: str) -> None:
        super().__init__(message)
        self.line, self.message = line, message


def read_yaml(text: str) -> tuple[dict[str, Any], KeyLines]:
    """The document of ``text`` and the line of each of its keys and list items.

    Raises :class:`YamlProblem` for a syntax error, a duplicated key or a top level that is not a
    table of tables.
    """
    try:
        import yaml
    except ImportError:  # the bridge extra brings it; say so rather than fail with a traceback
        raise YamlProblem(None, "a YAML mapping needs PyYAML: pip install 'resonance[bridge]'") from None
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        what = " ".join(str(x) for x in (exc.context, exc.problem) if x)
        raise YamlProblem(mark.line + 1 if mark is not None else None, f"not valid YAML: {what}") from None
    except yaml.YAMLError as exc:
        raise YamlProblem(None, f"not valid YAML: {exc}") from None
    if node is None:
        raise YamlProblem(None, "the mapping is empty")
    if not isinstance(node, yaml.MappingNode):
        raise YamlProblem(node.start_mark.line + 1, "a mapping file holds tables at its top "
                          "(broker:, service:, sources: …), not a list or a value")
    lines: dict[KeyPath, int] = {}
    _walk(node, (), lines, yaml)
    try:
        data = yaml.SafeLoader(text).get_single_data()
    except yaml.YAMLError as exc:  # composed above, so only a value that cannot be built (a bad timestamp)
        raise YamlProblem(None, f"not valid YAML: {exc}") from None
    return data, KeyLines.known(lines)


def _walk(node: Any, path: KeyPath, lines: dict[KeyPath, int], yaml: Any) -> None:
    if isinstance(node, yaml.MappingNode):
        first: dict[str, int] = {}
        for key, value in node.value:
            line = key.start_mark.line + 1
            if not isinstance(key, yaml.ScalarNode):
                raise YamlProblem(line, "a key is a plain name, not a list or a table")
            if key.tag == "tag:yaml.org,2002:merge":
                raise YamlProblem(line, "merge keys (<<) are not read: write each key out")
            name = key.value
            if name in first:
                raise YamlProblem(line, f"{dotted((*path, name))}: given twice (first at line {first[name]})")
            first[name] = line
            lines.setdefault((*path, name), line)
            _walk(value, (*path, name), lines, yaml)
    elif isinstance(node, yaml.SequenceNode):
        for index, item in enumerate(node.value):
            lines.setdefault((*path, index), item.start_mark.line + 1)
            _walk(item, (*path, index), lines, yaml)

