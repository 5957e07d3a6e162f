"""The files of a campaign's folder: ``campaign.json``, the chunk parts and the traces.

``campaign.json`` holds the campaign's settings and is written before any part, so that a
rerun with the same ``out`` can check that the folder holds this very campaign. Each
finished chunk is written as ``parts/chunk_XXXXX.parquet`` (temporary name, fsync, then
``os.replace``: :func:`rlmpc.studies.store.replace_into`), after the traces of its runs
(``traces/run_XXXXX.parquet``); each part carries the hash of the campaign's settings and
its chunk in its metadata, and every part is checked against both (and against the runs
and controllers it must hold) before it is used.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import CampaignError, DamagedStoreError, DependencyError
from .campaign_spec import Chunk
from .store import make_dirs, replace_into

__all__ = ["trace_path"]

_ENVELOPE_KEY = b"rlmpc.envelopes"
_CAMPAIGN_KEY = b"rlmpc.studies.campaign"  # settings_digest of the campaign that wrote the part
_CHUNK_KEY = b"rlmpc.chunk"  # {"index": i, "point": p} of the chunk the part holds
_PART_NAME = re.compile(r"^chunk_(\d+)\.parquet$")


def _pyarrow() -> Any:
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError:
        raise DependencyError(
            "campaigns write Parquet and need pyarrow; install it with: "
            "pip install 'rlmpc[campaign]'"
        ) from None
    return pyarrow


_replace_into: Callable[[Path, Callable[[Path], object]], None] = replace_into


def _write_json(path: Path, content: Any) -> None:
    text = json.dumps(content, indent=2) + "\n"
    _replace_into(path, lambda p: p.write_text(text))


def _write_table(path: Path, columns: dict[str, Any], metadata: dict[bytes, bytes] | None = None
                 ) -> None:
    pa = _pyarrow()
    table = pa.table(columns)
    if metadata:
        table = table.replace_schema_metadata(metadata)
    _replace_into(path, lambda p: pa.parquet.write_table(table, p))


def _columns(rows: list[dict[str, Any]]) -> dict[str, list[Any]]:
    return {key: [row[key] for row in rows] for key in rows[0]}


def _part(out: Path, index: int) -> Path:
    return out / "parts" / f"chunk_{index:05d}.parquet"


def trace_path(out: Path, run: int, point: int | None = None) -> Path:
    """``traces/run_XXXXX.parquet``, or ``run_XXXXX_point_PPP.parquet`` in a grid campaign."""
    name = f"run_{run:05d}" + ("" if point is None else f"_point_{point:03d}")
    return Path(out) / "traces" / f"{name}.parquet"


def _save_chunk(out: Path, result: dict[str, Any], grid: bool, digest: str) -> None:
    """Traces first, then the part: a part on disk means its chunk is complete.

    The part's metadata names its campaign (``digest``) and its chunk, for :func:`_read_part`.
    """
    if result["traces"]:
        make_dirs(out / "traces")
    for run, tables in result["traces"].items():
        merged = {key: np.concatenate([np.asarray(t[key]) for t in tables])
                  for key in tables[0]}
        _write_table(trace_path(out, run, result["point"] if grid else None), merged)
    envelopes = json.dumps(result["envelopes"]).encode()
    columns: dict[str, Any] = _columns(result["rows"])
    columns["seed"] = np.asarray(columns["seed"], dtype=np.uint64)  # 64-bit seeds
    label = json.dumps({"index": result["index"], "point": result["point"]}).encode()
    _write_table(_part(out, result["index"]), columns,
                 {_ENVELOPE_KEY: envelopes, _CAMPAIGN_KEY: digest.encode(), _CHUNK_KEY: label})


def _finished(out: Path, chunks: Sequence[Chunk], digest: str, pa: Any) -> set[int]:
    """The indices of the chunks whose part is in ``out/parts``, each part checked first."""
    done: set[int] = set()
    for entry in sorted((out / "parts").iterdir()):
        match = _PART_NAME.match(entry.name)
        if match is None:
            continue
        index = int(match.group(1))
        if index >= len(chunks) or entry != _part(out, index):
            raise DamagedStoreError(
                f"{entry} is no chunk of this campaign (its chunks are chunk_00000 to "
                f"{_part(out, len(chunks) - 1).name}); delete {entry} and rerun, or choose "
                "another --out")
        _read_part(pa, entry, chunks[index], digest)
        done.add(index)
    return done


def _read_part(pa: Any, path: Path, chunk: Chunk, digest: str) -> Any:
    """The table of a finished part, once checked to be chunk ``chunk`` of this campaign, whole.

    Invariant: a returned part holds exactly one row per (run of the chunk, controller), all at
    the chunk's grid point, and was written by the campaign whose settings hash is ``digest``.
    """
    redo = f"delete {path} and rerun to redo that chunk"
    try:
        table = pa.parquet.read_table(path)
        meta = table.schema.metadata or {}
        envelopes = json.loads(meta[_ENVELOPE_KEY]) if _ENVELOPE_KEY in meta else None
        label = json.loads(meta[_CHUNK_KEY]) if _CHUNK_KEY in meta else None
    except (OSError, ValueError, pa.ArrowException) as e:
        raise DamagedStoreError(f"{path} is damaged ({_one_line(e)}); {redo}") from None
    campaign = meta.get(_CAMPAIGN_KEY)
    if campaign is None:
        raise DamagedStoreError(f"{path} does not name its campaign (no settings hash in its "
                                f"metadata); {redo}")
    if campaign != digest.encode():
        found = campaign.decode(errors="replace")[:12]
        raise DamagedStoreError(
            f"{path} belongs to another campaign (settings hash {found}..., this campaign's "
            f"{digest[:12]}...); {redo}, or choose another --out")
    if label != {"index": chunk.index, "point": chunk.point}:
        raise DamagedStoreError(f"{path} is labelled as another chunk ({label}); {redo}")
    if not isinstance(envelopes, dict) or set(envelopes) != set(chunk.controllers):
        raise DamagedStoreError(f"{path} lacks the error envelopes of its controllers; {redo}")
    missing = [c for c in ("run", "point", "controller") if c not in table.column_names]
    if missing:
        raise DamagedStoreError(f"{path} lacks the column(s) {', '.join(missing)}; {redo}")
    keys = list(zip(*(table.column(c).to_pylist() for c in ("run", "point", "controller"))))
    twice = len(keys) - len(set(keys))
    if twice:
        raise DamagedStoreError(f"{path} holds {twice} duplicate row(s) (a run of a controller "
                                f"more than once); {redo}")
    wanted = {(run, chunk.point, name) for run in range(chunk.first, chunk.stop)
              for name in chunk.controllers}
    if set(keys) != wanted:
        raise DamagedStoreError(
            f"{path} holds {len(keys)} rows that are not the {len(wanted)} of runs "
            f"{chunk.first} to {chunk.stop - 1} x {', '.join(chunk.controllers)} at grid point "
            f"{chunk.point}; {redo}")
    return table


def _claim(out: Path, settings: dict[str, Any]) -> bool:
    """Check that ``out`` holds this very campaign, or save its settings; True if saved now.

    Called only while holding ``out``'s lock. ``campaign.json`` is written before any part, so
    parts without it mean a damaged folder, never a fresh one.
    """
    path = out / "campaign.json"
    if not path.exists():
        finished = list((out / "parts").glob("chunk_*.parquet"))
        if finished:
            raise DamagedStoreError(
                f"{path} is missing but {out / 'parts'} holds {len(finished)} finished "
                "chunk(s); restore campaign.json, or choose another --out")
        _write_json(path, settings)
        return True
    try:
        found = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise DamagedStoreError(f"{path} is unreadable ({_one_line(e)}); restore it, or "
                                "choose another --out") from None
    if not isinstance(found, dict):
        raise DamagedStoreError(
            f"{path} is damaged: it holds {json.dumps(found)[:40]}, not a campaign's settings; "
            "restore it, or choose another --out")
    if found != settings:
        differ = sorted(k for k in set(found) | set(settings)
                        if found.get(k) != settings.get(k))
        raise CampaignError(
            f"{out} holds another campaign (it differs in {', '.join(differ)}); rerun with "
            "the same scenario and options to resume it, or choose another --out")
    return False


def _one_line(error: BaseException) -> str:
    text = " ".join(str(error).split())
    return text if len(text) <= 160 else text[:157] + "..."


def _remove(paths: Sequence[Path]) -> None:
    """Remove files and (empty) folders, last first; what cannot be removed is left."""
    for path in reversed(paths):
        try:
            if path.is_dir():
                path.rmdir()
            else:
                path.unlink(missing_ok=True)
        except OSError:
            pass
