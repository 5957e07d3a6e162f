"""Build C programs for an emulated Cortex-M4F board and run them there.

The board is QEMU's ``mps2-an386``: a Cortex-M4 with the single-precision FPU (fpv4-sp-d16),
code at 0x00000000 (4 MB) and RAM at 0x20000000 (4 MB). The harness brings its own start-up
code, linker script and I/O (``board/`` next to this module, shipped with the package), so it
needs only the cross compiler with newlib and QEMU:

* Debian/Ubuntu: ``apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm``

A program for the board includes ``board_io.h`` and defines ``int main(void)``; its return
value (or the argument of ``board_exit``) becomes the exit status of :func:`run_on_board`.
Its output goes through ARM semihosting to :attr:`BoardRun.stdout`. Floating-point results
are best written with ``board_write_hex_double`` / ``board_write_hex_float``, which print the
IEEE-754 bit pattern, and read back with :func:`hex_to_double` / :func:`hex_to_float`: the
host then sees exactly the value computed on the board.

Counting instructions: QEMU does not model the DWT cycle counter on this board (CYCCNT reads
0). ``board_cycles()`` therefore reads SysTick on the core clock (25 MHz), extended to 64 bits.
Under QEMU's ``-icount shift=N`` (``run_on_board(..., icount_shift=N)``, on by default) every
instruction advances the virtual clock by 2**N ns, so the tick count converts to an exact,
deterministic instruction count (:meth:`BoardRun.instructions`). This is a count of executed
instructions, not of Cortex-M4 cycles: QEMU does not model pipeline, wait states or the extra
cycles of loads, divisions or floating-point operations. Double precision is done in software
on this FPU, so its library calls are counted instruction by instruction.

Example::

    from rlmpc.export.board import build_for_board, run_on_board, section_sizes
    elf = build_for_board([Path("controller.c"), Path("main.c")], out_dir=Path("build"))
    run = run_on_board(elf)
    assert run.ok, run.stdout
    print(section_sizes(elf))
"""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
import tempfile
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..errors import BoardTimeoutError, ToolchainError

__all__ = [
    "BOARD_DIR",
    "BOARD_MACHINE",
    "CORE_CLOCK_HZ",
    "DEFAULT_ICOUNT_SHIFT",
    "TARGET_CFLAGS",
    "BoardRun",
    "Toolchain",
    "build_for_board",
    "double_to_hex",
    "find_toolchain",
    "float_to_hex",
    "harness_sources",
    "hex_to_double",
    "hex_to_float",
    "missing_tools",
    "require_toolchain",
    "run_on_board",
    "section_sizes",
]

#: Folder of the harness's own files: ``board_io.h``, ``board_io.c``, ``startup.c``, ``board.ld``.
BOARD_DIR: Path = Path(__file__).resolve().parent / "board"

#: QEMU machine emulated: an Arm MPS2 board with a Cortex-M4F (AN386).
BOARD_MACHINE = "mps2-an386"

#: Clock of SysTick's processor-clock source on ``mps2-an386`` (its SYSCLK), in Hz.
CORE_CLOCK_HZ = 25_000_000

#: ``-icount`` shift used by :func:`run_on_board` unless told otherwise: 64 ns of virtual time
#: per instruction, i.e. 1.6 SysTick ticks per instruction, so ``board_cycles()`` differences
#: resolve single instructions. The 24-bit SysTick then wraps every 10.5 million instructions;
#: each wrap costs its interrupt handler's few instructions, which are counted too.
DEFAULT_ICOUNT_SHIFT = 6

#: Code generation flags for the Cortex-M4F with its single-precision FPU, hard-float ABI.
#: ``-ffp-contract=off`` keeps GCC from fusing ``a * b + c`` into one FMA, so float results
#: round after every operation like NumPy's float32 (pass ``-ffp-contract=fast`` in
#: ``extra_cflags`` to allow fusing).
TARGET_CFLAGS: tuple[str, ...] = (
    "-mthumb",
    "-mcpu=cortex-m4",
    "-mfloat-abi=hard",
    "-mfpu=fpv4-sp-d16",
    "-ffp-contract=off",
)

_GCC = "arm-none-eabi-gcc"
_SIZE = "arm-none-eabi-size"
_QEMU = "qemu-system-arm"
_NEWLIB = "libnewlib-arm-none-eabi"
_STDERR_TAIL = 40  # lines of a failing tool's error output kept in the message


@dataclass(frozen=True)
class Toolchain:
    """Paths of the tools the board harness runs."""

    gcc: Path
    """``arm-none-eabi-gcc``, with newlib for the hard-float Cortex-M4 multilib."""
    size: Path
    """``arm-none-eabi-size``."""
    qemu: Path
    """``qemu-system-arm``."""


@dataclass(frozen=True)
class BoardRun:
    """Outcome of one program run on the emulated board (see :func:`run_on_board`)."""

    stdout: str
    """Everything the program wrote through semihosting."""
    returncode: int
    """Exit status: the program's ``main`` return value or ``board_exit`` code (0 to 255);
    ``BOARD_EXIT_FAULT`` (125) after a fault or an unexpected interrupt."""
    wall_time: float
    """Host time the emulator ran, in seconds."""
    icount_shift: int | None
    """The ``-icount shift`` the emulator ran with; None when it ran on host time."""
    emulator_output: str = ""
    """The emulator's own standard output and error (its messages, the board's UART)."""

    @property
    def ok(self) -> bool:
        """Whether the program exited with status 0."""
        return self.returncode == 0

    def instructions(self, ticks: int) -> float:
        """Instructions executed during ``ticks`` ticks of ``board_cycles()``.

        Exact up to the tick resolution (1 / ticks per instruction) when the run used
        ``icount_shift``; raises :class:`ValueError` for a run on host time, whose ticks follow
        the host's clock and do not count anything reproducible.
        """
        if self.icount_shift is None:
            raise ValueError(
                "this run had no -icount: its board_cycles() ticks follow host time; "
                "run with run_on_board(elf, icount_shift=6) to count instructions"
            )
        ns_per_instruction = 2**self.icount_shift
        return ticks * 1e9 / CORE_CLOCK_HZ / ns_per_instruction


def _tool_paths(path: str | None) -> dict[str, str | None]:
    return {name: shutil.which(name, path=path) for name in (_GCC, _SIZE, _QEMU)}


def _has_newlib(gcc: str) -> bool:
    """Whether ``gcc`` finds newlib's C library for the harness's multilib."""
    try:
        out = subprocess.run(
            [gcc, *TARGET_CFLAGS, "--specs=nosys.specs", "-print-file-name=libc.a"],
            capture_output=True, text=True, timeout=30, check=False,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return False
    return os.path.isabs(out) and os.path.isfile(out)


def missing_tools(path: str | None = None) -> list[str]:
    """Names of the board harness's tools not found on ``path`` (default: ``$PATH``).

    The names are those of the missing programs, and ``libnewlib-arm-none-eabi`` when the
    compiler is there without its C library. An empty list means :func:`find_toolchain`
    succeeds.
    """
    found = _tool_paths(path)
    missing = [name for name, where in found.items() if where is None]
    gcc = found[_GCC]
    if gcc is not None and not _has_newlib(gcc):
        missing.append(_NEWLIB)
    return missing


def find_toolchain(path: str | None = None) -> Toolchain | None:
    """The board harness's tools found on ``path`` (default: ``$PATH``), or None.

    None when any of them is missing; :func:`missing_tools` names which, and
    :func:`require_toolchain` raises with that reason.
    """
    if missing_tools(path):
        return None
    gcc, size, qemu = (shutil.which(name, path=path) for name in (_GCC, _SIZE, _QEMU))
    if gcc is None or size is None or qemu is None:  # removed since missing_tools looked
        return None
    return Toolchain(gcc=Path(gcc), size=Path(size), qemu=Path(qemu))


def require_toolchain(path: str | None = None) -> Toolchain:
    """Like :func:`find_toolchain`, but raises :class:`~rlmpc.errors.ToolchainError` naming
    the missing tools and how to install them."""
    missing = missing_tools(path)
    if missing:
        raise ToolchainError(
            f"board harness: missing {', '.join(missing)}; install with "
            f"'apt-get install gcc-arm-none-eabi {_NEWLIB} qemu-system-arm' (Debian/Ubuntu)"
        )
    toolchain = find_toolchain(path)
    assert toolchain is not None
    return toolchain


def harness_sources() -> list[Path]:
    """The harness's own C files compiled into every board program (start-up and I/O)."""
    return [BOARD_DIR / "startup.c", BOARD_DIR / "board_io.c"]


def _tail(text: str, lines: int = _STDERR_TAIL) -> str:
    kept = text.strip().splitlines()[-lines:]
    return "\n".join(kept)


def _define_flags(defines: Mapping[str, object] | Iterable[str] | None) -> list[str]:
    if defines is None:
        return []
    if isinstance(defines, Mapping):
        flags = []
        for name, value in defines.items():
            flags.append(f"-D{name}" if value is None else f"-D{name}={value}")
        return flags
    return [f"-D{d}" for d in defines]


def build_for_board(
    sources: Sequence[Path | str],
    include_dirs: Sequence[Path | str] = (),
    out_dir: Path | str | None = None,
    defines: Mapping[str, object] | Iterable[str] | None = None,
    extra_cflags: Sequence[str] = (),
    *,
    name: str = "prog",
    optimisation: str = "-O2",
    toolchain: Toolchain | None = None,
) -> Path:
    """Compile and link ``sources`` with the harness into an ELF for the board; its path.

    Args:
        sources: the program's C files; one of them defines ``int main(void)``.
        include_dirs: folders for ``#include``; the harness's folder (``board_io.h``) is
            always added.
        out_dir: folder of the ELF (``<name>.elf``) and its link map (``<name>.map``); a new
            temporary folder when None (left for the caller to remove).
        defines: preprocessor macros, a mapping ``{"NAME": value}`` (value None for a bare
            ``-DNAME``) or strings ``"NAME=value"``.
        extra_cflags: more compiler flags, after the harness's (so they can override them).
        name: stem of the output files.
        optimisation: the optimisation flag.
        toolchain: the tools to use; found on ``$PATH`` when None.

    The flags are :data:`TARGET_CFLAGS`, ``optimisation``, ``-ffunction-sections
    -fdata-sections``, then ``extra_cflags``; the link uses the harness's linker script
    (``board.ld``: 32 KB stack, 32 KB heap), newlib with ``nosys.specs`` (no C start files:
    the harness's ``startup.c`` starts the program), ``--gc-sections`` and ``-lm``.

    Raises:
        ToolchainError: a tool is missing, a source is missing, or the compiler or linker
            failed (the message ends with the tail of its error output).
    """
    tools = toolchain if toolchain is not None else require_toolchain()
    srcs = [Path(s) for s in sources]
    if not srcs:
        raise ToolchainError("build_for_board: no source files given; pass the program's C files")
    for src in srcs:
        if not src.is_file():
            raise ToolchainError(f"build_for_board: source file {src} does not exist")
    out = Path(out_dir) if out_dir is not None else Path(tempfile.mkdtemp(prefix="rlmpc-board-"))
    out.mkdir(parents=True, exist_ok=True)
    elf = out / f"{name}.elf"
    elf.unlink(missing_ok=True)  # never report a stale ELF from an earlier build
    cmd = [
        str(tools.gcc),
        *TARGET_CFLAGS,
        optimisation,
        "-ffunction-sections",
        "-fdata-sections",
        *(f"-I{d}" for d in [*include_dirs, BOARD_DIR]),
        *_define_flags(defines),
        *extra_cflags,
        *(str(s) for s in srcs),
        *(str(s) for s in harness_sources()),
        "--specs=nosys.specs",
        "-nostartfiles",
        "-T", str(BOARD_DIR / "board.ld"),
        "-Wl,--gc-sections",
        f"-Wl,-Map={out / f'{name}.map'}",
        "-o", str(elf),
        "-lm",
    ]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False)
    except subprocess.TimeoutExpired as e:
        raise ToolchainError(f"{_GCC} did not finish within 300 s building {elf}") from e
    except OSError as e:
        raise ToolchainError(f"could not start {tools.gcc}: {e}") from e
    if proc.returncode != 0 or not elf.is_file():
        raise ToolchainError(
            f"{_GCC} failed (exit {proc.returncode}) building {elf} from "
            f"{', '.join(str(s) for s in srcs)}:\n{_tail(proc.stderr + proc.stdout)}"
        )
    return elf


def run_on_board(
    elf: Path | str,
    timeout: float = 60.0,
    *,
    icount_shift: int | None = DEFAULT_ICOUNT_SHIFT,
    toolchain: Toolchain | None = None,
) -> BoardRun:
    """Run ``elf`` on the emulated board until it exits; its output and exit status.

    The emulator runs with semihosting on (target ``native``), its console written to a
    file that becomes :attr:`BoardRun.stdout`. A non-zero exit status is reported in
    :attr:`BoardRun.returncode` (check :attr:`BoardRun.ok`), not raised.

    Args:
        elf: a program built by :func:`build_for_board`.
        timeout: wall-clock limit in seconds; the emulator is killed when it is reached.
        icount_shift: run with ``-icount shift=N`` (deterministic virtual time, 2**N ns per
            instruction) so that ``board_cycles()`` counts instructions; None runs on host
            time.
        toolchain: the tools to use; found on ``$PATH`` when None.

    Raises:
        BoardTimeoutError: the program did not exit within ``timeout`` seconds.
        ToolchainError: the emulator is missing, could not start, or ``elf`` does not exist.
    """
    tools = toolchain if toolchain is not None else require_toolchain()
    elf = Path(elf)
    if not elf.is_file():
        raise ToolchainError(f"run_on_board: {elf} does not exist; build it with build_for_board")
    if icount_shift is not None and not 0 <= icount_shift <= 10:
        raise ValueError(f"icount_shift must be in 0..10 or None, got {icount_shift}")
    with tempfile.TemporaryDirectory(prefix="rlmpc-board-") as tmp:
        console = Path(tmp) / "semihosting.txt"
        cmd = [
            str(tools.qemu),
            "-M", BOARD_MACHINE,
            "-nographic",
            "-chardev", f"file,id=semihost,path={str(console).replace(',', ',,')}",
            "-semihosting-config", "enable=on,target=native,chardev=semihost",
            *(["-icount", f"shift={icount_shift}"] if icount_shift is not None else []),
            "-kernel", str(elf),
        ]
        start = time.perf_counter()
        try:
            proc = subprocess.Popen(
                cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT, start_new_session=True,
            )
        except OSError as e:
            raise ToolchainError(f"could not start {tools.qemu}: {e}") from e
        try:
            emulator_out, _ = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            text = console.read_text(errors="replace") if console.exists() else ""
            raise BoardTimeoutError(
                f"{elf.name} did not exit within {timeout:g} s on {BOARD_MACHINE}; the emulator "
                f"was killed. Last output:\n{_tail(text, 20)}"
            ) from None
        wall = time.perf_counter() - start
        text = console.read_text(errors="replace") if console.exists() else ""
    return BoardRun(
        stdout=text,
        returncode=proc.returncode,
        wall_time=wall,
        icount_shift=icount_shift,
        emulator_output=emulator_out.decode(errors="replace"),
    )


def section_sizes(elf: Path | str, toolchain: Toolchain | None = None) -> dict[str, int]:
    """Sizes in bytes of ``elf``'s sections, from ``arm-none-eabi-size``.

    Keys: ``text``, ``data``, ``bss`` (Berkeley format), ``flash`` = text + data (the
    initial values of .data are stored in flash) and ``ram`` = data + bss. The harness's
    fixed 32 KB heap and 32 KB stack are not in ``ram``.

    Raises:
        ToolchainError: the tool is missing or failed, or its output is not understood.
    """
    tools = toolchain if toolchain is not None else require_toolchain()
    try:
        proc = subprocess.run(
            [str(tools.size), "--format=berkeley", str(elf)],
            capture_output=True, text=True, timeout=60, check=False,
        )
    except (OSError, subprocess.SubprocessError) as e:
        raise ToolchainError(f"could not run {tools.size} on {elf}: {e}") from e
    if proc.returncode != 0:
        raise ToolchainError(f"{_SIZE} failed on {elf}:\n{_tail(proc.stderr)}")
    lines = proc.stdout.strip().splitlines()
    try:
        text, data, bss = (int(v) for v in lines[1].split()[:3])
    except (IndexError, ValueError) as e:
        raise ToolchainError(
            f"{_SIZE} printed an unexpected table for {elf}:\n{proc.stdout}"
        ) from e
    return {"text": text, "data": data, "bss": bss, "flash": text + data, "ram": data + bss}


def hex_to_double(digits: str) -> float:
    """The double whose IEEE-754 bit pattern is the 16 hex digits ``digits``
    (as ``board_write_hex_double`` prints it)."""
    digits = digits.strip()
    if len(digits) != 16:
        raise ValueError(f"a double's bit pattern has 16 hex digits, got {digits!r}")
    return struct.unpack(">d", bytes.fromhex(digits))[0]


def hex_to_float(digits: str) -> float:
    """The float32 value, as a Python float, whose bit pattern is the 8 hex digits
    ``digits`` (as ``board_write_hex_float`` prints it)."""
    digits = digits.strip()
    if len(digits) != 8:
        raise ValueError(f"a float's bit pattern has 8 hex digits, got {digits!r}")
    return struct.unpack(">f", bytes.fromhex(digits))[0]


def double_to_hex(x: float) -> str:
    """The 16 lower-case hex digits of the bit pattern of the double ``x``."""
    return struct.pack(">d", x).hex()


def float_to_hex(x: float) -> str:
    """The 8 lower-case hex digits of the bit pattern of ``x`` rounded to float32."""
    return struct.pack(">f", x).hex()
