"""The README's examples run as written, its quick start is what CI runs, and its links into
the documentation resolve. Nothing here depends on the working directory."""

import re
from pathlib import Path

import numpy as np

import rlmpc

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def _blocks(language: str) -> list[str]:
    return re.findall(rf"^```{language}\n(.*?)^```", README.read_text(), re.M | re.S)


def test_readme_python_example_runs():
    blocks = _blocks("python")
    assert blocks
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, str(README), "exec"), namespace)  # noqa: S102 - our own README
    problem, result = namespace["problem"], namespace["result"]
    assert namespace["controller"].tube.check.invariant  # A_K Z + D inside Z, certified
    assert result.violations == 0
    low, high = problem.wheel_speed_bounds  # the command guard: every command within limits
    assert np.all((low <= result.wheel_speeds) & (result.wheel_speeds <= high))


def test_readme_scenario_example_loads(tmp_path):
    (block,) = _blocks("toml")
    path = tmp_path / "eight.toml"
    path.write_text(block)
    scenario = rlmpc.load_scenario(path)
    assert scenario.reference_kind == "figure_eight" and scenario.plant == "nonlinear"
    assert len(scenario.slip_events) == 1


def test_quick_start_is_two_commands_and_ci_runs_the_second():
    start = README.read_text().split("## Quick start", 1)[1].split("\n## ", 1)[0]
    commands = re.findall(r"^```bash\n(.*?)\n```", start, re.M | re.S)
    assert commands == ['pip install . && rlmpc paper --out results',
                        'pip install ".[test]" && python -m pytest']
    assert commands[1] in (ROOT / ".ci" / "run").read_text()


def test_readme_links_resolve():
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", README.read_text())
    local = [link for link in links if not re.match(r"[a-z]+://", link)]
    assert any(link.startswith("docs/") for link in local)
    missing = [link for link in local if not (ROOT / link).is_file()]
    assert not missing
    assert len(README.read_text().splitlines()) <= 300
