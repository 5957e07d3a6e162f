"""The docstrings' and pages' math on the site, as MathML written when the site is built.

The docstrings write equations for Sphinx: a ``.. math::`` directive (the LaTeX on the same
line, continued on indented lines, or an indented block after it; blank lines separate
equations) and the inline role ``:math:`...```. mkdocs loads this file as a hook
(``hooks:`` in mkdocs.yml). Three steps, each a pure function tested in
``tests/test_docs.py``:

1. :func:`directives_to_arithmatex` rewrites the directives and roles of a Markdown text
   into the syntax of ``pymdownx.arithmatex`` (``$$ ... $$`` blocks, ``\\( ... \\)``
   inline), run as a Markdown preprocessor on every page and on every docstring
   mkdocstrings renders (it builds its Markdown from the same extensions);
2. arithmatex (``generic: true``) leaves the LaTeX in ``<div class="arithmatex">`` and
   ``<span class="arithmatex">``;
3. :func:`render_math` replaces each by MathML (``latex2mathml``), with the LaTeX kept in an
   ``<annotation encoding="application/x-tex">`` for copying and screen readers.

Browsers render MathML Core natively, so the site needs no script and no network. A formula
that does not convert (a LaTeX error, or a command the converter does not know, which it
would otherwise print as text) stops the build with the page and the formula named; so does
math that arithmatex left unmatched.
"""

from __future__ import annotations

import html
import re
from typing import Any
from xml.etree import ElementTree

from markdown import Extension, Markdown
from markdown.preprocessors import Preprocessor

__all__ = ["MathError", "directives_to_arithmatex", "render_math", "to_mathml"]

# after superfences (priority 25) has set fenced code aside: a ``.. math::`` in a code
# example stays as written
PREPROCESSOR_PRIORITY = 20
_DIRECTIVE = re.compile(r"^(?P<indent>[ \t]*)\.\. math::[ \t]*(?P<rest>.*)$")
# a run of backticks: code spans open and close with runs of the same length
_TICKS = re.compile(r"`+")
_BLOCK = re.compile(r'<div class="arithmatex">\\\[(.*?)\\\]</div>', re.S)
_INLINE = re.compile(r'<span class="arithmatex">\\\((.*?)\\\)</span>', re.S)
_LEFTOVER = re.compile(r'class="arithmatex"|\.\. math::|:math:`')
_CODE = re.compile(r"<(pre|code)\b.*?</\1>", re.S)  # examples of the syntax are no leftover
_MATHML_NS = "http://www.w3.org/1998/Math/MathML"
# a top-level "\\" or "&" outside any environment: Sphinx wraps such a directive in a
# split environment, and so do we
_ENVIRONMENT = re.compile(r"\\begin\{(\w+\*?)\}.*?\\end\{\1\}", re.S)


class MathError(ValueError):
    """A formula that does not convert to MathML; the message quotes it."""


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip())


def directives_to_arithmatex(lines: list[str]) -> list[str]:
    """``.. math::`` directives and ``:math:`` roles rewritten as arithmatex math.

    A directive's equations are everything on its line after ``.. math::`` and the lines
    after it indented deeper than the directive (blank lines among them separate
    equations), up to the first line that is not; each equation becomes a ``$$`` block at
    the directive's indentation, with a blank line on either side so that Markdown reads
    it as a block of its own. Lines that hold no directive keep their text, with roles
    turned into ``\\(...\\)``. The input is not modified.
    """
    out: list[str] = []
    i = 0
    while i < len(lines):
        match = _DIRECTIVE.match(lines[i])
        if not match:
            out.append(_roles_to_arithmatex(lines[i]))
            i += 1
            continue
        indent, depth = match.group("indent"), _indent(lines[i])
        body = [match.group("rest")] if match.group("rest").strip() else []
        i += 1
        while i < len(lines) and (not lines[i].strip() or _indent(lines[i]) > depth):
            body.append(lines[i].strip())
            i += 1
        while body and not body[-1]:  # blank lines after the directive belong to the text
            body.pop()
            i -= 1
        equations = "\n".join(body).split("\n\n")
        for equation in (e.strip() for e in equations):
            if equation:
                out.extend(["", f"{indent}$$", *(f"{indent}{row}" for row in
                                                 equation.splitlines()), f"{indent}$$", ""])
    return out


def _roles_to_arithmatex(line: str) -> str:
    """``:math:`x``` (a role: the name, then a single-backtick span) as ``\\(x\\)``; every
    other code span, ``:math:`` written inside it included, is kept as it is."""
    out, position = [], 0
    while (opening := _TICKS.search(line, position)) is not None:
        closing = next((m for m in _TICKS.finditer(line, opening.end())
                        if len(m.group()) == len(opening.group())), None)
        if closing is None:  # an unmatched run is literal text
            break
        before = line[position:opening.start()]
        span = line[opening.end():closing.start()]
        if len(opening.group()) == 1 and before.endswith(":math:"):
            out.append(before[:-len(":math:")] + "\\(" + span + "\\)")
        else:
            out.append(line[position:closing.end()])
        position = closing.end()
    return "".join(out) + line[position:]


def _aligned(tex: str) -> str:
    """``tex`` in a ``split`` environment when it has rows or columns at its top level."""
    top = _ENVIRONMENT.sub("", tex)
    if "\\\\" in top or re.search(r"(?<!\\)&", top):
        return f"\\begin{{split}}{tex}\\end{{split}}"
    return tex


def to_mathml(tex: str, display: bool) -> str:
    """One formula as a ``<math>`` element, its LaTeX source kept as an annotation.

    Raises:
        MathError: the converter failed, or left a LaTeX command as text (a command it does
            not know): the message quotes the formula and the command.
    """
    import latex2mathml.converter

    source = tex.strip()
    try:
        converted = latex2mathml.converter.convert(
            _aligned(source) if display else source, display="block" if display else "inline")
    except Exception as e:  # the converter's errors have no common base class
        raise MathError(f"cannot convert {source!r} to MathML: {type(e).__name__}: {e}. "
                        "Write it in the LaTeX subset latex2mathml knows.") from e
    # MathML Core has no named spaces: the one latex2mathml writes for \! as a length
    converted = converted.replace('width="negativethinmathspace"', 'width="-0.167em"')
    try:
        root = ElementTree.fromstring(converted)
    except ElementTree.ParseError as e:
        raise MathError(f"cannot convert {source!r} to MathML: the converter wrote markup "
                        f"that is not well-formed ({e}). Write it in the LaTeX subset "
                        "latex2mathml knows.") from e
    for element in root.iter():
        if element.text and re.search(r"\\[A-Za-z]+", element.text):
            raise MathError(f"cannot convert {source!r} to MathML: the command "
                            f"{element.text.strip()!r} is not known to latex2mathml and would "
                            "show as text. Write it in the LaTeX subset latex2mathml knows.")
    body = re.sub(r"^<math[^>]*>|</math>$", "", converted.strip())
    mode = "block" if display else "inline"
    return (f'<math xmlns="{_MATHML_NS}" display="{mode}"><semantics><mrow>{body}</mrow>'
            f'<annotation encoding="application/x-tex">{html.escape(source)}</annotation>'
            "</semantics></math>")


def render_math(page_html: str) -> str:
    """Every arithmatex block and inline formula of ``page_html`` replaced by MathML.

    Raises:
        MathError: a formula does not convert (:func:`to_mathml`), or math is left that
            arithmatex did not take (a directive inside other markup, an unclosed formula).
    """
    rendered = _BLOCK.sub(lambda m: to_mathml(html.unescape(m.group(1)), display=True),
                          page_html)
    rendered = _INLINE.sub(lambda m: to_mathml(html.unescape(m.group(1)), display=False),
                           rendered)
    prose = _CODE.sub("", rendered)
    leftover = _LEFTOVER.search(prose)
    if leftover:
        start = max(leftover.start() - 80, 0)
        raise MathError(f"math left unrendered near {prose[start:leftover.end() + 80]!r}: "
                        "write a '.. math::' directive at the start of a line, its LaTeX "
                        "after it or indented below it")
    return rendered


class _Directives(Preprocessor):
    def run(self, lines: list[str]) -> list[str]:
        return directives_to_arithmatex(lines)


class DirectiveMathExtension(Extension):
    """The Markdown extension of step 1 (:func:`directives_to_arithmatex`)."""

    def extendMarkdown(self, md: Markdown) -> None:
        md.preprocessors.register(_Directives(md), "rest-math-directives",
                                  PREPROCESSOR_PRIORITY)


# --------------------------------------------------------------------------------------------
# mkdocs events
# --------------------------------------------------------------------------------------------

def _event_priority(priority: int) -> Any:
    from mkdocs.plugins import event_priority

    return event_priority(priority)


@_event_priority(100)  # before mkdocstrings reads the extensions for its own Markdown
def on_config(config: Any) -> Any:
    config["markdown_extensions"].append(DirectiveMathExtension())
    return config


def on_page_content(html_text: str, page: Any, **_: Any) -> str:
    from mkdocs.exceptions import PluginError

    try:
        return render_math(html_text)
    except MathError as e:
        raise PluginError(f"{page.file.src_uri}: {e}") from e
