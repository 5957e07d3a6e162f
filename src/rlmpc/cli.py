"""Command line: ``rlmpc paper --out DIR`` reproduces the paper's experiment;
``rlmpc bench --out DIR`` measures the controller step against the paper, DAQP and peers."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from . import __version__
from .errors import RlmpcError

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rlmpc",
        description="Robust Laguerre tube MPC for differential-drive robots with wheel slip.",
    )
    parser.add_argument("--version", action="version", version=f"rlmpc {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    paper = commands.add_parser(
        "paper", help="run the paper's circle experiment: Table 1 and Figures 2-5",
        description="Run LMPC, robust LMPC, standard MPC and tube MPC on the paper's circle "
                    "with one disturbance sequence; write table1.md/csv, summary.json and "
                    "fig2-fig5 PNGs into --out.")
    paper.add_argument("--out", type=Path, required=True, help="output folder (created)")
    paper.add_argument("--plant", choices=("linear", "nonlinear"), default="linear",
                       help="linear: Eq. (8) with d in D; nonlinear: slipping robot (default: %(default)s)")
    paper.add_argument("--steps", type=int, default=160, help="samples (default: %(default)s, one lap)")
    paper.add_argument("--seed", type=int, default=0, help="disturbance/slip seed (default: %(default)s)")
    paper.add_argument("--disturbance", choices=("uniform", "vertex"), default="uniform",
                       help="linear plant: d uniform in D or at its vertices (default: %(default)s)")
    paper.add_argument("--slip-spread", type=float, default=0.01,
                       help="nonlinear plant: slip drawn in nominal +- this (default: %(default)s)")
    paper.add_argument("--disturbance-set", choices=("box", "slip"), default="box",
                       help="D: the paper's box, or derived from --slip-spread and the wheel "
                            "limits (default: %(default)s)")
    paper.add_argument("--discretisation", choices=("euler", "zoh"), default="euler",
                       help="euler: paper Eq. (6); zoh: exact (default: %(default)s)")
    paper.add_argument("--epsilon", type=float, default=1e-5,
                       help="minimal-RPI approximation accuracy (default: %(default)s)")
    bench = commands.add_parser(
        "bench", help="measure the controller step against the paper, DAQP and peer tools",
        description="Time the controller step of robust LMPC, LMPC, standard MPC and tube MPC, "
                    "the bare DAQP call on the same QPs and the peers (CVXPY, qpsolvers + "
                    "quadprog, do-mpc) on the 'paper' and 'stress' scenarios, interleaved in "
                    "one run; also the offline design and the closed-loop throughput. Writes "
                    "bench.json and bench.md into --out.")
    bench.add_argument("--out", type=Path, required=True, help="output folder (created)")
    bench.add_argument("--quick", action="store_true",
                       help="a short smoke run: every entry and file, few steps")
    bench.add_argument("--no-peers", action="store_true",
                       help="skip the peers (they need: pip install \"rlmpc[bench]\")")
    bench.add_argument("--steps", type=int, default=None,
                       help="timed steps per entry (default: 2000; --quick: 120)")
    bench.add_argument("--seed", type=int, default=0, help="disturbance seed (default: %(default)s)")
    return parser


def _run_bench(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from tqdm import tqdm

    from .bench import QUICK, BenchConfig, run_benchmark, total_progress, write_benchmark
    from .errors import ParameterError

    config = QUICK if args.quick else BenchConfig()
    if args.steps is not None:
        config = replace(config, steps=args.steps, peer_steps=args.steps)
    if args.seed < 0:
        raise ParameterError(f"--seed must be >= 0, got {args.seed}")
    config = replace(config, seed=args.seed, peers=not args.no_peers)
    tqdm.monitor_interval = 0  # no monitor thread competing with the timed steps
    with tqdm(total=total_progress(config), unit="step", delay=1.0, file=sys.stderr,
              leave=False) as bar:
        content = run_benchmark(config, progress=bar.update)
    written = write_benchmark(content, args.out)
    for t in content["targets"]:
        verdict = "-" if t["met"] is None else ("met" if t["met"] else "MISSED")
        value = "-" if t["measured"] is None else f"{t['measured']:,.2f}"
        print(f"{t['target']:<45} {value:>12} {t['bound']:>10}  {verdict}")
    print("wrote:")
    for path in written:
        print(f"  {path}")
    return 0


def _run_paper(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from .experiment import ExperimentConfig, run_experiment, total_steps
    from .report import summary, terminal_table, write_report

    config = ExperimentConfig(
        plant=args.plant, steps=args.steps, seed=args.seed, disturbance=args.disturbance,
        slip_spread=args.slip_spread, disturbance_set=args.disturbance_set, epsilon=args.epsilon,
        discretisation=args.discretisation,
    )
    tqdm.monitor_interval = 0  # no monitor thread competing with the timed steps
    # delay: the bar appears only on runs that last more than a second.
    with tqdm(total=total_steps(config), unit="step", delay=1.0, file=sys.stderr,
              leave=False) as bar:
        experiment = run_experiment(config, progress=lambda done: bar.update(done - bar.n))
    written = write_report(experiment, args.out)
    content = summary(experiment)
    tube = content["tube"]
    print(terminal_table(content), end="")
    print(f"\ntube: s = {tube['s']}, alpha = {tube['alpha']:.3g}, "
          f"half-widths = {[round(h, 5) for h in tube['halfwidths']]} (m, m, rad), "
          f"invariant = {tube['invariant']}")
    print("wrote:")
    for path in written:
        print(f"  {path}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``rlmpc`` command; returns the exit code."""
    args = _parser().parse_args(argv)
    try:
        if args.command == "paper":
            return _run_paper(args)
        if args.command == "bench":
            return _run_bench(args)
    except RlmpcError as e:
        print(f"rlmpc: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"rlmpc: error: cannot write results: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rlmpc: interrupted; no result file was left half-written", file=sys.stderr)
        return 130
    return 2


if __name__ == "__main__":
    sys.exit(main())
