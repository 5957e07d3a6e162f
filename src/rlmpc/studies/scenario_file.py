"""A scenario file's text read into plain data, with the work bounded by the file's size.

This is what stands in front of the schema (:mod:`rlmpc.studies.schema`): files are
untrusted input. Invariant: the work done on a file is bounded by its size (at most
:data:`~rlmpc.limits.MAX_FILE_BYTES`), whatever it holds: only a regular file is read (a FIFO
would block the open), nesting is bounded by :data:`~rlmpc.limits.MAX_NESTING` while
parsing, an integer Python will not convert (past 4300 digits) is found from the text, YAML is
read by ``safe_load`` rules (no tag runs code) with merge keys bounded by
:data:`~rlmpc.limits.MAX_YAML_MERGED`, and a syntax error is one line naming the line and
quoting it, abbreviated. A YAML alias bomb stays shared references here; what reads it
later (the schema's length checks, :func:`~rlmpc._checks.show`) never walks it whole.
"""

from __future__ import annotations

import functools
import os
import re
import tomllib
from pathlib import Path
from typing import Any

from .. import limits
from .._checks import show
from ..errors import ScenarioError
from ..model.path_files import read_regular_file
from .schema import TABLES

__all__ = ["SUFFIXES", "abbreviated", "read_scenario_data", "source_name"]

SUFFIXES = (".toml", ".yaml", ".yml")
_INTEGER_TOO_LONG = "an integer of more than 4300 digits (Python reads no longer ones)"


def abbreviated(text: str, limit: int = limits.SHOWN_CHARACTERS) -> str:
    """A line of the file or a parser's message: one line of at most ``limit`` characters."""
    line = " ".join(text.split())
    return line if len(line) <= limit else line[:limit] + f"... ({len(line)} characters)"


def _syntax_error(source: str, text: str, kind: str, line: int | None, column: int | None,
                  problem: str) -> ScenarioError:
    where = ""
    if line is not None:
        start = 0
        for _ in range(line - 1):  # the line without splitting the whole file
            start = text.find("\n", start) + 1
            if start == 0:
                break
        end = text.find("\n", start)
        snippet = abbreviated(text[start:end if end >= 0 else len(text)]) if start or \
            line == 1 else ""
        where = f" at line {line}" + (f", column {column}" if column else "") + (
            f" ({snippet})" if snippet else "")
    return ScenarioError(f"{source}: malformed {kind}{where}: {abbreviated(problem, 200)}; "
                         f"allowed: valid {kind} with the tables {', '.join(TABLES)}")


def _too_deep(source: str, text: str, kind: str) -> ScenarioError:
    """The nesting error, built from the text (never from the too-deep data)."""
    line = None
    for number, content in enumerate(text.split("\n"), 1):  # the first line that opens many
        if content.count("[") + content.count("{") > limits.MAX_NESTING:
            line = number
            break
    return _syntax_error(source, text, kind, line, None,
                         f"lists or tables nested deeper than {limits.MAX_NESTING} levels "
                         "(rlmpc.limits); a scenario nests 3 (weights.q = [[..], ..])")


def _depth_exceeds(data: Any, limit: int) -> bool:
    """Whether lists and tables nest deeper than ``limit`` in ``data`` (a tree from TOML).

    Iterative (an explicit stack), and stops at the first node past the limit.
    """
    stack = [(data, 1)]
    while stack:
        item, depth = stack.pop()
        children = item.values() if isinstance(item, dict) else item
        for child in children:
            if isinstance(child, (dict, list)):
                if depth + 1 > limit:
                    return True
                stack.append((child, depth + 1))
    return False


def _integer_line(text: str) -> int | None:
    """The line of the first run of digits longer than Python converts (4300), if any."""
    for match in re.finditer(r"[0-9_]+", text):  # linear: each character is read once
        if match.end() - match.start() > 4300:
            return text.count("\n", 0, match.start()) + 1
    return None


def _read_toml(text: str, source: str) -> Any:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        message = str(e)
        line = column = None
        if "(at line " in message:
            message, _, place = message.partition(" (at line ")
            numbers = place.rstrip(")").split(", column ")
            line, column = int(numbers[0]), int(numbers[1]) if len(numbers) > 1 else None
        raise _syntax_error(source, text, "TOML", line, column, message) from None
    except ValueError as e:  # int() of a digit string past sys.get_int_max_str_digits()
        problem = _INTEGER_TOO_LONG if "integer string conversion" in str(e) else str(e)
        raise _syntax_error(source, text, "TOML", _integer_line(text), None, problem) from None
    except RecursionError:
        # tomllib recurses once per nesting level: past Python's limit it stops here, fast.
        # The message is built from constants only (no recursion into the data).
        raise _too_deep(source, text, "TOML") from None
    if _depth_exceeds(data, limits.MAX_NESTING):
        raise _too_deep(source, text, "TOML")
    return data


@functools.cache
def _yaml_loader() -> type:
    """A SafeLoader (safe_load's rules: no tag constructs anything but plain data) that
    bounds the nesting while composing, bounds merge keys and reports bad scalars with a mark.
    """
    import yaml
    from yaml.constructor import ConstructorError
    from yaml.nodes import MappingNode, SequenceNode

    class Loader(yaml.SafeLoader):
        depth = 0
        merged = 0

        def compose_node(self, parent: Any, index: Any) -> Any:
            # Invariant: at most MAX_NESTING nested collections are being composed, so the
            # composer's recursion stays far from Python's limit.
            self.depth += 1
            try:
                if self.depth > limits.MAX_NESTING:
                    mark = self.peek_event().start_mark
                    raise yaml.composer.ComposerError(
                        None, None, f"lists or tables nested deeper than {limits.MAX_NESTING} "
                        "levels (rlmpc.limits)", mark)
                return super().compose_node(parent, index)
            finally:
                self.depth -= 1

        def flatten_mapping(self, node: Any) -> None:
            # A merge key (<<) copies entries: bound the copies over the whole file, so a
            # few lines cannot merge one big table into thousands of others.
            for key_node, value_node in node.value:
                if key_node.tag != "tag:yaml.org,2002:merge":
                    continue
                subnodes = [value_node] if isinstance(value_node, MappingNode) else (
                    value_node.value if isinstance(value_node, SequenceNode) else [])
                for subnode in subnodes:
                    if isinstance(subnode, MappingNode):
                        self.flatten_mapping(subnode)
                        self.merged += len(subnode.value)
                if self.merged > limits.MAX_YAML_MERGED:
                    raise ConstructorError(
                        None, None, f"merge keys (<<) copy more than "
                        f"{limits.MAX_YAML_MERGED:,} entries (rlmpc.limits)", node.start_mark)
            super().flatten_mapping(node)

        def construct_object(self, node: Any, deep: bool = False) -> Any:
            try:
                return super().construct_object(node, deep)
            except (ValueError, OverflowError) as e:  # e.g. int() past 4300 digits, 2001-13-01
                problem = (_INTEGER_TOO_LONG if "integer string conversion" in str(e)
                           else f"cannot read the value: {e}")
                raise ConstructorError(None, None, problem, node.start_mark) from None

    return Loader


def _read_yaml(text: str, source: str) -> Any:
    import yaml

    try:
        data = yaml.load(text, Loader=_yaml_loader())  # a SafeLoader: no tag runs code
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        problem = " ".join(str(getattr(e, "problem", None) or e).split())
        raise _syntax_error(source, text, "YAML", mark.line + 1 if mark else None,
                            mark.column + 1 if mark else None, problem) from None
    except RecursionError:  # a backstop: the composer's depth is bounded above
        raise _too_deep(source, text, "YAML") from None
    return {} if data is None else data


def source_name(path: Path) -> str:
    """The file's name for messages: the path, abbreviated to its end if very long."""
    text = str(path)
    if len(text) > 2 * limits.SHOWN_CHARACTERS or not text.isprintable():
        text = show(text)  # quoted and escaped, so it stays one line
        if len(text) > 2 * limits.SHOWN_CHARACTERS:
            text = "..." + text[-2 * limits.SHOWN_CHARACTERS:]
    return text


def read_scenario_data(path: str | os.PathLike[str]) -> tuple[Any, str, Path]:
    """The plain data of a TOML (``.toml``) or YAML (``.yaml``, ``.yml``) scenario file, the
    file's name for messages and its path.

    Raises:
        ScenarioError: one line, for anything wrong with the path, the file or its syntax.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise ScenarioError(f"a scenario file path must be a str or a path, got "
                            f"{type(path).__name__} {show(path)}; e.g. load_scenario(\"s.toml\")")
    try:
        path = Path(os.fsdecode(os.fspath(path)))
    except (TypeError, ValueError) as e:
        raise ScenarioError(f"a scenario file path must be a str or a path, got {show(path)}: "
                            f"{e}") from None
    source = source_name(path)
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise ScenarioError(f"{source}: unknown scenario file type {show(path.suffix)}; "
                            f"allowed: {', '.join(SUFFIXES)}")
    try:
        # never more than the limit, and only a regular file (a FIFO would block the open)
        raw = read_regular_file(path, limits.MAX_FILE_BYTES)
        if len(raw) > limits.MAX_FILE_BYTES:
            raise ScenarioError(f"{source}: the scenario file is larger than "
                                f"{limits.MAX_FILE_BYTES:,} bytes (rlmpc.limits); allowed: a "
                                "scenario of a few tables")
        text = raw.decode("utf-8")
    except (OSError, UnicodeDecodeError, ValueError) as e:
        if isinstance(e, ScenarioError):
            raise
        reason = (e.strerror if isinstance(e, OSError) and e.strerror and e.errno == 0
                  else str(e))  # errno 0: read_regular_file's own refusal, in words
        raise ScenarioError(f"{source}: cannot read the scenario file: "
                            f"{abbreviated(reason, 200)}") from None
    data = _read_toml(text, source) if suffix == ".toml" else _read_yaml(text, source)
    return data, source, path
