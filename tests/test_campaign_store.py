"""The campaign store: one campaign per folder, checked parts, no orphans, no half files.

Campaigns here are small (a few runs of 10-20 steps) so that each test takes a few seconds; the
ones that start processes bound every wait and clean up after themselves.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import rlmpc
from rlmpc.cli import main
from rlmpc.errors import CampaignError, CampaignLockedError, DamagedStoreError
from rlmpc.studies import store as store_module
from rlmpc.studies.campaign import run_campaign
from rlmpc.studies.campaign_rows import TIMING_COLUMNS
from rlmpc.studies.campaign_spec import CampaignSpec, run_seed
from rlmpc.studies.scenario import paper_scenario
from rlmpc.studies.store import LOCK_NAME, FolderLock

SCENARIO = replace(paper_scenario(), steps=10)
SPEC = CampaignSpec(SCENARIO, runs=6, chunk_size=2, seed=5)  # 3 chunks of 2 runs
SRC = str(Path(rlmpc.__file__).resolve().parents[1])


def _store(out: Path) -> pd.DataFrame:
    return pd.read_parquet(out / "runs.parquet").drop(columns=list(TIMING_COLUMNS))


def _snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(folder.rglob("*"))}


def _env() -> dict[str, str]:
    path = os.environ.get("PYTHONPATH")
    return {**os.environ, "PYTHONPATH": SRC if not path else f"{SRC}{os.pathsep}{path}"}


@pytest.fixture(scope="module")
def whole(tmp_path_factory: pytest.TempPathFactory) -> pd.DataFrame:
    """SPEC run uninterrupted: what every resumed or repaired store must equal."""
    out = tmp_path_factory.mktemp("whole")
    assert run_campaign(SPEC, out, workers=1, progress=False).complete
    return _store(out)


# --- one campaign per folder ----------------------------------------------------------------


def _race(out: Path, seeds: tuple[int, int]) -> list[object]:
    """Two campaigns with different seeds started together into ``out``: what each returned."""
    barrier = threading.Barrier(len(seeds))
    outcome: list[object] = [None] * len(seeds)

    def one(i: int) -> None:
        spec = CampaignSpec(SCENARIO, runs=8, chunk_size=1, seed=seeds[i])
        barrier.wait()
        try:
            outcome[i] = run_campaign(spec, out, workers=1, progress=False)
        except CampaignError as e:
            outcome[i] = e

    threads = [threading.Thread(target=one, args=(i,)) for i in range(len(seeds))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=120)
        assert not thread.is_alive()
    return outcome


def _only(out: Path, seed: int, runs: int = 8) -> None:
    """The store in ``out`` is whole and holds the runs of campaign ``seed`` only."""
    store = pd.read_parquet(out / "runs.parquet")
    assert sorted(store["run"].unique()) == list(range(runs))
    assert len(store) == 2 * runs
    for run, seed_of_run in zip(store["run"], store["seed"]):
        assert seed_of_run == run_seed(seed, run)
    assert json.loads((out / "campaign.json").read_text())["seed"] == seed
    assert not (out / LOCK_NAME).exists()


def test_two_campaigns_racing_into_one_folder_never_both_run_nor_mix(tmp_path: Path) -> None:
    for attempt in range(6):
        out = tmp_path / f"race{attempt}"
        outcome = _race(out, (1, 2))
        ran = [i for i, o in enumerate(outcome) if not isinstance(o, Exception)]
        assert len(ran) == 1, outcome
        refused = outcome[1 - ran[0]]
        assert isinstance(refused, CampaignError) and str(out) in str(refused)
        assert "\n" not in str(refused)
        if isinstance(refused, CampaignLockedError):  # overlapped: the owner is named
            assert f"pid {os.getpid()}" in str(refused)
        else:  # the first had finished: the second saw its settings
            assert "holds another campaign" in str(refused)
        _only(out, (1, 2)[ran[0]])


_RACER = """
import sys, time
from dataclasses import replace
from pathlib import Path
from rlmpc.studies.campaign import run_campaign
from rlmpc.studies.campaign_spec import CampaignSpec
from rlmpc.errors import CampaignError
from rlmpc.studies.scenario import paper_scenario

seed, out, gate = int(sys.argv[1]), sys.argv[2], Path(sys.argv[3])
spec = CampaignSpec(replace(paper_scenario(), steps=10), runs=8, chunk_size=1, seed=seed)
(gate / f"ready{seed}").touch()
deadline = time.monotonic() + 60
while len(list(gate.glob("ready*"))) < 2 and time.monotonic() < deadline:
    time.sleep(0.001)
try:
    run_campaign(spec, out, workers=1, progress=False)
    print("ran")
except CampaignError as e:
    print("refused", e)
"""


def test_two_processes_racing_into_one_folder_never_both_run_nor_mix(tmp_path: Path) -> None:
    for attempt in range(2):
        out, gate = tmp_path / f"race{attempt}", tmp_path / f"gate{attempt}"
        gate.mkdir()
        racers = [subprocess.Popen([sys.executable, "-c", _RACER, str(seed), str(out),
                                    str(gate)], stdout=subprocess.PIPE, text=True, env=_env())
                  for seed in (1, 2)]
        try:
            said = [racer.communicate(timeout=120)[0].strip() for racer in racers]
        finally:
            for racer in racers:
                racer.kill()
        assert sorted(s.split()[0] for s in said) == ["ran", "refused"], said
        _only(out, (1, 2)[[s.split()[0] for s in said].index("ran")])


def test_a_held_folder_is_refused_naming_its_owner(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "mc"
    out.mkdir()
    lock = FolderLock(out)
    assert lock.acquire() is None
    try:
        before = _snapshot(out)
        with pytest.raises(CampaignLockedError) as raised:
            run_campaign(SPEC, out, workers=1, progress=False)
        message = str(raised.value)
        assert str(out) in message and f"pid {os.getpid()}" in message
        assert socket.gethostname() in message and "choose another --out" in message
        assert _snapshot(out) == before  # nothing written by the refused campaign
        code = main(["montecarlo", "--runs", "2", "--out", str(out), "--workers", "1"])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and err[0].startswith("rlmpc: error: ")
        assert "is in use by another campaign" in err[0]
    finally:
        lock.release()
    assert not (out / LOCK_NAME).exists()
    assert run_campaign(SPEC, out, workers=1, progress=False).complete  # free again


def test_a_stale_lock_of_a_dead_process_is_taken_over(tmp_path: Path, whole: pd.DataFrame,
                                                      caplog: pytest.LogCaptureFixture) -> None:
    out = tmp_path / "mc"
    assert not run_campaign(SPEC, out, workers=1, progress=False, max_chunks=1).complete
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait(timeout=60)
    record = {"pid": dead.pid, "host": socket.gethostname(), "started": "then"}
    (out / LOCK_NAME).write_text(json.dumps(record))  # as a holder killed with -9 leaves it
    with caplog.at_level("WARNING", logger="rlmpc.studies.campaign"):
        result = run_campaign(SPEC, out, workers=1, progress=False)
    assert result.complete and result.chunks_run == 2  # resumed, not restarted
    notes = [r.getMessage() for r in caplog.records if "taking it over" in r.getMessage()]
    assert len(notes) == 1 and f"pid {dead.pid}" in notes[0] and str(out) in notes[0]
    assert not (out / LOCK_NAME).exists()
    pd.testing.assert_frame_equal(_store(out), whole)


# --- damage -------------------------------------------------------------------------------


def _partial(out: Path) -> Path:
    """SPEC with 2 of its 3 chunks done; returns the folder of parts."""
    assert not run_campaign(SPEC, out, workers=1, progress=False, max_chunks=2).complete
    return out / "parts"


def _rewrite(path: Path, table: pa.Table) -> None:
    pq.write_table(table, path)


def _truncate(parts: Path, other: Path) -> Path:
    part = parts / "chunk_00001.parquet"
    part.write_bytes(part.read_bytes()[: part.stat().st_size // 2])
    return part


def _empty(parts: Path, other: Path) -> Path:
    part = parts / "chunk_00000.parquet"
    part.write_bytes(b"")
    return part


def _from_another_campaign(parts: Path, other: Path) -> Path:
    run_campaign(replace(SPEC, seed=6), other, workers=1, progress=False, max_chunks=2)
    part = parts / "chunk_00001.parquet"
    part.write_bytes((other / "parts" / "chunk_00001.parquet").read_bytes())
    return part


def _duplicate_rows(parts: Path, other: Path) -> Path:
    part = parts / "chunk_00001.parquet"
    table = pq.read_table(part)
    _rewrite(part, pa.concat_tables([table, table]))
    return part


def _copied_to_another_chunk(parts: Path, other: Path) -> Path:
    part = parts / "chunk_00001.parquet"
    part.write_bytes((parts / "chunk_00000.parquet").read_bytes())
    return part


def _without_campaign_hash(parts: Path, other: Path) -> Path:
    part = parts / "chunk_00000.parquet"
    table = pq.read_table(part)
    meta = {k: v for k, v in table.schema.metadata.items() if k != b"rlmpc.studies.campaign"}
    _rewrite(part, table.replace_schema_metadata(meta))
    return part


def _rows_dropped(parts: Path, other: Path) -> Path:
    part = parts / "chunk_00000.parquet"
    table = pq.read_table(part)
    _rewrite(part, table.slice(0, 3))
    return part


def _unknown_chunk(parts: Path, other: Path) -> Path:
    part = parts / "chunk_00099.parquet"
    part.write_bytes((parts / "chunk_00000.parquet").read_bytes())
    return part


@pytest.mark.parametrize(("damage", "message"), [
    (_truncate, "is damaged"),
    (_empty, "is damaged"),
    (_from_another_campaign, "belongs to another campaign"),
    (_duplicate_rows, "holds 4 duplicate row"),
    (_copied_to_another_chunk, "is labelled as another chunk"),
    (_without_campaign_hash, "does not name its campaign"),
    (_rows_dropped, "holds 3 rows that are not the 4 of runs 0 to 1"),
    (_unknown_chunk, "is no chunk of this campaign"),
])
def test_a_damaged_part_is_refused_and_deleting_it_repairs_the_store(
        tmp_path: Path, whole: pd.DataFrame, damage: object, message: str) -> None:
    out = tmp_path / "mc"
    parts = _partial(out)
    part = damage(parts, tmp_path / "other")  # type: ignore[operator]
    before = _snapshot(out)
    with pytest.raises(DamagedStoreError, match=message) as raised:
        run_campaign(SPEC, out, workers=1, progress=False)
    text = str(raised.value)
    assert "\n" not in text and str(part) in text and f"delete {part}" in text
    assert _snapshot(out) == before  # refused before anything was written
    part.unlink()  # the recovery the message names
    assert run_campaign(SPEC, out, workers=1, progress=False).complete
    pd.testing.assert_frame_equal(_store(out), whole)


@pytest.mark.parametrize(("content", "message"), [
    ("[1, 2]\n", r"is damaged: it holds \[1, 2\], not a campaign's settings"),
    ("null\n", "is damaged: it holds null, not a campaign's settings"),
    ('{"runs": 6,', "is unreadable"),
    (None, r"is missing but .*parts holds 2 finished chunk\(s\)"),
])
def test_a_damaged_campaign_json_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                            content: str | None, message: str) -> None:
    out = tmp_path / "mc"
    _partial(out)
    settings = out / "campaign.json"
    if content is None:
        settings.unlink()
    else:
        settings.write_text(content)
    before = _snapshot(out)
    with pytest.raises(DamagedStoreError, match=message) as raised:
        run_campaign(SPEC, out, workers=1, progress=False)
    assert str(settings) in str(raised.value) and "choose another --out" in str(raised.value)
    assert _snapshot(out) == before
    code = main(["montecarlo", "--runs", "6", "--chunk-size", "2", "--seed", "5", "--out",
                 str(out), "--workers", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("rlmpc: error: ")


# --- no orphans, no stray files -------------------------------------------------------------


def _descendants(pid: int) -> list[int]:
    """The live descendants of ``pid`` (from /proc: parent links)."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            parents[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    found, frontier = [], [pid]
    while frontier:
        parent = frontier.pop()
        children = [p for p, pp in parents.items() if pp == parent]
        found += children
        frontier += children
    return found


def _group(pgid: int) -> list[int]:
    """The live (not zombie) processes of process group ``pgid``."""
    members = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[3]) == pgid and fields[0] != "Z":
                members.append(int(entry.name))
    return members


def _kill_group(parent: subprocess.Popen) -> None:  # type: ignore[type-arg]
    """Kill what is left of a test's process group and reap its leader."""
    try:
        os.killpg(parent.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    parent.wait(timeout=30)


def _wait_until(condition: object, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():  # type: ignore[operator]
            return True
        time.sleep(0.005)
    return False


@pytest.fixture
def scenario_file(tmp_path: Path) -> Path:
    path = tmp_path / "s.toml"
    path.write_text("[run]\nsteps = 20\n")
    return path


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_kill_9_of_the_campaign_leaves_no_live_worker_and_a_rerun_resumes(
        tmp_path: Path, scenario_file: Path, caplog: pytest.LogCaptureFixture) -> None:
    out = tmp_path / "mc"
    argv = ["montecarlo", str(scenario_file), "--runs", "40", "--chunk-size", "1", "--out",
            str(out), "--controllers", "robust_lmpc"]
    parent = subprocess.Popen([sys.executable, "-m", "rlmpc", *argv, "--workers", "2"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=_env(),
                              start_new_session=True)  # its own process group, to clean up
    try:
        started = _wait_until(lambda: len(_descendants(parent.pid)) >= 3  # 2 workers, tracker
                              and any((out / "parts").glob("chunk_*.parquet")), 120)
        os.kill(parent.pid, signal.SIGSTOP)  # hold it mid-campaign, its workers alive
        assert started and parent.poll() is None
        workers = _descendants(parent.pid)
        assert len(workers) >= 3 and not (out / "runs.parquet").exists()
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(timeout=30)
        assert _wait_until(lambda: not _group(parent.pid), 20), _group(parent.pid)
    finally:
        _kill_group(parent)
    assert (out / LOCK_NAME).exists()  # the dead campaign's lock, taken over below
    with caplog.at_level("WARNING", logger="rlmpc.studies.campaign"):
        assert main([*argv, "--workers", "1"]) == 0
    assert any("taking it over" in r.getMessage() for r in caplog.records)
    assert not list(out.rglob("*.tmp")) and not (out / LOCK_NAME).exists()
    fresh = tmp_path / "fresh"
    assert main([*argv[:-4], "--out", str(fresh), "--controllers", "robust_lmpc",
                 "--workers", "1"]) == 0
    pd.testing.assert_frame_equal(_store(out), _store(fresh))


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
@pytest.mark.parametrize("when", ["starting", "running"])
def test_ctrl_c_ends_the_campaign_and_its_workers_with_one_line(
        tmp_path: Path, scenario_file: Path, when: str) -> None:
    out = tmp_path / "mc"
    argv = ["montecarlo", str(scenario_file), "--runs", "40", "--chunk-size", "1", "--out",
            str(out), "--controllers", "robust_lmpc", "--workers", "2"]
    parent = subprocess.Popen([sys.executable, "-m", "rlmpc", *argv], stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True, env=_env(),
                              start_new_session=True)
    try:
        if when == "starting":  # the workers are spawned, importing rlmpc
            ready = lambda: len(_descendants(parent.pid)) >= 3  # noqa: E731
        else:
            ready = lambda: any((out / "parts").glob("chunk_*.parquet"))  # noqa: E731
        assert _wait_until(ready, 120)
        os.killpg(parent.pid, signal.SIGINT)  # as the terminal sends Ctrl-C to the group
        err = parent.communicate(timeout=60)[1]
        assert _wait_until(lambda: not _group(parent.pid), 20), _group(parent.pid)
    finally:
        _kill_group(parent)
    lines = [line for line in err.replace("\r", "\n").splitlines()
             if line.strip() and "%|" not in line]  # not the progress bar
    assert parent.returncode == 130 and len(lines) == 1, "\n".join(lines)
    assert "rerun the same command to resume" in lines[0]
    assert main([*argv[:-2], "--workers", "1"]) == 0
    assert not list(out.rglob("*.tmp")) and not (out / LOCK_NAME).exists()


def test_stray_temporaries_of_the_store_are_removed_on_rerun(tmp_path: Path) -> None:
    out = tmp_path / "mc"
    spec = replace(SPEC, trace=(3,))
    run_campaign(spec, out, workers=1, progress=False, max_chunks=1)
    (out / "traces").mkdir()
    strays = [out / ".envelope.png.4242.tmp", out / "parts" / ".chunk_00001.parquet.4242.tmp",
              out / "traces" / ".run_00003.parquet.4242.tmp", out / ".summary.json.1.tmp"]
    for stray in strays:
        stray.write_bytes(b"half")
    mine = [out / "notes.tmp", out / "parts" / "keep.tmp"]  # not the store's naming
    for path in mine:
        path.write_text("the user's")
    assert run_campaign(spec, out, workers=1, progress=False).complete
    assert not any(p.exists() for p in strays)
    assert all(p.read_text() == "the user's" for p in mine)


def test_a_dead_scheduler_leaves_the_folder_as_it_was(tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    new = tmp_path / "new"
    with pytest.raises(CampaignError, match="cannot reach the Dask scheduler"):
        run_campaign(SPEC, new, scheduler="tcp://127.0.0.1:1", progress=False)
    assert not new.exists()
    partial = tmp_path / "partial"
    _partial(partial)
    before = _snapshot(partial)
    with pytest.raises(CampaignError, match="cannot reach the Dask scheduler"):
        run_campaign(SPEC, partial, scheduler="tcp://127.0.0.1:1", progress=False)
    assert _snapshot(partial) == before


def test_a_refused_start_removes_what_it_created(tmp_path: Path) -> None:
    out = tmp_path / "a" / "b"
    (tmp_path / "a").mkdir()
    with pytest.raises(KeyboardInterrupt), _interrupt_in("_finished"):
        run_campaign(SPEC, out, workers=1, progress=False)
    assert list((tmp_path / "a").iterdir()) == []


class _interrupt_in:
    """Make ``rlmpc.studies.campaign.NAME`` raise KeyboardInterrupt while the context is open."""

    def __init__(self, name: str) -> None:
        self.name = name

    def __enter__(self) -> None:
        import rlmpc.studies.campaign as campaign

        self.saved = getattr(campaign, self.name)

        def interrupted(*args: object, **kwargs: object) -> None:
            raise KeyboardInterrupt

        setattr(campaign, self.name, interrupted)

    def __exit__(self, *exc: object) -> None:
        import rlmpc.studies.campaign as campaign

        setattr(campaign, self.name, self.saved)


# --- durable files ------------------------------------------------------------------------


@pytest.fixture
def writes(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[tuple[str, Path]]]:
    """The store's fsyncs and renames, in order."""
    events: list[tuple[str, Path]] = []
    fsync_file, fsync_dir, rename = store_module.fsync_file, store_module.fsync_dir, os.replace

    def on_fsync_file(path: Path) -> None:
        fsync_file(path)
        events.append(("fsync", Path(path)))

    def on_fsync_dir(path: Path) -> None:
        fsync_dir(path)
        events.append(("fsync-dir", Path(path)))

    def on_replace(source: object, target: object) -> None:
        rename(source, target)  # type: ignore[arg-type]
        events.append(("rename", Path(str(source))))
        events.append(("renamed", Path(str(target))))

    monkeypatch.setattr(store_module, "fsync_file", on_fsync_file)
    monkeypatch.setattr(store_module, "fsync_dir", on_fsync_dir)
    monkeypatch.setattr(os, "replace", on_replace)
    yield events


def test_every_file_is_fsynced_before_its_rename_and_its_folder_after(
        tmp_path: Path, writes: list[tuple[str, Path]]) -> None:
    out = tmp_path / "mc"
    assert run_campaign(replace(SPEC, trace=(1,)), out, workers=1, progress=False).complete
    renamed = set()
    for i, (kind, path) in enumerate(writes):
        if kind == "rename":
            target = writes[i + 1][1]
            assert ("fsync", path) in writes[:i], f"{target} renamed before its fsync"
            assert writes[i + 2] == ("fsync-dir", target.parent), f"{target}: folder not synced"
            renamed.add(target)
    files = {p for p in out.rglob("*") if p.is_file()}
    assert files and files == renamed  # every file of the store came through a rename


def test_a_ctrl_c_while_workers_are_spawned_is_raised_after_the_spawns() -> None:
    """The kernel may hand a Ctrl-C to any thread that does not block it; Python then runs
    its handler in the main thread, where it must not interrupt a spawn (a worker would be
    left half-started, outside the pool). Inside the spawn window it is held, and raised
    when the window closes."""
    from rlmpc.studies.executors import _children_ignore_sigint

    ready, stop = threading.Event(), threading.Event()
    other = threading.Thread(target=lambda: (ready.set(), stop.wait(10)), daemon=True)
    other.start()  # started before the window: SIGINT is not blocked in it
    ready.wait()
    reached = False
    try:
        with pytest.raises(KeyboardInterrupt):
            with _children_ignore_sigint():
                signal.pthread_kill(other.ident, signal.SIGINT)
                deadline = time.monotonic() + 0.5
                while time.monotonic() < deadline:  # bytecodes: Python runs its handler
                    pass
                reached = True
    finally:
        stop.set()
    assert reached
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
