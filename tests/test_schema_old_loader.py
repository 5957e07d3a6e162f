"""The schema's loader against the hand-written one it replaces (tests/_old_scenario.py):
every example and a generated corpus load to the same Scenario, or both refuse."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

import _old_scenario as old
import _scenario_corpus as corpus
import pytest
import test_hostile_input as hostile
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rlmpc.errors import ScenarioError
from rlmpc.studies import scenario as new

ROOT = Path(__file__).resolve().parents[1]
FILES = sorted(p for folder in (ROOT / "examples", ROOT / "src" / "rlmpc" / "scenarios")
               for p in folder.iterdir() if p.suffix in (".toml", ".yaml", ".yml"))
EXAMPLES = int(os.environ.get("RLMPC_COMPARE_EXAMPLES", "300"))
COUNTS: dict[str, int] = {}
DIFFERENT: list[tuple[str, str]] = []
NAMES = [f.name for f in dataclasses.fields(new.Scenario)]


def _values(scenario: Any) -> str:
    return repr(tuple(getattr(scenario, name) for name in NAMES if name != "source"))


def _load(loader: Any, path: Path) -> tuple[Any, str]:
    try:
        return loader.load_scenario(path), ""
    except ScenarioError as e:
        return None, str(e)
    except Exception as e:
        if loader is new:
            raise
        return None, f"CRASH {type(e).__name__}: {e}"


def _compare(path: Path, kind: str) -> None:
    before, refused_before = _load(old, path)
    after, refused_after = _load(new, path)
    assert (before is None) == (after is None), (path.read_text()[:500], refused_before,
                                                 refused_after)
    if before is not None:
        assert _values(before) == _values(after), path.read_text()[:500]
        assert old.to_toml(before) == new.to_toml(after)
        assert before.as_dict() == after.as_dict()
        outcome = "loaded"
    else:
        assert "\n" not in refused_after
        same = refused_before == refused_after
        outcome = "refused, same message" if same else "refused, other message"
        if refused_before.startswith("CRASH"):
            outcome = f"old loader crashed ({refused_before.split(':')[0][6:]}), new refused"
            DIFFERENT.append((refused_before, refused_after))
        if not same and len(DIFFERENT) < 400:
            DIFFERENT.append((refused_before, refused_after))
    COUNTS[f"{kind}: {outcome}"] = COUNTS.get(f"{kind}: {outcome}", 0) + 1


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_every_shipped_file_loads_the_same(path: Path) -> None:
    _compare(path, "shipped")


def _case(tmp_path_factory: pytest.TempPathFactory, kind: str, data: dict[str, Any],
          suffix: str) -> None:
    path = corpus.write(tmp_path_factory.mktemp("c"), data, suffix)
    _compare(path, kind)


SETTINGS = settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
                    suppress_health_check=list(HealthCheck))


@SETTINGS
@given(corpus.valid_data(), st.sampled_from([".toml", ".yaml"]))
def test_valid_corpus(tmp_path_factory: pytest.TempPathFactory, data: dict[str, Any],
                      suffix: str) -> None:
    _case(tmp_path_factory, "valid", data, suffix)


@SETTINGS
@given(corpus.near_paper_data(), st.sampled_from([".toml", ".yaml"]))
def test_near_paper_corpus(tmp_path_factory: pytest.TempPathFactory, data: dict[str, Any],
                           suffix: str) -> None:
    _case(tmp_path_factory, "near paper", data, suffix)


@SETTINGS
@given(corpus.mutated_data(), st.sampled_from([".toml", ".yaml"]))
def test_mutated_corpus(tmp_path_factory: pytest.TempPathFactory, data: dict[str, Any],
                        suffix: str) -> None:
    _case(tmp_path_factory, "mutated", data, suffix)


@SETTINGS
@given(st.one_of(hostile._typed_data(), hostile._scenario_data()),
       st.sampled_from([".toml", ".yaml"]))
def test_hostile_corpus(tmp_path_factory: pytest.TempPathFactory, data: dict[str, Any],
                        suffix: str) -> None:
    path = tmp_path_factory.mktemp("h") / f"s{suffix}"
    import yaml
    path.write_text(hostile._to_toml(data) if suffix == ".toml" else yaml.safe_dump(data),
                    encoding="utf-8", errors="surrogatepass")
    _compare(path, "hostile")


@SETTINGS
@given(hostile._mutated(), st.sampled_from([".toml", ".yaml"]))
def test_hostile_text_corpus(tmp_path_factory: pytest.TempPathFactory, text: str,
                             suffix: str) -> None:
    path = tmp_path_factory.mktemp("t") / f"s{suffix}"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    _compare(path, "hostile text")


def test_report() -> None:
    Path("/tmp/schema_compare.json").write_text(json.dumps(
        {"counts": COUNTS, "different": DIFFERENT}, indent=1))
    print(json.dumps(COUNTS, indent=1))
