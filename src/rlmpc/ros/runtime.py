"""A node as a process: initialise rclpy, spin until SIGINT, write the node's record."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ..studies.store import replace_into
from .messages import ros

__all__ = ["spin_until_shutdown", "write_json"]


def write_json(path: Path, data: object) -> None:
    """Write ``data`` as JSON through a temporary file and a rename (never half-written)."""
    replace_into(Path(path), lambda temporary: temporary.write_text(json.dumps(data)))


def spin_until_shutdown(name: str, ros_arguments: Sequence[str], make: Callable[[], Any],
                        record: Path | None = None,
                        recorded: Callable[[Any], object] | None = None) -> int:
    """Spin the node ``make()`` builds until Ctrl-C or SIGINT; then, if ``record`` is
    given, write ``recorded(node)`` there. Returns the exit code (0)."""
    rclpy = ros().rclpy
    rclpy.init(args=[name, *ros_arguments])
    node = make()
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
