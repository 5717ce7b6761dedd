"""Reading YAML input files with errors that name the file and the line.

Every YAML input (object files, experiment configs) goes through :class:`StrictLoader`: the
safe loader, plus a duplicate mapping key is an error (YAML forbids it; PyYAML keeps the last
one silently) and so is nesting deeper than :data:`~causalplan.limits.MAX_YAML_DEPTH`. Files
must be UTF-8 and at most :data:`~causalplan.limits.MAX_YAML_BYTES` long.
"""

from __future__ import annotations

import stat
from pathlib import Path
from typing import Any

import yaml
from yaml.nodes import MappingNode, Node, ScalarNode

from causalplan.errors import CausalplanError
from causalplan.limits import MAX_YAML_BYTES, MAX_YAML_DEPTH, MAX_YAML_NODES

_MERGE_TAG = "tag:yaml.org,2002:merge"


class InputLimitError(yaml.YAMLError):
    """A YAML document that breaks one of causalplan's rules (duplicate key, too deep)."""

    def __init__(self, problem: str, line: int | None):
        super().__init__(problem)
        self.problem = problem
        self.line = line


class StrictLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that rejects duplicate mapping keys, very deep nesting, aliases that expand
    to more than :data:`~causalplan.limits.MAX_YAML_NODES` nodes (a "billion laughs" document is a few
    hundred bytes: its aliases share one object, but printing or walking it expands them), and
    integers longer than Python converts (4,300 digits)."""

    _depth = 0

    def compose_node(self, parent: Node | None, index: Any) -> Node | None:
        self._depth += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                mark = self.peek_event().start_mark
                raise InputLimitError(f"nested more than {MAX_YAML_DEPTH} levels deep", mark.line + 1)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: MappingNode, deep: bool = False) -> dict[Any, Any]:
        if isinstance(node, MappingNode):
            first: dict[Any, int] = {}
            for key_node, _ in node.value:
                if key_node.tag == _MERGE_TAG or not isinstance(key_node, ScalarNode):
                    continue
                key = self.construct_object(key_node, deep=True)
                line = key_node.start_mark.line + 1
                if key in first:
                    raise InputLimitError(f"duplicate key {key!r} (first on line {first[key]})", line)
                first[key] = line
        return super().construct_mapping(node, deep=deep)


    def construct_yaml_int(self, node: ScalarNode) -> int:
        try:
            return int(super().construct_yaml_int(node))
        except ValueError:  # Python's limit on int-from-text conversion
            line = node.start_mark.line + 1
            raise InputLimitError(f"integer of {len(str(node.value)):,} characters is too long", line) from None


StrictLoader.add_constructor("tag:yaml.org,2002:int", StrictLoader.construct_yaml_int)


def _expanded_nodes(node: Node, memo: dict[int, int]) -> int:
    """How many nodes ``node`` is with every alias expanded (an alias is the very node it names)."""
    key = id(node)
    if key not in memo:
        memo[key] = 1  # a node that contains itself (a recursive alias) counts once
        if isinstance(node, MappingNode):
            memo[key] = 1 + sum(_expanded_nodes(k, memo) + _expanded_nodes(v, memo) for k, v in node.value)
        elif isinstance(node.value, list):
            memo[key] = 1 + sum(_expanded_nodes(child, memo) for child in node.value)
    return memo[key]


def load_yaml_text(text: str) -> Any:
    """Parse YAML text with :class:`StrictLoader` (raises ``yaml.YAMLError``, or RecursionError)."""
    loader = StrictLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        if _expanded_nodes(node, {}) > MAX_YAML_NODES:
            raise InputLimitError(f"more than {MAX_YAML_NODES:,} values once its aliases (*name) are expanded", None)
        return loader.construct_document(node)
    finally:
        loader.dispose()


def yaml_error_message(exc: yaml.YAMLError) -> str:
    """``line N: what`` for a YAML error, on one line."""
    if isinstance(exc, InputLimitError):
        at = f"line {exc.line}: " if exc.line else ""
        return f"{at}{exc.problem}"
    mark = getattr(exc, "problem_mark", None)
    at = f"line {mark.line + 1}" if mark is not None else "YAML"
    problem = " ".join(str(getattr(exc, "problem", None) or exc).split())
    return f"{at}: not valid YAML ({problem})"


def read_text_file(path: Path, error: type[CausalplanError], *, max_bytes: int | None = None, encoding: str = "utf-8") -> str:
    """The text of ``path``; unreadable, too large or non-UTF-8 content raises ``error`` naming the file.

    Only a regular file is read (a FIFO would block, ``/dev/zero`` never ends: their size is 0), and
    never more than ``max_bytes`` + 1 bytes of it, whatever its size said."""
    source = str(path)
    try:
        if not stat.S_ISREG(path.stat().st_mode):
            raise error(f"{source}: not a regular file (a directory, device or pipe); give a file")
        with path.open("rb") as f:
            data = f.read() if max_bytes is None else f.read(max_bytes + 1)
        if max_bytes is not None and len(data) > max_bytes:
            raise error(f"{source}: the file is larger than {max_bytes / 2**20:g} MiB (the limit for an input file)")
    except (OSError, RuntimeError) as exc:  # RuntimeError: a symlink loop in older Pythons
        raise error(f"{source}: cannot read the file ({getattr(exc, 'strerror', None) or exc})") from None
    try:
        return data.decode(encoding)
    except UnicodeDecodeError as exc:
        raise error(
            f"{source}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); save the file as UTF-8"
        ) from None


def read_yaml_mapping(path: Path, error: type[CausalplanError], expected: str) -> dict[str, Any]:
    """The YAML mapping in ``path``; unreadable, invalid or non-mapping content raises ``error``.

    ``expected`` completes "must be a YAML mapping with ..." in the message.
    """
    source = str(path)
    text = read_text_file(path, error, max_bytes=MAX_YAML_BYTES)
    try:
        raw = load_yaml_text(text)
    except yaml.YAMLError as exc:
        raise error(f"{source}: {yaml_error_message(exc)}") from None
    except RecursionError:
        raise error(f"{source}: nested too deeply (at most {MAX_YAML_DEPTH} levels)") from None
    if not isinstance(raw, dict):
        raise error(f"{source}: the file must be a YAML mapping with {expected}")
    return raw
