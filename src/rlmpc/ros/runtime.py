"""A node as a process: initialise rclpy, spin until SIGINT, write the node's record.

Everything a node is started with is checked before it runs: the record file's folder (it
must exist and be writable, so a record is never lost at shutdown), the ``--ros-args`` (rcl's
parse errors, which rcl also prints on stderr, become one :class:`~rlmpc.errors.ParameterError`)
and the ROS parameters (:func:`declare_parameters`: a value of the wrong type, e.g.
``speedup:=fast``, is one ParameterError naming it). A node that fails to start leaves rclpy
shut down.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from .._checks import show
from ..errors import ParameterError
from ..files import check_target
from ..studies.store import replace_into
from .messages import ros

__all__ = ["check_record_path", "declare_parameters", "spin_until_shutdown", "write_json"]

_KINDS = {bool: "true or false", float: "a number", str: "a text"}


def write_json(path: Path, data: object) -> None:
    """Write ``data`` as JSON through a temporary file and a rename (never half-written)."""
    replace_into(Path(path), lambda temporary: temporary.write_text(json.dumps(data)))


def check_record_path(path: Path) -> Path:
    """``path`` if a record can be written there at shutdown: not a folder, in a folder that
    exists and is writable, and a regular file if it exists (a FIFO, a socket or a device node
    is never replaced: :func:`rlmpc.files.check_target`). Checked before the node starts, so
    no run's record is lost.

    Raises:
        ParameterError: otherwise, naming the path and the fix (an
            :class:`~rlmpc.errors.OutputPathError` for a file that is not a regular one).
    """
    path = Path(path)
    folder = path.parent
    if path.is_dir():
        raise ParameterError(f"--record {show(str(path))} is a folder; give a file in it, "
                             f"e.g. {show(str(path / 'record.json'))}")
    if not folder.is_dir():
        raise ParameterError(f"--record {show(str(path))}: the folder {show(str(folder))} does "
                             "not exist; create it first or record elsewhere")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ParameterError(f"--record {show(str(path))}: the folder {show(str(folder))} is "
                             "not writable; record elsewhere")
    check_target(path, "--record")
    return path


def declare_parameters(node: Any, defaults: dict[str, object]) -> dict[str, Any]:
    """Declare ``node``'s ROS parameters and return their values, each of its default's type:
    a number (an integer such as ``speedup:=2`` is one), a text or a boolean.

    Raises:
        ParameterError: a value of another type (e.g. ``speedup:=fast``), naming it.
    """
    from rcl_interfaces.msg import ParameterDescriptor

    values = {}
    for name, default in defaults.items():
        # declared with dynamic typing, so a wrong type is this module's refusal, not rclpy's
        value = node.declare_parameter(name, default,
                                       ParameterDescriptor(dynamic_typing=True)).value
        kind = type(default)
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
            example = str(default).lower() if kind is bool else default
            raise ParameterError(f"ROS parameter {name} must be {_KINDS[kind]}, got "
                                 f"{show(value)}; e.g. --ros-args -p {name}:={example}")
        values[name] = value
    return values


@contextmanager
def _stderr_held() -> Iterator[list[str]]:
    """Hold what is written to file descriptor 2 (rcl prints its parse errors there) and
    hand it back as one text in the list yielded; the caller decides whether to show it."""
    held: list[str] = []
    with tempfile.TemporaryFile() as sink:
        saved = os.dup(2)
        try:
            os.dup2(sink.fileno(), 2)
            yield held
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            held.append(sink.read().decode(errors="replace"))


def _ros_arguments_error(error: BaseException, ros_arguments: Sequence[str]) -> ParameterError:
    text = " ".join(str(error).split())
    # rcl's messages end each part with its source file and line: not the user's concern
    text = re.sub(r",? at \S+\.c:\d+", "", text).removeprefix("failed to initialize rcl: ")
    if type(error).__name__ == "UnknownROSArgsError":
        text = f"unknown ROS arguments {text}"
    return ParameterError(f"--ros-args refused by ROS 2: {text} (given: "
                          f"{show(' '.join(ros_arguments))}); e.g. --ros-args -p "
                          "odom_topic:=/robot/odom")


def _init(rclpy: Any, name: str, ros_arguments: Sequence[str]) -> None:
    """rclpy.init on ``ros_arguments``; their errors are one ParameterError."""
    with _stderr_held() as held:
        try:
            rclpy.init(args=[name, *ros_arguments])
            failure = None
        except (RuntimeError, ValueError) as error:
            failure = error
    if failure is not None:
        rclpy.try_shutdown()
        raise _ros_arguments_error(failure, ros_arguments) from None
    if held and held[0]:  # warnings of a successful start are rcl's to show
        os.write(2, held[0].encode())


def _is_ros_error(error: BaseException) -> bool:
    module = type(error).__module__ or ""
    return module.startswith(("rclpy", "rcl_"))


def spin_until_shutdown(name: str, ros_arguments: Sequence[str], make: Callable[[], Any],
                        record: Path | None = None,
                        recorded: Callable[[Any], object] | None = None) -> int:
    """Spin the node ``make()`` builds until Ctrl-C or SIGINT; then, if ``record`` is
    given, write ``recorded(node)`` there. Returns the exit code (0).

    Raises:
        ParameterError: an unwritable record path, ``--ros-args`` rcl refuses, or a node that
            cannot start on them (a ROS parameter of the wrong type or range, a bad topic
            name); rclpy is shut down again.
    """
    if record is not None:
        record = check_record_path(record)
    rclpy = ros().rclpy
    _init(rclpy, name, ros_arguments)
    try:
        node = make()
    except Exception as error:
        rclpy.try_shutdown()
        if _is_ros_error(error):
            raise ParameterError(f"the {name} node cannot start on its ROS arguments: "
                                 f"{' '.join(str(error).split())}") from None
        raise
    except BaseException:
        rclpy.try_shutdown()
        raise
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        if record is not None and recorded is not None:
            write_json(record, recorded(node))
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
