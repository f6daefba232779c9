"""``python -m terramem_fleet build``: the command line.

Exit codes: 0 every drive went into the bank; 3 some drives failed but a bank
was built; 1 no drive succeeded, the merge failed or Ray was unreachable;
2 usage error (bad flag, no logs matched, terramem not found); 130 interrupted.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import signal
import sys
import time
from typing import Any, Optional, Sequence

from . import __version__
from .logs import NoLogsError, discover
from .summary import EXIT_ERROR, EXIT_INTERRUPTED, EXIT_USAGE

PROG = "terramem-fleet"
BANK_FILE = "bank.json"
"""What a built bank folder holds; terramem refuses to build over it."""


class UsageError(ValueError):
    """A bad argument found after parsing (exit 2)."""


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be at least 1")
    return value


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} must not be negative")
    return value


def _fan_in(text: str) -> int:
    value = _positive_int(text)
    if value < 2:
        raise argparse.ArgumentTypeError("the fan-in must be at least 2")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{text} must be more than 0")
    return value


def make_parser() -> argparse.ArgumentParser:
    """The argument parser (``build`` is the only command)."""
    parser = argparse.ArgumentParser(
        prog="python -m terramem_fleet",
        description="Build a terramem exemplar bank from many drive logs on a Ray cluster: "
                    "one `terramem replay` task per drive, a tree of `terramem merge` tasks, "
                    "and a final `terramem merge --bank` on this machine.",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    commands.required = True
    build = commands.add_parser(
        "build", help="replay drives and build a bank",
        description="Replay every drive log on Ray workers, merge the partial banks in a tree "
                    "and build the bank folder on this machine. Exit codes: 0 all drives ok; "
                    "3 some drives failed but a bank was built; 1 no bank; 2 usage; 130 interrupted.",
    )
    build.add_argument("--logs", action="append", required=True, metavar="DIR_OR_GLOB",
                       help="a folder (its *.mcap files and rosbag2 subfolders), a log, or a glob "
                            "pattern; repeatable")
    build.add_argument("--bank", required=True, metavar="DIR", help="the bank folder to build (on this machine)")
    build.add_argument("--address", metavar="ADDR",
                       help="Ray to use: `auto` (a cluster started on this machine with `ray start`), "
                            "HOST:PORT, or ray://HOST:10001 (Ray Client). Default: $RAY_ADDRESS, "
                            "else a new local Ray")
    build.add_argument("--num-cpus", type=_positive_int, metavar="N",
                       help="CPUs for a new local Ray (ignored with an address)")
    build.add_argument("--task-cpus", type=_positive_float, default=1.0, metavar="C",
                       help="CPUs Ray reserves for each replay or merge task; terramem gets "
                            "RAYON_NUM_THREADS=ceil(C) unless set (default 1)")
    build.add_argument("--terramem", metavar="PATH",
                       help="the terramem binary (default: terramem on PATH, else "
                            "./target/release/terramem); it must be at the same path, or on PATH, "
                            "on every node")
    build.add_argument("--robot", metavar="FILE", help="robot description passed to replay")
    build.add_argument("--seed", type=int, default=1, metavar="S", help="seed for replay and the bank (default 1)")
    build.add_argument("--clusters", type=_positive_int, metavar="N",
                       help="clusters in the bank (default: terramem's own default)")
    build.add_argument("--max-chips", type=_positive_int, metavar="K",
                       help="sample size limit, passed to replay and merge")
    build.add_argument("--features", metavar="LIST", help="feature list passed to replay")
    build.add_argument("--fan-in", type=_fan_in, default=8, metavar="F",
                       help="most partials one merge task takes (default 8)")
    build.add_argument("--retries", type=_non_negative_int, default=3, metavar="R",
                       help="retries of a task whose terramem or Ray worker was killed (default 3)")
    build.add_argument("--json", metavar="FILE", help="also write the summary as JSON to FILE")
    build.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    return parser


def find_terramem(given: Optional[str], cwd: str) -> str:
    """The absolute path of the terramem binary to use, or UsageError."""
    if given:
        candidate = given if os.sep in given else (shutil.which(given) or given)
        path = os.path.abspath(os.path.join(cwd, candidate))
        if os.path.isfile(path) and os.access(path, os.X_OK):
            return path
        raise UsageError(f"--terramem {given}: not an executable file")
    found = shutil.which("terramem")
    if found:
        return os.path.abspath(found)
    local = os.path.join(cwd, "target", "release", "terramem")
    if os.path.isfile(local) and os.access(local, os.X_OK):
        return local
    raise UsageError(
        "terramem not found: it is not on PATH and there is no target/release/terramem here "
        "(build it with `cargo build --release`, or pass --terramem PATH)"
    )


def _error(message: str) -> None:
    print(f"{PROG}: {message}", file=sys.stderr)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the command line; return the exit code."""
    parser = make_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:
        return exit_.code if isinstance(exit_.code, int) else EXIT_USAGE
    try:
        return _build(args)
    except UsageError as err:
        _error(str(err))
        return EXIT_USAGE
    except KeyboardInterrupt:
        _error("interrupted; outstanding tasks cancelled")
        return EXIT_INTERRUPTED


def _build(args: argparse.Namespace) -> int:
    started = time.monotonic()
    cwd = os.getcwd()
    try:
        drives = discover(args.logs)
    except NoLogsError as err:
        raise UsageError(str(err)) from err
    terramem = find_terramem(args.terramem, cwd)
    robot: Optional[str] = None
    if args.robot is not None:
        if not os.path.isfile(args.robot):
            raise UsageError(f"--robot {args.robot}: no such file")
        robot = os.path.abspath(args.robot)
    if os.path.exists(args.bank) and not os.path.isdir(args.bank):
        raise UsageError(f"--bank {args.bank}: exists and is not a folder")
    if os.path.exists(os.path.join(args.bank, BANK_FILE)):
        raise UsageError(f"--bank {args.bank}: holds a bank already (terramem merge will not "
                         "overwrite it); choose a new folder")
    bank = os.path.abspath(args.bank)
    if args.json and not os.path.isdir(os.path.dirname(os.path.abspath(args.json))):
        raise UsageError(f"--json {args.json}: its folder does not exist")

    # Ray is imported only now, so --help and usage errors are quick.
    import ray

    from .build import BuildConfig, Progress, run_build
    from .cluster import ConnectError, connect, describe_address
    from .summary import Summary
    from .tasks import ToolOptions, forwarded_env

    tool = ToolOptions(
        terramem=terramem, env=forwarded_env(os.environ), threads=max(1, math.ceil(args.task_cpus)),
        robot=robot, seed=args.seed, max_chips=args.max_chips, features=args.features,
    )
    config = BuildConfig(
        drives=drives, bank=bank, tool=tool, clusters=args.clusters, fan_in=args.fan_in,
        retries=args.retries, task_cpus=args.task_cpus,
    )
    progress = Progress(len(drives), args.quiet)
    progress.say(f"{PROG}: {len(drives)} drives; Ray: {describe_address(args.address, os.environ)}; "
                 f"terramem: {terramem}")
    try:
        started_ray = connect(args.address, args.num_cpus, args.quiet)
    except ConnectError as err:
        _error(str(err))
        return EXIT_ERROR
    try:
        if not args.quiet:
            cpus = ray.cluster_resources().get("CPU", 0)
            progress.say(f"{PROG}: Ray has {cpus:g} CPUs on {len(ray.nodes())} node(s)")
        report = run_build(config, progress)
    finally:
        if started_ray:
            _shutdown(ray)
    summary = Summary.from_report(report, bank, time.monotonic() - started)
    print(summary.render(), flush=True)
    if args.json:
        try:
            summary.write_json(args.json)
        except OSError as err:
            _error(f"cannot write --json {args.json}: {err}")
            return EXIT_ERROR
    return summary.exit_code


def _shutdown(ray_module: Any) -> None:
    """Shut Ray down without a second Ctrl-C cutting it short."""
    try:
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: signals cannot be touched here
        ray_module.shutdown()
        return
    try:
        ray_module.shutdown()
    finally:
        signal.signal(signal.SIGINT, previous)


def entry_point() -> None:
    """``terramem-fleet`` console script."""
    sys.exit(main())


if __name__ == "__main__":
    entry_point()
