"""ROS 2 domain ids for the tests: each test process draws from a share of its own."""

from __future__ import annotations

import os
import random

# ROS 2 domains 1-100, split between the test processes (pytest-xdist's workers gw0, gw1, ...)
# so that two workers' nodes never share a domain and never hear each other's topics.
ROS_DOMAINS = range(1, 101)


def ros_domain_id() -> int:
    """A ROS 2 domain of this test process's own share of ROS_DOMAINS, drawn at random."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    workers = max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))
    index = int(worker[2:]) if worker[2:].isdigit() else 0
    share = len(ROS_DOMAINS) // workers
    start = ROS_DOMAINS.start + (index % workers) * share
    return random.randint(start, start + share - 1)
