"""``python -m rlmpc.ros.following_bench [SCENARIO]``: what the per-step mode machine costs.

The ``[following]`` scenario (default ``examples/parking.toml``) is exported
(:mod:`rlmpc.ros.following_export`) into a temporary folder and its ``bench_following``
program built with the host's ``cc -O3`` and run: every drive of the path followed on the
kinematic robot with ``<prefix>following_step`` (the mode machine, and in the tube mode the
streaming controller on the machine's re-timed preview), then the same tube samples stepped
with the controller alone (``rlmpc_step_preview`` on the same errors and previews, reset
where the machine reset it), 60 passes each. It prints the median and p99 time per tube
sample of both and their ratio, the target being at most :data:`TARGET_RATIO`. A
measurement that prints, not a test.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

from ..studies.scenario import load_scenario
from .following_export import export_following

__all__ = ["TARGET_RATIO", "main"]

TARGET_RATIO = 1.3  # the step with the mode machine within this factor of the step without
# the parking path shipped with the package (the same file as examples/parking.toml)
_DEFAULT = Path(__file__).resolve().parent.parent / "scenarios" / "parking.toml"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rlmpc.ros.following_bench",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario", nargs="?", type=Path, default=_DEFAULT,
                        help="a [following] scenario (default: examples/parking.toml)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="rlmpc-following-bench-") as folder:
        out = Path(folder) / "export"
        export_following(load_scenario(args.scenario), out)
        done = subprocess.run(["make", "-s", "-C", str(out), "bench-following"],
                              capture_output=True, text=True, timeout=900, check=False)
    if done.returncode != 0:
        sys.stderr.write(done.stdout + done.stderr)
        return 1
    fields = {}
    for line in done.stdout.splitlines():  # "name key value key value ..." or "ratio x"
        words = line.split()
        fields[words[0]] = dict(zip(words[1::2], words[2::2], strict=False))
    ratio = float(done.stdout.split("ratio")[-1].split()[0])
    machine, alone = fields["with_machine"], fields["controller_alone"]
    head = done.stdout.split()  # "tube_samples N repeats R" first
    print(f"{args.scenario.name}: {head[1]} tube samples a pass, {head[3]} passes")
    print("| step (tube samples, host cc -O3) | median | p99 |")
    print("|---|---|---|")
    print(f"| mode machine + streaming controller | {float(machine['median_ns']) / 1e3:.2f} us "
          f"| {float(machine['p99_ns']) / 1e3:.2f} us |")
    print(f"| streaming controller alone | {float(alone['median_ns']) / 1e3:.2f} us | "
          f"{float(alone['p99_ns']) / 1e3:.2f} us |")
    verdict = "within" if ratio <= TARGET_RATIO else "NOT within"
    print(f"ratio {ratio:.3f}: {verdict} the target {TARGET_RATIO}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
