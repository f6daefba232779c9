"""The driver side of a fleet build: map tasks, a streaming tree reduce, the bank.

Every drive gets one map task (``terramem replay``). The reduce is a fixed
tree over the drives' order: drives ``0..F`` form the first group, ``F..2F``
the second, and so on; groups are grouped the same way one level up, until one
node is left. A group's merge task is submitted as soon as each of its members
is known to have a partial or to have none (a failed drive), so merging starts
while other drives are still replaying. Because the grouping depends only on
the drives' order and on which drives failed, never on timing, the same inputs
always merge in the same order. A group with one live member passes it up
without a merge; a group with none passes nothing.

The last partial is fetched to the driver, which runs
``terramem merge final.tmpart --bank DIR`` itself, so the bank lands on the
driver's filesystem.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, TextIO, Tuple

import ray
import ray.exceptions

from .logs import Drive
from .partial import PartialFormatError, PartialHeader, parse_header
from .tasks import (
    EXIT_NOTHING_USABLE,
    STATUS_FAILED,
    STATUS_OK,
    MergeFailed,
    MergeResult,
    ReplayResult,
    TerramemKilled,
    ToolOptions,
    build_bank,
    describe_returncode,
    merge_parts,
    replay_drive,
)


@dataclass(frozen=True)
class BuildConfig:
    """Everything a build needs besides a connected Ray."""

    drives: Sequence[Drive]
    bank: str
    tool: ToolOptions
    clusters: Optional[int] = None
    fan_in: int = 8
    retries: int = 3
    task_cpus: float = 1.0


@dataclass
class BuildReport:
    """What happened, for the summary."""

    drives: Sequence[Drive]
    results: Dict[int, ReplayResult] = field(default_factory=dict)
    """Each drive's outcome, by :attr:`Drive.index`."""
    merges: int = 0
    final_header: Optional[PartialHeader] = None
    """The header of the partial that went into the bank."""
    bank_built: bool = False
    error: Optional[str] = None
    """Why no bank was built, if none was."""
    error_tail: List[str] = field(default_factory=list)
    build_seconds: float = 0.0
    """From the first task submitted to the bank built (Ray's startup excluded)."""


class Progress:
    """One line per finished drive and merge on stderr; silent when quiet."""

    def __init__(self, total: int, quiet: bool, stream: Optional[TextIO] = None) -> None:
        self.total = total
        self.done = 0
        self.quiet = quiet
        self.stream = stream if stream is not None else sys.stderr

    def say(self, line: str) -> None:
        """Print one line unless quiet."""
        if not self.quiet:
            print(line, file=self.stream, flush=True)

    def drive(self, result: ReplayResult) -> None:
        """Report a finished drive."""
        self.done += 1
        width = len(str(self.total))
        head = f"[{self.done:>{width}}/{self.total} drives]"
        if result.status == STATUS_OK and result.header is not None:
            self.say(
                f"{head} ok      {result.log}: {result.header.seconds:.1f} s of log, "
                f"{result.header.chips_seen} chips labelled ({result.node}, {result.wall_seconds:.1f} s)"
            )
        else:
            tag = "FAILED " if result.status == STATUS_FAILED else "SKIPPED"
            self.say(f"{head} {tag} {result.log}: {result.message}")

    def merge(self, level: int, result: MergeResult) -> None:
        """Report a finished merge task."""
        self.say(
            f"[merge L{level}] {result.inputs} partials -> {len(result.header.drives)} drives, "
            f"{result.header.rows} rows ({result.node}, {result.wall_seconds:.1f} s)"
        )


_UNSET: Any = object()


class ReduceTree:
    """The fixed reduce tree over ``n`` leaves with at most ``fan_in`` children a node.

    Values are whatever the caller resolves leaves with (object refs, or None
    for "no partial"). :meth:`resolve` returns the nodes whose children are all
    resolved, with their children's values, and forgets those values.
    """

    def __init__(self, leaves: int, fan_in: int) -> None:
        if leaves < 1:
            raise ValueError("a reduce tree needs at least one leaf")
        if fan_in < 2:
            raise ValueError("fan-in must be at least 2")
        self.fan_in = fan_in
        sizes = [leaves]
        while sizes[-1] > 1:
            sizes.append(-(-sizes[-1] // fan_in))
        self.sizes = sizes
        self._values: List[List[Any]] = [[_UNSET] * size for size in sizes]
        self._waiting: List[List[int]] = [[]] + [
            [min(fan_in, sizes[level - 1] - j * fan_in) for j in range(sizes[level])]
            for level in range(1, len(sizes))
        ]
        self.root: Any = _UNSET

    @property
    def top(self) -> int:
        """The root's level (0 when there is one leaf)."""
        return len(self.sizes) - 1

    def resolve(self, level: int, index: int, value: Any) -> List[Tuple[int, int, List[Any]]]:
        """Set a node's value; return ``(level, index, children values)`` for nodes now ready."""
        if self._values[level][index] is not _UNSET:
            raise ValueError(f"node {level}/{index} resolved twice")
        self._values[level][index] = value
        if level == self.top:
            self.root = value
            return []
        parent = index // self.fan_in
        self._waiting[level + 1][parent] -= 1
        if self._waiting[level + 1][parent] > 0:
            return []
        first = parent * self.fan_in
        last = min(first + self.fan_in, self.sizes[level])
        children = self._values[level][first:last]
        for j in range(first, last):
            self._values[level][j] = None
        return [(level + 1, parent, children)]

    @property
    def done(self) -> bool:
        """True once the root has a value."""
        return self.root is not _UNSET


def _cause(err: BaseException) -> BaseException:
    cause = getattr(err, "cause", None)
    return cause if isinstance(cause, BaseException) else err


def _first_line(text: str) -> str:
    for line in text.splitlines():
        if line.strip():
            return line.strip()
    return ""


def _tries(retries: int) -> str:
    return "1 try" if retries == 0 else f"{retries + 1} tries"


def _failed_task(drive: Drive, err: BaseException, retries: int) -> ReplayResult:
    """A failure record for a map task that raised instead of returning."""
    cause = _cause(err)
    exit_code: Optional[int] = None
    tail: List[str] = []
    if isinstance(cause, TerramemKilled):
        message = f"{cause.message} ({_tries(retries)})"
        if cause.returncode == -signal.SIGKILL:
            message += "; SIGKILL is often the kernel's out-of-memory killer"
        exit_code = cause.returncode
        tail = cause.stderr_tail
    elif isinstance(err, ray.exceptions.WorkerCrashedError):
        message = f"the Ray worker running it died ({_tries(retries)})"
    elif isinstance(err, ray.exceptions.RayTaskError):
        message = f"task error: {type(cause).__name__}: {_first_line(str(cause))}"
    else:
        message = f"{type(err).__name__}: {_first_line(str(err))}"
    return ReplayResult(
        log=drive.path, status=STATUS_FAILED, exit_code=exit_code, message=message,
        stderr_tail=tail, header=None, node="", wall_seconds=0.0,
    )


def _cancel(refs: Sequence[Any]) -> None:
    for ref in refs:
        try:
            ray.cancel(ref, recursive=True)
        except (ray.exceptions.RayError, ValueError, TypeError):
            pass  # already finished or not cancellable: nothing to stop


def _discard(ref: Any) -> None:
    """Take a failed task's other return value, so Ray does not log it as unhandled."""
    try:
        ray.get(ref, timeout=10)
    except ray.exceptions.RayError:
        pass  # the error already reported through the task's first return value


def _wait_some(refs: List[Any]) -> List[Any]:
    """Up to 1 s for one ref to be ready, then every other one already ready."""
    ready, rest = ray.wait(refs, num_returns=1, timeout=1.0)
    if ready and rest:
        more, _ = ray.wait(rest, num_returns=len(rest), timeout=0)
        ready += more
    return ready


def run_build(config: BuildConfig, progress: Progress) -> BuildReport:
    """Replay every drive, tree-reduce the partials and build the bank.

    Ray must already be connected. On KeyboardInterrupt the outstanding tasks
    are cancelled and the interrupt goes on to the caller.
    """
    started = time.monotonic()
    report = BuildReport(drives=config.drives)
    _run(config, progress, report)
    report.build_seconds = time.monotonic() - started
    return report


def _run(config: BuildConfig, progress: Progress, report: BuildReport) -> None:
    if not config.drives:
        report.error = "no drives to build from"
        return
    common: Dict[str, Any] = dict(
        num_returns=2, max_retries=config.retries, retry_exceptions=[TerramemKilled],
        num_cpus=config.task_cpus,
    )
    # Any: Ray's stubs do not know that num_returns=2 makes .remote() return two refs.
    replay: Any = ray.remote(**common)(replay_drive)
    merge: Any = ray.remote(**common)(merge_parts)

    tree = ReduceTree(len(config.drives), config.fan_in)
    pending: Dict[Any, Tuple[str, int, int]] = {}
    partial_refs: Dict[int, Any] = {}
    try:
        for drive in config.drives:
            name = os.path.basename(drive.abspath.rstrip(os.sep))
            meta, data = replay.options(name=f"replay {name}").remote(drive.path, drive.abspath, config.tool)
            pending[meta] = ("replay", 0, drive.index)
            partial_refs[drive.index] = data

        def settle(level: int, index: int, value: Any) -> None:
            work = tree.resolve(level, index, value)
            while work:
                lvl, j, children = work.pop()
                live = [c for c in children if c is not None]
                if len(live) > 1:
                    meta, data = merge.options(name=f"merge L{lvl}/{j}").remote(config.tool, *live)
                    pending[meta] = ("merge", lvl, j)
                    work += tree.resolve(lvl, j, data)
                else:
                    work += tree.resolve(lvl, j, live[0] if live else None)

        while pending:
            for ref in _wait_some(list(pending)):
                kind, level, index = pending.pop(ref)
                if kind == "replay":
                    drive = config.drives[index]
                    data = partial_refs.pop(index)
                    try:
                        result: ReplayResult = ray.get(ref)
                    except ray.exceptions.RayError as err:
                        result = _failed_task(drive, err, config.retries)
                        _discard(data)
                    result.log = drive.path
                    report.results[index] = result
                    progress.drive(result)
                    settle(0, index, data if result.status == STATUS_OK else None)
                    continue
                try:
                    merged: MergeResult = ray.get(ref)
                except ray.exceptions.RayError as err:
                    cause = _cause(err)
                    if isinstance(cause, MergeFailed):
                        report.error = cause.message
                        report.error_tail = cause.stderr_tail
                    elif isinstance(cause, TerramemKilled):
                        report.error = f"{cause.message} ({_tries(config.retries)})"
                        report.error_tail = cause.stderr_tail
                    else:
                        report.error = f"a merge task failed: {type(cause).__name__}: {_first_line(str(cause))}"
                    _cancel(list(pending))
                    return
                report.merges += 1
                progress.merge(level, merged)
    except KeyboardInterrupt:
        _cancel(list(pending))
        raise

    root = tree.root
    if root is None:
        report.error = "no drive produced a partial, so there is nothing to merge"
        return
    try:
        data = ray.get(root)
    except ray.exceptions.RayError as err:
        cause = _cause(err)
        report.error = f"cannot fetch the merged partial: {type(cause).__name__}: {_first_line(str(cause))}"
        return
    try:
        report.final_header = parse_header(data)
    except PartialFormatError as exc:
        report.error = f"the merged partial is unusable: {exc}"
        return
    progress.say(f"building the bank at {config.bank} ...")
    run = build_bank(data, config.bank, config.tool, config.clusters)
    if run.returncode == 0:
        report.bank_built = True
    elif run.returncode == EXIT_NOTHING_USABLE:
        report.error = f"terramem merge --bank found nothing to build (exit 3): {run.message}"
        report.error_tail = run.stderr_tail
    else:
        report.error = f"terramem merge --bank failed ({describe_returncode(run.returncode)}): {run.message}"
        report.error_tail = run.stderr_tail
