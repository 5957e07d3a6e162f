"""The documentation site: its examples run, its generated references say what the code
says, and it builds with ``mkdocs build --strict``.

A ```python block runs unless the line before it is ``<!-- no-exec -->``; the blocks of one
page share one namespace and run in order, from the repository's root (the pages' examples
name files such as ``examples/figure_eight.toml`` as a reader in a checkout would). Every
```toml block not so marked must load as a scenario file.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
NO_EXEC = "<!-- no-exec -->"
PAGES = sorted(DOCS.rglob("*.md"))


def _generator():
    spec = importlib.util.spec_from_file_location("docs_generate", DOCS / "hooks" / "generate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


generate = _generator()


def blocks(page: Path, language: str) -> list[str]:
    """The page's fenced blocks of ``language`` that are not marked ``<!-- no-exec -->``."""
    found = []
    for match in re.finditer(rf"^```{language}\n(.*?)^```", page.read_text(), re.M | re.S):
        before = page.read_text()[:match.start()].rstrip().splitlines()
        if not (before and before[-1].strip() == NO_EXEC):
            found.append(match.group(1))
    return found


# ---------------------------------------------------------------------------------------------
# The pages' examples
# ---------------------------------------------------------------------------------------------

def _getting_started(ns: dict[str, Any]) -> None:
    low, high = ns["problem"].wheel_speed_bounds
    assert ns["controller"].tube.check.invariant
    assert ns["own_controller"].tube.check.invariant
    assert np.all((low <= ns["command"].wheel_speeds) & (ns["command"].wheel_speeds <= high))
    assert ns["result"].violations == 0


def _trajectories(ns: dict[str, Any]) -> None:
    # the envelope's guarantee: on the linear time-varying model with d in D, the error
    # never leaves e_bar + Z and the constraints hold
    assert ns["robust"].tube.invariant
    assert ns["run"].tube_exits == 0 and ns["run"].violations == 0


def _off_model(ns: dict[str, Any]) -> None:
    low, high = ns["problem"].wheel_speed_bounds
    assert ns["run"].max_wheel_speed <= max(abs(low), abs(high))  # the command guard


def _campaigns(ns: dict[str, Any]) -> None:
    runs = ns["runs"]
    assert sorted(runs["run"]) == list(range(ns["spec"].runs))
    assert runs["seed"].nunique() == ns["spec"].runs  # one realisation per run


def _microcontroller(ns: dict[str, Any]) -> None:
    assert ns["python_step"].native is False
    assert ns["summary"]["variables"] == ns["python_step"].basis.size


def _gymnasium(ns: dict[str, Any]) -> None:
    assert ns["reward"] == -ns["info"]["stage_cost"]
    assert len(ns["scores"].returns) == 5


CHECKS = {
    "getting-started.md": _getting_started,
    "trajectories.md": _trajectories,
    "off-model.md": _off_model,
    "campaigns.md": _campaigns,
    "microcontroller.md": _microcontroller,
    "gymnasium.md": _gymnasium,
}
PYTHON_PAGES = [page for page in PAGES if blocks(page, "python")]


def test_every_checked_page_has_examples():
    assert {page.name for page in PYTHON_PAGES} == set(CHECKS)


@pytest.mark.parametrize("page", PYTHON_PAGES, ids=lambda page: page.name)
def test_page_python_examples_run(page, monkeypatch):
    monkeypatch.chdir(ROOT)
    namespace: dict[str, Any] = {"__name__": f"docs_{page.stem}"}
    for block in blocks(page, "python"):
        exec(compile(block, str(page), "exec"), namespace)  # noqa: S102 - our own pages
    CHECKS[page.name](namespace)


TOML_BLOCKS = [(page, i, block) for page in PAGES for i, block in enumerate(blocks(page, "toml"))]


@pytest.mark.parametrize("page, index, block", TOML_BLOCKS,
                         ids=[f"{page.name}-{i}" for page, i, _ in TOML_BLOCKS])
def test_page_scenario_examples_load(page, index, block, tmp_path):
    import rlmpc
    from rlmpc.studies.scenario import to_toml

    path = tmp_path / f"{page.stem}_{index}.toml"
    path.write_text(block)
    scenario = rlmpc.load_scenario(path)
    written = tmp_path / "written.toml"
    written.write_text(to_toml(scenario))
    assert rlmpc.load_scenario(written) == scenario


def test_a_marked_block_is_left_out(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("# A page\n\n```python\nx = 1\n```\n\n<!-- no-exec -->\n```python\n"
                    "import rclpy\n```\n\n```toml\n[run]\n```\n")
    assert blocks(page, "python") == ["x = 1\n"]
    assert blocks(page, "toml") == ["[run]\n"]


def test_no_exec_marks_are_few():
    marked = sum(page.read_text().count(NO_EXEC) for page in PAGES)
    assert marked <= 5


# ---------------------------------------------------------------------------------------------
# The scenario reference: schema -> Markdown, on a schema pydantic makes from small models
# ---------------------------------------------------------------------------------------------

def _small_schema() -> dict:
    from pydantic import BaseModel, ConfigDict, Field

    class Table(BaseModel):
        model_config = ConfigDict(frozen=True, extra="forbid")

    class Wheel(Table):
        """A wheel | with a pipe and a [link][target] in its docstring."""
        radius: float = Field(0.05, gt=0.0, le=10.0, description="r, m")
        slip: tuple[float, float] = Field((0.15, 0.15), description="[i_l, i_r]")

    class Event(Table):
        """Slip on a window."""
        start: float = Field(ge=0.0, description="s")
        end: float = Field(gt=0.0, description="s")

    class Line(Table):
        """A straight line."""
        kind: Literal["line"] = "line"
        length: float = Field(1.0, gt=0.0, description="m | metres")

    class Circle(Table):
        """A circle."""
        kind: Literal["circle"] = "circle"
        radius: float = Field(3.0, gt=0.0, description="m")

    class Plant(Table):
        """The robot, as opposed to the model."""
        lag: float = Field(0.0, ge=0.0, lt=5.0, description="s")
        events: list[Event] = Field(default_factory=list, max_length=100,
                                    description="any number")

    class File(Table):
        """A scenario."""
        wheel: Wheel = Field(default_factory=Wheel)
        plant: Plant | None = None
        reference: Line | Circle = Field(default_factory=Circle, discriminator="kind")
        mode: Literal["linear", "nonlinear"] = Field("linear", description="which plant")
        steps: int | None = Field(None, ge=1, le=1000, description="samples")
        name: str = Field("run", min_length=1, max_length=20)
        weights: list[float] | list[list[float]] = Field([1.0, 2.0], description="q")

    return File.model_json_schema()


def _rows(markdown: str, heading: str) -> dict[str, list[str]]:
    """key -> cells of the table under ``heading`` (a heading line's text before ``{``)."""
    lines = markdown.splitlines()
    start = next(i for i, line in enumerate(lines)
                 if line.startswith("#") and line.lstrip("#").split("{")[0].strip() == heading)
    rows = {}
    for line in lines[start + 1:]:
        if line.startswith("#"):
            break
        if line.startswith("| `"):
            cells = [cell.strip() for cell in re.split(r"(?<!\\)\|", line)[1:-1]]
            rows[cells[0].strip("`")] = cells
    return rows


def test_schema_markdown_has_a_section_per_table_and_a_row_per_key():
    schema = _small_schema()
    markdown = generate.schema_markdown(schema)
    for heading, definition in [("`[wheel]`", "Wheel"), ("`[plant]`", "Plant"),
                                ("`[[plant.events]]`", "Event"),
                                ('`[reference]` with `kind = "line"`', "Line"),
                                ('`[reference]` with `kind = "circle"`', "Circle")]:
        rows = _rows(markdown, heading)
        assert list(rows) == list(schema["$defs"][definition]["properties"])
        assert all(len(cells) == 5 for cells in rows.values())  # no stray column separator
    top = _rows(markdown, "Top-level keys")
    assert list(top) == ["mode", "steps", "name", "weights"]  # the keys that are not tables


def test_schema_markdown_renders_types_ranges_defaults_and_meanings():
    markdown = generate.schema_markdown(_small_schema())
    wheel = _rows(markdown, "`[wheel]`")
    assert wheel["radius"] == ["`radius`", "number", "`0.05`", "`(0.0, 10.0]`", "r, m"]
    assert wheel["slip"][1:3] == ["array of 2 numbers", "`[0.15, 0.15]`"]
    event = _rows(markdown, "`[[plant.events]]`")
    assert event["start"][2:4] == ["required", "`>= 0.0`"]
    assert event["end"][2:4] == ["required", "`> 0.0`"]
    plant = _rows(markdown, "`[plant]`")
    assert plant["lag"][3] == "`[0.0, 5.0)`"
    assert plant["events"][1] == "array of tables (at most 100)"
    assert "(#plant-events)" in plant["events"][4]
    top = _rows(markdown, "Top-level keys")
    assert top["mode"][1:4] == ["string", '`"linear"`', 'one of `"linear"`, `"nonlinear"`']
    assert top["steps"][1:4] == ["integer", "", "`[1, 1000]`"]  # optional: null left out
    assert top["name"][3] == "length 1 to 20"
    assert top["weights"][1] == "array of numbers or array of (array of numbers)"


def test_schema_markdown_links_resolve_and_prose_stays_literal():
    markdown = generate.schema_markdown(_small_schema())
    anchors = set(re.findall(r"\{ #([a-z0-9-]+) \}", markdown))
    links = set(re.findall(r"\]\(#([a-z0-9-]+)\)", markdown))
    assert links and links <= anchors
    # a docstring's "[link][target]" must not become a reference link, a "|" in a cell no
    # column (the rows keep their five cells: test above)
    assert r"\[link\]\[target\]" in markdown
    assert _rows(markdown, '`[reference]` with `kind = "line"`')["length"][4] == r"m \| metres"


def test_schema_markdown_refuses_what_it_cannot_render():
    with pytest.raises(ValueError, match="only local references"):
        generate.schema_markdown({"type": "object", "properties": {
            "a": {"$ref": "https://example.org/other.json"}}})
    with pytest.raises(ValueError, match="root of the schema must be an object"):
        generate.schema_markdown({"type": "array", "items": {"type": "number"}})


# ---------------------------------------------------------------------------------------------
# The CLI reference: argparse -> Markdown
# ---------------------------------------------------------------------------------------------

def _small_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tool", description="A tool.")
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="run one file", description="Run one file.")
    run.add_argument("file", nargs="?", default=None, help="the file (default: none)")
    run.add_argument("--out", required=True, help="output folder")
    run.add_argument("--mode", choices=("fast", "slow"), default="fast",
                     help="how (default: %(default)s)")
    run.add_argument("--secret", help=argparse.SUPPRESS)
    show = commands.add_parser("show", help="show | a result")
    show.add_argument("--all", action="store_true", help="everything")
    return parser


def test_cli_markdown_has_every_command_usage_and_argument():
    parser = _small_parser()
    formatter_class = parser.formatter_class
    markdown = generate.cli_markdown(parser)
    assert parser.formatter_class is formatter_class  # the parser is left as it was
    run = _rows(markdown, "`tool run`")
    assert list(run) == ["-h`, `--help", "[file]", "--out OUT", "--mode MODE"]
    assert run["--out OUT"][1] == "required"
    assert run["--mode MODE"][1:4] == ["`fast`", "`fast`, `slow`", "how (default: fast)"]
    assert "secret" not in markdown
    assert _rows(markdown, "`tool show`")["--all"][1:4] == ["", "", "everything"]
    subparser = parser._subparsers._group_actions[0].choices["run"]
    usage = argparse.HelpFormatter("tool run", width=generate.USAGE_WIDTH)
    usage.add_usage(subparser.usage, subparser._actions, subparser._mutually_exclusive_groups)
    assert usage.format_help().strip() in markdown
    assert "\nshow | a result\n" in markdown  # the summary, a paragraph of its own


def test_cli_markdown_covers_every_rlmpc_command_and_option():
    from rlmpc.cli import _parser

    parser = _parser()
    markdown = generate.cli_markdown(parser)
    commands = parser._subparsers._group_actions[0].choices
    for name, subparser in commands.items():
        written = " ".join(cells[0] for cells in _rows(markdown, f"`rlmpc {name}`").values())
        for action in subparser._actions:
            for option in action.option_strings:
                assert re.search(rf"`{re.escape(option)}[ `]", written), (name, option)


def test_docstring_roles_read_as_code():
    html = ("<p>See :class:<code>~rlmpc.sets.zonotope.Zonotope</code> and "
            ":func:<code>rlmpc.simulate</code>.</p>\n<p>Quick use::</p>")
    out = generate.on_page_content(html, page=None)
    assert "<p>See <code>Zonotope</code> and <code>rlmpc.simulate</code>.</p>" in out
    assert out.endswith("<p>Quick use:</p>")


def test_markers_are_filled_between_them_and_the_rest_kept():
    marker = generate.SCENARIO_MARKER
    end = generate.end_marker(marker)
    assert end == "<!-- end generated: scenario-reference -->"
    lone = f"# Keys\n\nIntro.\n\n{marker}\n"
    filled = generate.fill_markers(lone, {marker: "| a | b |\n"})
    assert filled == f"# Keys\n\nIntro.\n\n{marker}\n| a | b |\n{end}\n"
    again = generate.fill_markers(filled + "After.\n", {marker: "| c |\n"})
    assert again == f"# Keys\n\nIntro.\n\n{marker}\n| c |\n{end}\nAfter.\n"
    assert generate.fill_markers(again, {marker: "| c |\n"}) == again
    quoted = f"A page holds the line `{marker}` where it goes.\n"
    assert generate.fill_markers(quoted, {marker: "| a |\n"}) == quoted  # prose, not a marker


MARKED = [page for page in PAGES if generate.has_marker(page.read_text())]


def test_the_committed_references_are_what_the_code_generates():
    """The copies committed between the markers are current: if not, run
    ``python docs/hooks/generate.py`` (a change to the CLI or the schema changes them)."""
    references = generate.generated_references()
    assert (DOCS / "scenario-reference.md") in MARKED
    assert generate.end_marker(generate.SCENARIO_MARKER) in (
        DOCS / "scenario-reference.md").read_text()
    for page in MARKED:
        text = page.read_text()
        committed = [marker for marker in generate.MARKERS if generate.end_marker(marker) in text]
        current = generate.fill_markers(text, {m: references[m] for m in committed})
        assert current == text, f"{page.name} is stale: run python docs/hooks/generate.py"


def test_writing_pages_refuses_an_unmarked_page_before_writing(tmp_path):
    marked, unmarked = tmp_path / "a.md", tmp_path / "b.md"
    marked.write_text(f"{generate.SCENARIO_MARKER}\n")
    unmarked.write_text("# nothing to fill\n")
    with pytest.raises(ValueError, match="no generated-reference marker"):
        generate.write_pages([marked, unmarked])
    assert marked.read_text() == f"{generate.SCENARIO_MARKER}\n"


# ---------------------------------------------------------------------------------------------
# The math: reST directives -> arithmatex -> MathML
# ---------------------------------------------------------------------------------------------

def _hook(name: str, folder: str = "hooks"):
    """A module of the site's own (a hook or a script), which is not part of the package."""
    spec = importlib.util.spec_from_file_location(f"docs_{name}", DOCS / folder / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


mathml = _hook("mathml")


def test_directives_become_arithmatex_blocks_and_roles_inline_math():
    text = ["Text with :math:`a^2` inline.", ".. math:: x = 1,", "    \\quad y = 2", "",
            "After.", "  .. math::", "", "      u = K e", "", "      v = r w", "", "End."]
    out = mathml.directives_to_arithmatex(text)
    assert out[0] == "Text with \\(a^2\\) inline."
    joined = "\n".join(out)
    assert "\n$$\nx = 1,\n\\quad y = 2\n$$\n" in joined  # the same line and its continuation
    assert "\n  $$\n  u = K e\n  $$\n" in joined  # an indented block, at the directive's indent
    assert "\n  $$\n  v = r w\n  $$\n" in joined  # a blank line separates equations
    assert out[out.index("After.") - 1] == "" and out[-1] == "End."
    assert ".. math" not in joined and text[1] == ".. math:: x = 1,"  # input left as it was
    # the syntax shown as code stays code; a role after code is still a role
    shown = "Write ``:math:`x` `` or `.. math::`; then :math:`y`."
    assert mathml.directives_to_arithmatex([shown]) == [
        "Write ``:math:`x` `` or `.. math::`; then \\(y\\)."]


def test_formulas_become_mathml_with_their_latex_kept():
    page = ('<p>a</p><div class="arithmatex">\\[\\frac{a}{b} &lt; \\sqrt{2}\\]</div>'
            '<p>and <span class="arithmatex">\\(x_k\\)</span></p>')
    out = mathml.render_math(page)
    assert out.count("<math ") == 2 and 'display="block"' in out and 'display="inline"' in out
    assert "<mfrac>" in out and "<msqrt>" in out and "<msub>" in out
    annotations = re.findall(r'<annotation encoding="application/x-tex">(.*?)</annotation>', out)
    assert annotations == ["\\frac{a}{b} &lt; \\sqrt{2}", "x_k"]
    assert "arithmatex" not in out


def test_rows_at_the_top_level_are_aligned_as_sphinx_does():
    out = mathml.to_mathml("F_x &= a \\\\ F_y &= b", display=True)
    assert out.count("<mtr>") == 2 and "<mi>&</mi>" not in out


@pytest.mark.parametrize("tex", ["x_", "\\notacommand x", "x^1^2", "\\left( x"])
def test_a_formula_that_does_not_convert_is_refused_by_name(tex):
    with pytest.raises(mathml.MathError, match=re.escape(repr(tex))):
        mathml.to_mathml(tex, display=True)


def test_math_that_arithmatex_left_is_refused():
    with pytest.raises(mathml.MathError, match="left unrendered"):
        mathml.render_math("<p>.. math:: x = 1</p>")
    assert mathml.render_math("<p>write <code>.. math::</code></p>") == (
        "<p>write <code>.. math::</code></p>")


def _docstrings() -> list[tuple[str, str]]:
    import ast

    found = []
    for module in sorted((ROOT / "src" / "rlmpc").rglob("*.py")):
        tree = ast.parse(module.read_text(), str(module))
        for node in ast.walk(tree):
            if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef,
                                 ast.AsyncFunctionDef)):
                doc = ast.get_docstring(node)
                if doc and (".. math::" in doc or ":math:`" in doc):
                    found.append((f"{module.relative_to(ROOT)}:{getattr(node, 'name', '')}",
                                  doc))
    return found


DOCSTRINGS = _docstrings()


def test_the_package_writes_math_in_docstrings():
    assert len(DOCSTRINGS) >= 20


@pytest.mark.parametrize("where, doc", DOCSTRINGS, ids=[where for where, _ in DOCSTRINGS])
def test_every_docstring_formula_converts(where, doc):
    """Every formula, documented on the site or not (private functions' too), converts."""
    out = "\n".join(mathml.directives_to_arithmatex(doc.splitlines()))
    formulas = re.findall(r"^[ \t]*\$\$\n(.*?)\n[ \t]*\$\$$", out, re.M | re.S)
    formulas += re.findall(r"\\\((.*?)\\\)", out)
    assert formulas and ".. math::" not in out
    for tex in formulas:
        assert "<math " in mathml.to_mathml(tex, display=True)


# ---------------------------------------------------------------------------------------------
# The site
# ---------------------------------------------------------------------------------------------

def test_site_builds_strict(tmp_path):
    """``mkdocs build --strict``: links, anchors, docstrings and both generated references.

    About 5 s on a 2-core machine (measured); the timeout only stops a hung build.
    """
    site = tmp_path / "site"
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    build = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file",
         str(ROOT / "mkdocs.yml"), "--site-dir", str(site)],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stdout + build.stderr
    from rlmpc.studies.schema import scenario_json_schema

    from rlmpc.cli import _parser

    cli = (site / "cli" / "index.html").read_text()
    # a page that quotes a marker in its prose does not get the reference
    assert 'id="rlmpc-paper"' not in (site / "development" / "index.html").read_text()
    for name in _parser()._subparsers._group_actions[0].choices:
        assert f'id="rlmpc-{name}"' in cli
    keys = (site / "scenario-reference" / "index.html").read_text()
    assert keys.count('<h2 id="robot') == 1  # the committed copy replaced, not doubled
    for name in scenario_json_schema()["properties"]:
        assert f"[{name}]" in keys or f"<code>{name}</code>" in keys
    api = (site / "api" / "control" / "index.html").read_text()
    assert 'id="rlmpc.RobustLMPC"' in api
    # the API index's tables link to the objects' own headings
    links = re.findall(r"\]\((\w+)\.md#([\w.]+)\)", (DOCS / "api" / "index.md").read_text())
    assert len(links) >= 40
    missing = [(page, anchor) for page, anchor in links
               if f'id="{anchor}"' not in (site / "api" / page / "index.html").read_text()]
    assert not missing
    # the math is MathML, none of it left as LaTeX for the reader
    model = (site / "api" / "model" / "index.html").read_text()
    assert model.count("<math ") >= 5 and "arithmatex" not in model


# ---------------------------------------------------------------------------------------------
# The figures: linked, present, small, and made by docs/scripts/figures.py
# ---------------------------------------------------------------------------------------------

figures = _hook("figures", "scripts")
FIGURES = DOCS / "figures"
_IMAGE = re.compile(r"!\[[^\]]*\]\(([^)\s]+)\)")


def _linked_images() -> list[tuple[Path, Path]]:
    """(page, image) for every Markdown image of the pages, outside fenced code."""
    found = []
    for page in PAGES:
        text = re.sub(r"^```.*?^```", "", page.read_text(), flags=re.M | re.S)
        for target in _IMAGE.findall(text):
            if not re.match(r"[a-z]+://", target):
                found.append((page, (page.parent / target).resolve()))
    return found


def test_every_image_a_page_links_exists():
    images = _linked_images()
    assert len(images) >= 9
    missing = [f"{page.relative_to(ROOT)}: {image}" for page, image in images
               if not image.is_file()]
    assert not missing


def test_every_committed_figure_is_drawn_by_the_script_linked_and_small():
    drawn = {name for _, files in figures.FIGURES.values() for name in files}
    committed = {path.name for path in FIGURES.glob("*.png")}
    assert committed == drawn
    linked = {image for _, image in _linked_images()}
    for name in committed:
        assert (FIGURES / name).resolve() in linked, name
        assert (FIGURES / name).stat().st_size <= figures.MAX_BYTES, name


def test_the_paths_figure_has_every_shipped_reference_kind():
    import rlmpc

    kinds = {rlmpc.load_scenario(path).reference_kind for path in ROOT.glob("examples/*.toml")}
    assert kinds == {kind for kind, _, _ in figures.PATH_EXAMPLES}


def test_the_script_reproduces_the_committed_figures(tmp_path):
    """Every figure drawn again from the package (about 25 s): same files, same pixel sizes.
    Pixels are not compared: they follow the working tree's code and matplotlib's version."""
    from PIL import Image

    written = figures.draw(list(figures.FIGURES), tmp_path)
    assert sorted(path.name for path in written) == sorted(p.name for p in FIGURES.glob("*.png"))
    assert not list(tmp_path.glob(".figures-*"))  # the scratch folder is gone
    for path in written:
        with Image.open(path) as new, Image.open(FIGURES / path.name) as old:
            assert new.size == old.size, path.name
            assert new.mode == "P" and len(new.getcolors(maxcolors=256) or ()) > 8, path.name
        assert path.stat().st_size <= figures.MAX_BYTES


def test_the_script_refuses_an_unknown_figure_before_drawing(tmp_path):
    with pytest.raises(ValueError, match="unknown figures \\['fig9'\\]"):
        figures.draw(["paths", "fig9"], tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_the_pages_agree_on_the_test_suites_time():
    said = {}
    for path in (ROOT / "README.md", DOCS / "getting-started.md", DOCS / "development.md"):
        text = " ".join(path.read_text().split())
        said[path.name] = re.findall(r"runs the test suite \(about ([a-z ]+?) minutes", text) + \
            re.findall(r"suite \(about ([a-z ]+?) minutes of tests", text)
    assert all(said.values()), said
    assert len({time for times in said.values() for time in times}) == 1, said
