"""Fixtures shared by the test files."""

from __future__ import annotations

import os

import pytest
from _ros_domains import ros_domain_id


@pytest.fixture(scope="module")
def context():
    """An rclpy context on loopback in a domain of its own (no traffic leaves the host)."""
    rclpy = pytest.importorskip("rclpy", reason="needs the ros extra: pip install 'rlmpc[ros]'")
    from rlmpc.ros.demo import LOOPBACK

    saved = {name: os.environ.get(name) for name in LOOPBACK}
    os.environ.update(LOOPBACK)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=ros_domain_id())
    yield ctx
    rclpy.try_shutdown(context=ctx)
    for name, value in saved.items():
        if value is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = value
