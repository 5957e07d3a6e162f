"""Compiling and running the timing programs on the host and on the emulated Cortex-M4F.

Host programs are built with the host's ``cc`` / ``c++`` at ``-O3`` (the exported
controller's own Makefile uses ``-O3`` too) and timed with ``clock_gettime``. Board programs
are built with :func:`rlmpc.export.board.build_for_board` (``-O2``, the harness's start-up
code, linker script and semihosting I/O) and run under QEMU with ``-icount``, whose ticks
count executed instructions (:meth:`~rlmpc.export.board.BoardRun.instructions`): not
Cortex-M4 cycles, QEMU has no cycle model. C++ sources (TinyMPC's) are compiled to objects
with ``arm-none-eabi-g++`` and linked through the same harness with the target's
``libstdc++.a``.

Every function returns an :class:`Outcome`: the figures, or the reason there are none (the
tool's error output), never an exception for a build that fails.
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .programs import LoopReport, parse_report

__all__ = ["HOST_FLAGS", "Outcome", "board_tools_missing", "run_board_program",
           "run_host_program"]

HOST_FLAGS = ("-O3",)
_TAIL = 600  # characters of a failing tool's output kept in the reason
Parser = Callable[[str, bool], "LoopReport | None"]  # (stdout, hexadecimal) -> report


@dataclass(frozen=True)
class Outcome:
    """The report of one program (None with ``missing`` when it could not be had)."""

    report: LoopReport | None
    missing: str | None = None
    figures: dict[str, Any] = field(default_factory=dict)  # sizes, instruction counts


def _tail(text: str) -> str:
    return text.strip()[-_TAIL:]


def _flags(defines: Mapping[str, object]) -> list[str]:
    return [f"-D{k}" if v is None else f"-D{k}={v}" for k, v in defines.items()]


def run_host_program(c_sources: Sequence[Path], cpp_sources: Sequence[Path],
                     include_dirs: Sequence[Path], defines: Mapping[str, object], out: Path,
                     timeout: float = 600.0) -> Outcome:
    """Build with the host compilers and run; the report of the program's line."""
    compiler = "c++" if cpp_sources else "cc"
    if shutil.which(compiler) is None or (c_sources and shutil.which("cc") is None):
        return Outcome(None, f"needs a host C{'++' if cpp_sources else ''} compiler "
                             f"({compiler})")
    out.mkdir(parents=True, exist_ok=True)
    includes = [f"-I{d}" for d in include_dirs]
    objects = []
    for source in c_sources:
        obj = out / f"{source.stem}.o"
        built = subprocess.run(["cc", *HOST_FLAGS, "-std=c99", *includes, *_flags(defines),
                                "-c", str(source), "-o", str(obj)],
                               capture_output=True, text=True, timeout=timeout, check=False)
        if built.returncode != 0:
            return Outcome(None, f"cc failed on {source.name}: {_tail(built.stderr)}")
        objects.append(str(obj))
    program = out / "program"
    command = [compiler, *HOST_FLAGS, *includes, *_flags(defines), *map(str, cpp_sources),
               *objects, "-lm", "-o", str(program)]
    built = subprocess.run(command, capture_output=True, text=True, timeout=timeout, check=False)
    if built.returncode != 0:
        return Outcome(None, f"{compiler} failed: {_tail(built.stderr)}")
    run = subprocess.run([str(program)], capture_output=True, text=True, timeout=timeout,
                         check=False)
    report = parse_report(run.stdout, hexadecimal=False)
    if run.returncode != 0 or report is None:
        return Outcome(None, f"the program failed (exit {run.returncode}): "
                             f"{_tail(run.stdout + run.stderr)}")
    return Outcome(report)


def board_tools_missing(cpp: bool) -> str | None:
    """Why board programs cannot be built here (None: they can)."""
    from ...export.board import missing_tools

    missing = missing_tools()
    if cpp and shutil.which("arm-none-eabi-g++") is None:
        missing.append("arm-none-eabi-g++")
    if missing:
        return (f"needs {', '.join(missing)} (apt-get install gcc-arm-none-eabi "
                "libnewlib-arm-none-eabi libstdc++-arm-none-eabi-newlib qemu-system-arm)")
    return None


def _target_library(name: str) -> Path | None:
    from ...export.board import TARGET_CFLAGS

    found = subprocess.run(["arm-none-eabi-g++", *TARGET_CFLAGS, f"-print-file-name={name}"],
                           capture_output=True, text=True, timeout=60, check=False).stdout.strip()
    path = Path(found)
    return path if path.is_absolute() and path.is_file() else None


def run_board_program(c_sources: Sequence[Path], cpp_sources: Sequence[Path],
                      include_dirs: Sequence[Path], defines: Mapping[str, object], out: Path,
                      steps: int, cpp_flags: Sequence[str] = (),
                      timeout: float = 600.0, parse: Parser = parse_report) -> Outcome:
    """Build for the board, run under QEMU with ``-icount``; the report with
    ``instructions_per_step_median`` / ``_mean``, ``flash`` and ``ram`` of the whole
    program (``arm-none-eabi-size``: text + data, data + bss)."""
    from ...errors import BoardTimeoutError, ToolchainError
    from ...export.board import (
        BOARD_DIR,
        TARGET_CFLAGS,
        build_for_board,
        run_on_board,
        section_sizes,
    )

    reason = board_tools_missing(bool(cpp_sources))
    if reason is not None:
        return Outcome(None, reason)
    out.mkdir(parents=True, exist_ok=True)
    defines = {**defines, "RLMPC_BOARD": None}
    inputs: list[Path] = list(c_sources)
    if cpp_sources:
        library = _target_library("libstdc++.a")
        if library is None:
            return Outcome(None, "arm-none-eabi-g++ has no libstdc++.a for the Cortex-M4F "
                                 "(apt-get install libstdc++-arm-none-eabi-newlib)")
        for source in cpp_sources:
            obj = out / f"{source.stem}.o"
            built = subprocess.run(
                ["arm-none-eabi-g++", *TARGET_CFLAGS, "-O2", "-ffunction-sections",
                 "-fdata-sections", *cpp_flags, *(f"-I{d}" for d in [*include_dirs, BOARD_DIR]),
                 *_flags(defines), "-c", str(source), "-o", str(obj)],
                capture_output=True, text=True, timeout=timeout, check=False)
            if built.returncode != 0:
                return Outcome(None, f"arm-none-eabi-g++ failed on {source.name}: "
                                     f"{_tail(built.stderr)}")
            inputs.append(obj)
        inputs.append(library)  # after the objects: the static link resolves in order
    try:
        elf = build_for_board(inputs, include_dirs, out, defines, name="program")
        run = run_on_board(elf, timeout=timeout)
        sizes = section_sizes(elf)
    except (ToolchainError, BoardTimeoutError) as e:
        return Outcome(None, _tail(str(e)))
    report = parse(run.stdout, True)
    if not run.ok or report is None:
        return Outcome(None, f"the board program failed (exit {run.returncode}): "
                             f"{_tail(run.stdout + run.emulator_output)}")
    return Outcome(report, figures={
        "instructions_per_step_median": run.instructions(report.median_ticks),
        "instructions_per_step_mean": run.instructions(report.ticks) / steps,
        "flash_bytes": sizes["flash"], "ram_bytes": sizes["ram"],
        "text_bytes": sizes["text"], "data_bytes": sizes["data"], "bss_bytes": sizes["bss"]})
