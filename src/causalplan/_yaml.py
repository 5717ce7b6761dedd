"""Reading YAML input files with errors that name the file and the line.

Every YAML input (object files, experiment configs) goes through :class:`StrictLoader`: the
safe loader, plus a duplicate mapping key is an error (YAML forbids it; PyYAML keeps the last
one silently) and so is nesting deeper than :data:`~causalplan.limits.MAX_YAML_DEPTH`. Files
must be UTF-8 and at most :data:`~causalplan.limits.MAX_YAML_BYTES` long.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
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

    def compose_node(self, parent: Node | None, index: Any) -> Node:
        # Typed through Any: types-PyYAML before 6.0.12.20261223 says the parent returns ``Node | None``,
        # later ones ``Node`` (it always returns a node); either stub accepts this override.
        self._depth += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                mark = self.peek_event().start_mark
                raise InputLimitError(f"nested more than {MAX_YAML_DEPTH} levels deep", mark.line + 1)
            node: Any = super().compose_node(parent, index)
            return node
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
# YAML 1.1 (PyYAML) reads 1e-3 and 1e3 as text, having no dot; YAML 1.2 and people read numbers
StrictLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"), list("-+0123456789")
)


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


#: Bytes read at a time by :func:`read_text_line`.
_CHUNK = 64 * 1024
#: The characters :meth:`str.splitlines` ends a line at.
_LINE_ENDS = frozenset("\n\r\v\f\x1c\x1d\x1e\x85\u2028\u2029")


def read_text_line(
    path: Path, error: type[CausalplanError], line: int, *, max_bytes: int, encoding: str = "utf-8"
) -> tuple[str | None, int]:
    """Line ``line`` (from 1) of ``path``, read as it comes: the file is read up to that line only, and holds at
    most one line in memory. Returns (the line, or None when the file has fewer; the lines counted — all of them
    when the line is not there). Lines end as :meth:`str.splitlines` ends them. The rules of
    :func:`read_text_file`: a regular file, UTF-8 (``encoding``), at most ``max_bytes`` read, else ``error``."""
    import codecs

    source = str(path)
    decoder = codecs.getincrementaldecoder(encoding)()
    count, offset, pending = 0, 0, ""
    try:
        if not stat.S_ISREG(path.stat().st_mode):
            raise error(f"{source}: not a regular file (a directory, device or pipe); give a file")
        with path.open("rb") as f:
            while True:
                data = f.read(_CHUNK)
                if offset + len(data) > max_bytes:
                    raise error(f"{source}: line {line} is past the first {max_bytes / 2**20:g} MiB of the file "
                                "(the limit for an input file)")
                try:
                    pending += decoder.decode(data, final=not data)
                except UnicodeDecodeError as exc:  # exc.object: the bytes the decoder held back, and this read
                    at = offset + len(data) - len(exc.object) + exc.start
                    raise error(f"{source}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {at}); "
                                "save the file as UTF-8") from None
                offset += len(data)
                pieces = pending.splitlines(keepends=True)
                pending = ""
                if data and pieces and (pieces[-1][-1] not in _LINE_ENDS or pieces[-1].endswith("\r")):
                    pending = pieces.pop()  # no line end yet, or a CR whose LF may come next: read on
                for piece in pieces:
                    count += 1
                    if count == line:
                        return piece.splitlines()[0], count
                if not data:
                    return None, count
    except (OSError, RuntimeError) as exc:
        raise error(f"{source}: cannot read the file ({getattr(exc, 'strerror', None) or exc})") from None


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


def exists_message(path: Path) -> str:
    """The one line for an output file that exists and may not be overwritten."""
    return f"{path}: the file exists and is not overwritten; give another --out, or --force to replace it"


def write_text_atomic(
    path: str | Path, text: str, *, overwrite: bool = True, error: type[CausalplanError]
) -> Path:
    """Write ``text`` (UTF-8) to ``path`` through a temporary file beside it and a rename, so that a
    crash leaves the old file or the new one, never half a file.

    ``overwrite`` False: an existing ``path`` is refused (``error`` naming it, :func:`exists_message`),
    also one that appears while the text is written (the new file is hard-linked into place, which
    fails if the name is taken). A replaced file keeps its permissions; a new one gets the umask's.
    Only a regular file is replaced (a folder, device or pipe is refused). Failures raise ``error``.
    """
    path = Path(path)
    try:
        st: os.stat_result | None = os.stat(path)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise error(f"{path}: cannot write the file ({exc.strerror or exc})") from None
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise error(f"{path}: not a regular file (a folder, device or pipe); give a file")
    if st is not None and not overwrite:
        raise error(exists_message(path))
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        if st is not None:
            os.chmod(tmp, stat.S_IMODE(st.st_mode))
        if overwrite:
            os.replace(tmp, path)
        else:
            try:
                os.link(tmp, path)
            except FileExistsError:
                raise error(exists_message(path)) from None
            except OSError:  # no hard links on this file system: check, then rename
                if path.exists():
                    raise error(exists_message(path)) from None
                os.replace(tmp, path)
    except OSError as exc:
        raise error(f"{path}: cannot write the file ({exc.strerror or exc})") from None
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)  # left after a hard link or a failure
    return path
