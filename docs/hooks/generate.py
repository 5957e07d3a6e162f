"""Pages generated when the documentation is built: the CLI reference from the argument
parsers and the scenario reference from the scenario file's JSON Schema.

mkdocs loads this file as a hook (``hooks:`` in mkdocs.yml). A page holding a marker line
``<!-- generated: cli-reference -->`` or ``<!-- generated: scenario-reference -->`` gets the
generated Markdown after it, up to the line ``<!-- end generated: ... -->``: the site is
always built from the code. The generated text is also committed between the two lines, so
that the page reads whole where Markdown is shown as it is stored (a repository browser);
``python docs/hooks/generate.py`` rewrites it and ``tests/test_docs.py`` checks that it is
current. The renderers :func:`cli_markdown` and :func:`schema_markdown` are pure functions of
a parser and of a schema dict (tested in ``tests/test_docs.py``), and so is
:func:`fill_markers`; the mkdocs events below only feed them and post-process the API pages.

The build documents this checkout: ``src/`` goes first on ``sys.path`` (mkdocstrings reads
the same folder, ``paths: [src]``).
"""

from __future__ import annotations

import argparse
import copy
import json
import re
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = ["MARKERS", "cli_markdown", "end_marker", "fill_markers", "generated_references",
           "has_marker", "schema_markdown", "write_pages"]

CLI_MARKER = "<!-- generated: cli-reference -->"
SCENARIO_MARKER = "<!-- generated: scenario-reference -->"
MARKERS = (CLI_MARKER, SCENARIO_MARKER)
ROOT = Path(__file__).resolve().parents[2]
USAGE_WIDTH = 100  # columns of the usage blocks, whatever the terminal that builds the site

JSON = dict[str, Any]


# --------------------------------------------------------------------------------------------
# The CLI reference: argparse parsers -> Markdown
# --------------------------------------------------------------------------------------------

def cli_markdown(parser: argparse.ArgumentParser, level: int = 2) -> str:
    """The reference of a command line: its usage and options, then each subcommand's.

    Every (sub)command is a heading ``` `prog sub` ``` of ``level`` (subcommands of a
    subcommand one level deeper), its one-line help and description, the usage block as
    argparse prints it (``USAGE_WIDTH`` columns) and a table of its arguments: how to write
    it, its default, its allowed values and its help text with ``%(default)s`` expanded.
    The parser is not modified.
    """
    return "\n".join(_command_sections(parser, level, summary=None)).rstrip() + "\n"


def _command_sections(parser: argparse.ArgumentParser, level: int,
                      summary: str | None) -> Iterator[str]:
    yield f"{'#' * min(level, 6)} `{parser.prog}` {{ #{_slug(parser.prog)} }}\n"
    for text in (summary, parser.description):
        if text and text != argparse.SUPPRESS:
            yield _escape(" ".join(text.split())) + "\n"
    yield f"```text\n{_usage(parser).rstrip()}\n```\n"
    rows = [_argument_row(action, parser.prog) for action in _arguments(parser)]
    if rows:
        yield "| argument | default | allowed | what it does |\n| --- | --- | --- | --- |"
        yield from rows
        yield ""
    for action in _subcommand_actions(parser):
        helps = {choice.dest: choice.help for choice in action._choices_actions}
        for name, subparser in action.choices.items():
            yield from _command_sections(subparser, level + 1, helps.get(name))


def _usage(parser: argparse.ArgumentParser) -> str:
    fixed = copy.copy(parser)  # the caller's parser keeps its own formatter
    fixed.formatter_class = lambda prog: argparse.HelpFormatter(prog, width=USAGE_WIDTH)
    return fixed.format_usage()


def _arguments(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    return [action for action in parser._actions
            if not isinstance(action, argparse._SubParsersAction)
            and action.help != argparse.SUPPRESS]


def _subcommand_actions(parser: argparse.ArgumentParser) -> list[argparse._SubParsersAction]:
    return [action for action in parser._actions
            if isinstance(action, argparse._SubParsersAction)]


def _argument_row(action: argparse.Action, prog: str) -> str:
    name = action.metavar or action.dest
    if not action.option_strings:
        written = f"`{name}`" if action.nargs != "?" else f"`[{name}]`"
    else:
        takes_value = action.nargs != 0
        metavar = f" {action.metavar or action.dest.upper()}" if takes_value else ""
        written = ", ".join(f"`{option}{metavar}`" for option in action.option_strings)
    if action.required:
        default = "required"
    elif action.nargs == 0 or action.default in (None, "", argparse.SUPPRESS):
        default = ""
    else:
        default = f"`{action.default}`"
    allowed = ", ".join(f"`{choice}`" for choice in action.choices) if action.choices else ""
    return f"| {written} | {default} | {allowed} | {_cell(_expanded_help(action, prog))} |"


def _expanded_help(action: argparse.Action, prog: str) -> str:
    """The help text with argparse's ``%(name)s`` fields filled in, as ``--help`` shows it."""
    if not action.help:
        return ""
    params = {key: value for key, value in vars(action).items()
              if value is not argparse.SUPPRESS}
    params["prog"] = prog
    for key in ("choices", "default"):
        if isinstance(params.get(key), (list, tuple)):
            params[key] = ", ".join(str(item) for item in params[key])
    return action.help % params


# --------------------------------------------------------------------------------------------
# The scenario reference: JSON Schema -> Markdown
# --------------------------------------------------------------------------------------------

def schema_markdown(schema: JSON, level: int = 2) -> str:
    """The reference of a file described by a JSON Schema, one section per table.

    The root must be an object. Each key whose value is itself an object (a ``$ref`` into
    ``$defs``, possibly optional through ``anyOf`` with ``null``) is a table ``[key]``; an
    array of objects is an array of tables ``[[key]]``; a union of several objects is one
    section per variant (named by its ``const`` discriminator when it has one). Tables nest
    as the file does (``[plant]`` then ``[[plant.slip_events]]``). Each table lists its keys:

    - *type*: number, integer, boolean, string; arrays as ``array of 2 numbers`` (fixed
      ``prefixItems``) or ``array of numbers`` with their length bounds; unions joined by
      *or* (``null`` is left out: in TOML a key that is not set is left out);
    - *default*: the schema's ``default`` as it is written in TOML, *required* for required
      keys;
    - *allowed*: ``minimum``/``maximum``/``exclusiveMinimum``/``exclusiveMaximum`` as an
      interval (for arrays, of each item), ``enum``/``const`` values, string lengths and
      patterns;
    - *meaning*: the ``description`` (unit and meaning).

    Only local references (``#/$defs/...`` or ``#/definitions/...``) are followed; any other
    is a ``ValueError`` naming it, and so is a root that is not an object.
    """
    walker = _SchemaWalker(schema)
    root = walker.resolve(schema)
    if not walker.is_table(root):
        raise ValueError(f"the root of the schema must be an object with properties, got "
                         f"type {root.get('type')!r}")
    out: list[str] = []
    if root.get("description"):
        out.append(_escape(" ".join(root["description"].split())) + "\n")
    if "$id" in schema:
        out.append(f"Schema `$id`: `{schema['$id']}`.\n")
    keys = [(key, node) for key, node in root.get("properties", {}).items()
            if not walker.tables_of(node)]
    if keys:
        out.append(f"{'#' * min(level, 6)} Top-level keys {{ #top-level-keys }}\n")
        out.append(walker.key_table(root, "", keys))
    for key, node in root.get("properties", {}).items():
        out.extend(walker.sections(key, node, level))
    return "\n".join(out).rstrip() + "\n"


class _SchemaWalker:
    """Resolves ``$ref`` against the schema's ``$defs`` and renders tables and keys."""

    def __init__(self, schema: JSON) -> None:
        self.definitions: JSON = {**schema.get("definitions", {}), **schema.get("$defs", {})}

    def resolve(self, node: JSON, seen: tuple[str, ...] = ()) -> JSON:
        """``node`` with ``$ref`` (and a lone ``allOf`` item) replaced by its target; the
        node's own keywords (a field's description, default) win over the target's."""
        if "$ref" in node:
            ref = node["$ref"]
            match = re.fullmatch(r"#/(?:\$defs|definitions)/(.+)", ref)
            if not match or match.group(1) not in self.definitions:
                raise ValueError(f"cannot resolve $ref {ref!r}: only local references into "
                                 "$defs are followed")
            if ref in seen:
                raise ValueError(f"$ref {ref!r} refers to itself")
            target = self.resolve(self.definitions[match.group(1)], (*seen, ref))
            own = {key: value for key, value in node.items() if key != "$ref"}
            return {**target, **own, "__name__": match.group(1)}
        if "allOf" in node and len(node["allOf"]) == 1:
            own = {key: value for key, value in node.items() if key != "allOf"}
            return {**self.resolve(node["allOf"][0], seen), **own}
        return node

    def variants(self, node: JSON) -> list[JSON]:
        """The alternatives of a union without ``null``, resolved; ``[node]`` otherwise."""
        node = self.resolve(node)
        options = node.get("anyOf") or node.get("oneOf")
        if not options:
            return [node]
        return [self.resolve(option) for option in options if option.get("type") != "null"]

    @staticmethod
    def is_table(node: JSON) -> bool:
        return node.get("type") == "object" and "properties" in node

    def tables_of(self, node: JSON) -> list[tuple[JSON, bool]]:
        """The tables a key holds, each with True for an array of tables; [] for a value."""
        found: list[tuple[JSON, bool]] = []
        for variant in self.variants(node):
            if self.is_table(variant):
                found.append((variant, False))
            elif variant.get("type") == "array" and isinstance(variant.get("items"), dict):
                item = self.resolve(variant["items"])
                if self.is_table(item):
                    found.append((item, True))
        return found

    def sections(self, path: str, node: JSON, level: int) -> Iterator[str]:
        tables = self.tables_of(node)
        field = self.resolve(node)
        for table, is_array in tables:
            name = f"[[{path}]]" if is_array else f"[{path}]"
            anchor = _slug(path)
            title = f"`{name}`"
            if len(tables) > 1:
                tag = self.discriminator(table)
                title += f" with {tag}" if tag else f" ({table.get('title', 'variant')})"
                anchor += "-" + _slug(tag or table.get("title", "variant"))
            yield f"{'#' * min(level, 6)} {title} {{ #{anchor} }}\n"
            texts = [table.get("description"), field.get("description")]
            for text in dict.fromkeys(text for text in texts if text):
                yield _escape(" ".join(text.split())) + "\n"
            keys = list(table.get("properties", {}).items())
            yield self.key_table(table, path, keys)
            for key, child in keys:
                yield from self.sections(f"{path}.{key}", child, level + 1)

    @staticmethod
    def discriminator(table: JSON) -> str:
        for key, child in table.get("properties", {}).items():
            if "const" in child:
                return f"`{key} = {_toml(child['const'])}`"
            if isinstance(child.get("enum"), list) and len(child["enum"]) == 1:
                return f"`{key} = {_toml(child['enum'][0])}`"
        return ""

    def key_table(self, table: JSON, path: str, keys: list[tuple[str, JSON]]) -> str:
        required = set(table.get("required", ()))
        rows = ["| key | type | default | allowed | meaning |", "| --- | --- | --- | --- | --- |"]
        for key, node in keys:
            field = self.resolve(node)
            if "default" in field:
                default = f"`{_toml(field['default'])}`" if field["default"] is not None else ""
            else:
                default = "required" if key in required else ""
            meaning = _escape(" ".join(str(field.get("description", "")).split()))
            tables = self.tables_of(node)
            if tables:
                child = f"{path}.{key}" if path else key
                link = f"[`{'[[' if tables[0][1] else '['}{child}{']]' if tables[0][1] else ']'}`]"
                joint = "" if not meaning else " " if meaning.endswith(".") else "; "
                meaning = f"{meaning}{joint}see {link}(#{_slug(child)})"
            rows.append(f"| `{key}` | {self.type_text(node)} | {default} | "
                        f"{_cell(self.allowed_text(node))} | {_cell(meaning)} |")
        return "\n".join(rows) + "\n"

    def type_text(self, node: JSON) -> str:
        names = list(dict.fromkeys(self.single_type(variant) for variant in self.variants(node)))
        return " or ".join(names) if names else "null"

    def single_type(self, node: JSON) -> str:
        if self.is_table(node):
            return "table"
        kind = node.get("type")
        if isinstance(kind, list):
            return " or ".join(str(k) for k in kind if k != "null")
        if kind == "array" or "prefixItems" in node or "items" in node:
            return self.array_type(node)
        if kind == "object":
            values = node.get("additionalProperties")
            if isinstance(values, dict):
                return f"table of {_plural(self.type_text(values))}"
            return "table"
        if kind is None and ("enum" in node or "const" in node):
            values = node["enum"] if "enum" in node else [node["const"]]
            return " or ".join(dict.fromkeys(_json_type(value) for value in values))
        return str(kind) if kind else "any"

    def array_type(self, node: JSON) -> str:
        prefix = node.get("prefixItems")
        if prefix:
            types = [self.type_text(item) for item in prefix]
            if len(set(types)) == 1:
                return f"array of {len(types)} {_plural(types[0]) if len(types) > 1 else types[0]}"
            return "array [" + ", ".join(types) + "]"
        items = node.get("items")
        item = _plural(self.type_text(items)) if isinstance(items, dict) else "values"
        low, high = node.get("minItems"), node.get("maxItems")
        if low is not None and low == high:
            return f"array of {low} {item}"
        text = f"array of {item}"
        if low and high is not None:
            text += f" ({low} to {high})"
        elif low:
            text += f" (at least {low})"
        elif high is not None:
            text += f" (at most {high})"
        return text

    def allowed_text(self, node: JSON) -> str:
        texts = [self.single_allowed(variant) for variant in self.variants(node)]
        return "; or ".join(dict.fromkeys(text for text in texts if text))

    def single_allowed(self, node: JSON) -> str:
        if self.is_table(node):
            return ""
        parts: list[str] = []
        if "const" in node:
            parts.append(f"`{_toml(node['const'])}`")
        if "enum" in node:
            parts.append("one of " + ", ".join(f"`{_toml(value)}`" for value in node["enum"]))
        interval = _interval(node)
        if interval:
            parts.append(f"`{interval}`")
        if "minLength" in node or "maxLength" in node:
            parts.append(f"length {_bounds_text(node.get('minLength'), node.get('maxLength'))}")
        if "pattern" in node:
            parts.append(f"matching `{node['pattern']}`")
        items = node.get("prefixItems") or ([node["items"]] if isinstance(node.get("items"),
                                                                          dict) else [])
        inner = list(dict.fromkeys(self.allowed_text(item) for item in items))
        if len(inner) == 1 and inner[0]:
            parts.append(inner[0] if inner[0].startswith("each ") else f"each {inner[0]}")
        elif any(inner):
            parts.append("items: " + ", ".join(text or "any" for text in inner))
        return ", ".join(parts)


def _interval(node: JSON) -> str:
    """``[lo, hi)`` and the like from a node's numeric bounds; "" when it has none."""
    low = next(((node[key], key == "minimum") for key in ("minimum", "exclusiveMinimum")
                if isinstance(node.get(key), (int, float))), None)
    high = next(((node[key], key == "maximum") for key in ("maximum", "exclusiveMaximum")
                 if isinstance(node.get(key), (int, float))), None)
    if low and high:
        return (f"{'[' if low[1] else '('}{_number(low[0])}, {_number(high[0])}"
                f"{']' if high[1] else ')'}")
    if low:
        return f"{'>=' if low[1] else '>'} {_number(low[0])}"
    if high:
        return f"{'<=' if high[1] else '<'} {_number(high[0])}"
    return ""


def _bounds_text(low: int | None, high: int | None) -> str:
    if low is not None and high is not None:
        return f"{low} to {high}"
    return f"at least {low}" if low is not None else f"at most {high}"


def _number(value: float) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    return repr(value) if isinstance(value, float) else str(value)


def _toml(value: Any) -> str:
    """A JSON value as it is written in a TOML file."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (int, float)):
        return _number(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(item) for item in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{key} = {_toml(item)}" for key, item in value.items()) + "}"
    return json.dumps(value)


def _json_type(value: Any) -> str:
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "number"
    return {str: "string", list: "array", dict: "table"}.get(type(value), "null")


def _plural(name: str) -> str:
    if " " in name:
        return f"({name})"
    return {"any": "values"}.get(name, name + "s")


# --------------------------------------------------------------------------------------------
# Markdown helpers
# --------------------------------------------------------------------------------------------

def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


def _escape(text: str) -> str:
    """Prose from a schema or a parser as literal Markdown: no links, HTML or emphasis."""
    return re.sub(r"([\\\[\]*<>`])", r"\\\1", text)


def _cell(text: str) -> str:
    """A table cell: one line, no column separator."""
    return " ".join(text.split()).replace("|", "\\|")


# --------------------------------------------------------------------------------------------
# mkdocs events
# --------------------------------------------------------------------------------------------

_generated: dict[str, str] = {}
_ROLE = re.compile(r":(?:class|func|meth|mod|attr|data|exc|obj|const):<code>(~?)([^<]*)</code>")


def end_marker(marker: str) -> str:
    """``<!-- end generated: NAME -->`` for ``<!-- generated: NAME -->``."""
    return marker.replace("<!-- generated:", "<!-- end generated:", 1)


def fill_markers(markdown: str, generated: dict[str, str]) -> str:
    """``markdown`` with each marker followed by its generated text and its end marker.

    A marker counts only on a line of its own (a page may quote one in its prose). Whatever
    stood between a marker and its end marker is replaced; a marker without an end marker
    gets both after it. Text outside the markers is kept as it is.
    """
    for marker, text in generated.items():
        block = f"{marker}\n{text.rstrip()}\n{end_marker(marker)}"
        filled = re.compile(rf"^{re.escape(marker)}\n.*?^{re.escape(end_marker(marker))}$",
                            re.M | re.S)
        if filled.search(markdown):
            markdown = filled.sub(lambda _, block=block: block, markdown)
        else:
            markdown = re.sub(rf"^{re.escape(marker)}$", lambda _, block=block: block, markdown,
                              flags=re.M)
    return markdown


def generated_references(src: Path = ROOT / "src") -> dict[str, str]:
    """The generated text of each marker, from the rlmpc found in ``src`` (or installed).

    Raises:
        ImportError: rlmpc, or its schema module, cannot be imported; the message says which.
    """
    if str(src) not in sys.path:
        sys.path.insert(0, str(src))
    try:
        from rlmpc.cli import _parser
    except ImportError as e:
        raise ImportError(f"the CLI reference needs rlmpc importable from {src}: {e}") from e
    try:
        from rlmpc.studies.schema import scenario_json_schema
    except ImportError as e:
        raise ImportError(
            "the scenario reference is generated from rlmpc.studies.schema."
            f"scenario_json_schema(), which cannot be imported ({e}); the schema module must "
            "exist before the documentation can be built") from e
    return {CLI_MARKER: cli_markdown(_parser()),
            SCENARIO_MARKER: schema_markdown(scenario_json_schema())}


def on_config(config: Any) -> Any:
    """Render both references once, before any page: a missing piece stops the build."""
    from mkdocs.exceptions import PluginError

    try:
        references = generated_references(Path(config["config_file_path"]).resolve().parent
                                          / "src")
    except ImportError as e:
        raise PluginError(str(e)) from e
    _generated.clear()
    _generated.update(references)
    return config


def on_page_markdown(markdown: str, page: Any, **_: Any) -> str:
    return fill_markers(markdown, _generated)


def on_page_content(html: str, page: Any, **_: Any) -> str:
    """Docstrings are written for Sphinx: show roles (``:class:`X```) as code (their math,
    ``.. math::`` and ``:math:``, is the hook ``docs/hooks/mathml.py``'s)."""
    html = _ROLE.sub(_role_as_code, html)
    # a reST literal block's "::" reads as one colon in Markdown, as Sphinx shows it
    return html.replace("::</p>", ":</p>")


def _role_as_code(match: re.Match[str]) -> str:
    """``:class:`~a.b.C``` reads ``C``, ``:func:`a.f``` reads ``a.f``, as Sphinx shows them."""
    short, name = match.groups()
    return f"<code>{name.split('.')[-1] if short else name}</code>"


# --------------------------------------------------------------------------------------------
# The committed copies: python docs/hooks/generate.py [PAGE ...]
# --------------------------------------------------------------------------------------------

def has_marker(markdown: str) -> bool:
    """Whether ``markdown`` holds a marker on a line of its own."""
    return any(re.search(rf"^{re.escape(marker)}$", markdown, re.M) for marker in MARKERS)


def write_pages(pages: list[Path]) -> list[Path]:
    """Each page's generated text rewritten from the code; returns the pages that changed.

    Every page is checked for a marker before any is written, and each is replaced whole
    (written beside it, then renamed).
    """
    import os
    import tempfile

    unmarked = [str(page) for page in pages if not has_marker(page.read_text())]
    if unmarked:
        raise ValueError(f"no generated-reference marker in {unmarked}: a page to fill holds "
                         f"one of the lines {list(MARKERS)}")
    references = generated_references()
    changed = []
    for page in pages:
        text = page.read_text()
        filled = fill_markers(text, references)
        if filled != text:
            handle, temporary = tempfile.mkstemp(dir=page.parent, prefix=f".{page.name}.")
            with os.fdopen(handle, "w") as out:
                out.write(filled)
            os.replace(temporary, page)
            changed.append(page)
    return changed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Rewrite the committed copies of the generated references.")
    parser.add_argument("pages", nargs="*", type=Path,
                        help="pages to fill (default: every page of docs/ holding a marker)")
    args = parser.parse_args(argv)
    pages = args.pages or sorted(page for page in (ROOT / "docs").rglob("*.md")
                                 if has_marker(page.read_text()))
    for page in write_pages(pages):
        print(f"wrote {page}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
