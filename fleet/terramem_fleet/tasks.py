"""The work done on Ray workers: one ``terramem replay`` per drive (map) and
``terramem merge --partial`` over a few partials (reduce).

Both run terramem in a task-local temp folder and return the partial's bytes,
so nothing relies on a filesystem shared between nodes except the logs (and
the ``--robot`` file) that replay reads.

These are plain functions; :mod:`terramem_fleet.build` wraps them with
``ray.remote``. They can be called directly, which is how the tests exercise
them without a cluster.

Failure policy:

* terramem killed by a signal (negative return code) or interrupted (exit 130)
  raises :class:`TerramemKilled`, which the Ray tasks list in
  ``retry_exceptions`` so the task runs again, up to ``--retries`` times.
* A replay that exits 1, 2 or any other code does not raise: it returns a
  :class:`ReplayResult` with ``status="failed"`` and the tail of stderr.
  Exit 3 returns ``status="no_labels"``. The build goes on without the drive.
* A merge that fails raises :class:`MergeFailed`; the build stops.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

from .partial import PartialFormatError, PartialHeader, parse_header

STDERR_TAIL_LINES = 20
"""How many of a failing terramem's last stderr lines are kept for the report."""

_STDERR_TAIL_BYTES = 64 * 1024

EXIT_OK = 0
EXIT_NOTHING_USABLE = 3
EXIT_INTERRUPTED = 130

STATUS_OK = "ok"
STATUS_FAILED = "failed"
STATUS_NO_LABELS = "no_labels"


class TerramemKilled(RuntimeError):
    """terramem was killed by a signal or interrupted; the task should be retried."""

    def __init__(self, message: str, returncode: int = 0, stderr_tail: Sequence[str] = ()) -> None:
        super().__init__(message)
        self.message = message
        self.returncode = returncode
        self.stderr_tail = list(stderr_tail)

    def __reduce__(self) -> Tuple[Any, Tuple[Any, ...]]:
        return (type(self), (self.message, self.returncode, self.stderr_tail))


class MergeFailed(RuntimeError):
    """``terramem merge`` failed (or could not be run); the build cannot finish."""

    def __init__(
        self, message: str, exit_code: Optional[int] = None, stderr_tail: Sequence[str] = ()
    ) -> None:
        super().__init__(message)
        self.message = message
        self.exit_code = exit_code
        self.stderr_tail = list(stderr_tail)

    def __reduce__(self) -> Tuple[Any, Tuple[Any, ...]]:
        return (type(self), (self.message, self.exit_code, self.stderr_tail))


@dataclass(frozen=True)
class ToolOptions:
    """How to run terramem on a node; the same for every task of a build."""

    terramem: str
    """The binary's path as resolved on the driver. A node without it there
    falls back to ``terramem`` on its own PATH."""
    env: Mapping[str, str] = field(default_factory=dict)
    """Variables set for terramem on top of the worker's environment."""
    threads: int = 1
    """``RAYON_NUM_THREADS`` for terramem, unless ``env`` sets it."""
    robot: Optional[str] = None
    seed: int = 1
    max_chips: Optional[int] = None
    features: Optional[str] = None


@dataclass
class ToolRun:
    """What one terramem process did."""

    argv: List[str]
    returncode: Optional[int]
    """None if the process could not be started (see ``spawn_error``)."""
    stderr_tail: List[str]
    spawn_error: Optional[str] = None

    @property
    def message(self) -> str:
        """The line that best explains a failure, for a one-line report."""
        if self.spawn_error is not None:
            return self.spawn_error
        for line in reversed(self.stderr_tail):
            if line.startswith("terramem: "):
                return line
        for line in reversed(self.stderr_tail):
            if line.strip():
                return line.strip()
        return describe_returncode(self.returncode)


@dataclass
class ReplayResult:
    """The outcome of one drive's map task (its partial's bytes travel separately)."""

    log: str
    """The drive's path as the user named it."""
    status: str
    """``ok``, ``failed`` or ``no_labels``."""
    exit_code: Optional[int]
    message: str
    """Empty when ok; otherwise one line saying why."""
    stderr_tail: List[str]
    header: Optional[PartialHeader]
    node: str
    wall_seconds: float
    partial_bytes: int = 0


@dataclass
class MergeResult:
    """The outcome of one reduce task."""

    inputs: int
    header: PartialHeader
    node: str
    wall_seconds: float
    partial_bytes: int


def describe_returncode(returncode: Optional[int]) -> str:
    """``exit 1``, ``killed by SIGKILL``, ... for a subprocess return code."""
    if returncode is None:
        return "did not start"
    if returncode < 0:
        try:
            name = signal.Signals(-returncode).name
        except ValueError:
            name = f"signal {-returncode}"
        return f"killed by {name}"
    return f"exit {returncode}"


def node_name() -> str:
    """This node's host name, for reports."""
    return socket.gethostname()


def _tail(path: str, lines: int = STDERR_TAIL_LINES) -> List[str]:
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - _STDERR_TAIL_BYTES))
            data = f.read()
    except OSError:
        return []
    text = data.decode("utf-8", errors="replace")
    kept = [line.rstrip("\r") for line in text.splitlines()]
    if size > _STDERR_TAIL_BYTES and kept:
        kept = kept[1:]  # the first line is probably cut
    while kept and not kept[-1].strip():
        kept.pop()
    return kept[-lines:]


def resolve_binary(path: str) -> Optional[str]:
    """The terramem to run on this node: ``path`` if executable, else ``terramem`` on PATH."""
    if os.path.isfile(path) and os.access(path, os.X_OK):
        return path
    return shutil.which(os.path.basename(path)) or shutil.which("terramem")


def run_tool(argv: Sequence[str], opts: ToolOptions, workdir: str) -> ToolRun:
    """Run terramem with ``argv`` (without the binary), stderr kept in ``workdir``.

    If the caller is interrupted (Ctrl-C, or Ray cancelling the task), the
    child is killed before the exception goes on.
    """
    binary = resolve_binary(opts.terramem)
    if binary is None:
        return ToolRun(
            argv=[opts.terramem, *argv],
            returncode=None,
            stderr_tail=[],
            spawn_error=(
                f"terramem not found on node {node_name()}: not at {opts.terramem} and not on "
                "PATH (install it at the same path on every node)"
            ),
        )
    full = [binary, *argv]
    env = dict(os.environ)
    env.update(opts.env)
    env.setdefault("RAYON_NUM_THREADS", str(max(1, opts.threads)))
    err_path = os.path.join(workdir, "terramem.stderr")
    try:
        with open(err_path, "wb") as err:
            proc = subprocess.Popen(
                full, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err, env=env
            )
    except OSError as exc:
        return ToolRun(argv=full, returncode=None, stderr_tail=[], spawn_error=f"cannot run {binary}: {exc}")
    try:
        returncode = proc.wait()
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    return ToolRun(argv=full, returncode=returncode, stderr_tail=_tail(err_path))


def _raise_if_killed(run: ToolRun, what: str) -> None:
    code = run.returncode
    if code is not None and (code < 0 or code == EXIT_INTERRUPTED):
        raise TerramemKilled(
            f"terramem {what} {describe_returncode(code)} on {node_name()}", code, run.stderr_tail
        )


def replay_argv(log_path: str, out_path: str, opts: ToolOptions) -> List[str]:
    """The ``terramem replay`` arguments for one drive."""
    argv = ["replay", log_path, "--partial", out_path, "--seed", str(opts.seed)]
    if opts.robot is not None:
        argv += ["--robot", opts.robot]
    if opts.max_chips is not None:
        argv += ["--max-chips", str(opts.max_chips)]
    if opts.features is not None:
        argv += ["--features", opts.features]
    return argv


def replay_drive(log: str, log_path: str, opts: ToolOptions) -> Tuple[ReplayResult, bytes]:
    """Map task: replay one drive; return its outcome and its partial's bytes.

    The bytes are empty unless the outcome's status is ``ok``. Raises
    :class:`TerramemKilled` if terramem died by a signal, so Ray retries.
    """
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="terramem-fleet-replay-") as workdir:
        out_path = os.path.join(workdir, "drive.tmpart")
        run = run_tool(replay_argv(log_path, out_path, opts), opts, workdir)
        _raise_if_killed(run, f"replay of {log}")

        def result(status: str, message: str, header: Optional[PartialHeader] = None,
                   size: int = 0) -> ReplayResult:
            return ReplayResult(
                log=log, status=status, exit_code=run.returncode, message=message,
                stderr_tail=run.stderr_tail, header=header, node=node_name(),
                wall_seconds=time.monotonic() - started, partial_bytes=size,
            )

        if run.returncode == EXIT_NOTHING_USABLE:
            header = _header_or_none(out_path)
            return result(STATUS_NO_LABELS, _no_labels_message(run), header), b""
        if run.returncode != EXIT_OK:
            return result(STATUS_FAILED, f"{describe_returncode(run.returncode)}: {run.message}"
                          if run.returncode is not None else run.message), b""
        try:
            with open(out_path, "rb") as f:
                data = f.read()
            header = parse_header(data)
        except (OSError, PartialFormatError) as exc:
            return result(STATUS_FAILED, f"exit 0 but the partial is unusable: {exc}"), b""
        return result(STATUS_OK, "", header, len(data)), data


def _header_or_none(path: str) -> Optional[PartialHeader]:
    try:
        with open(path, "rb") as f:
            return parse_header(f.read())
    except (OSError, PartialFormatError):
        return None


def _no_labels_message(run: ToolRun) -> str:
    detail = run.message
    if detail == describe_returncode(run.returncode):
        return "no usable chips (exit 3)"
    return f"no usable chips (exit 3): {detail}"


def _parts_named(run: ToolRun, paths: Sequence[str]) -> str:
    """For each temp part file the failure's stderr names, the drives it holds."""
    text = "\n".join(run.stderr_tail)
    named = []
    for path in paths:
        if os.path.basename(path) not in text:
            continue
        header = _header_or_none(path)
        drives = ", ".join(d.log for d in header.drives) if header is not None else "unreadable header"
        named.append(f"{os.path.basename(path)} holds {drives or 'no drive'}")
    return f" [{'; '.join(named)}]" if named else ""


def merge_argv(parts: Sequence[str], out_path: str, opts: ToolOptions) -> List[str]:
    """The ``terramem merge --partial`` arguments for one reduce step."""
    argv = ["merge", *parts, "--partial", out_path, "--seed", str(opts.seed)]
    if opts.max_chips is not None:
        argv += ["--max-chips", str(opts.max_chips)]
    return argv


def merge_parts(opts: ToolOptions, *parts: bytes) -> Tuple[MergeResult, bytes]:
    """Reduce task: merge partials (as bytes) into one; return its summary and bytes.

    Raises :class:`TerramemKilled` (retried) or :class:`MergeFailed` (not retried).
    """
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="terramem-fleet-merge-") as workdir:
        paths = []
        for i, data in enumerate(parts):
            path = os.path.join(workdir, f"part-{i:03d}.tmpart")
            with open(path, "wb") as f:
                f.write(data)
            paths.append(path)
        out_path = os.path.join(workdir, "merged.tmpart")
        run = run_tool(merge_argv(paths, out_path, opts), opts, workdir)
        _raise_if_killed(run, "merge")
        if run.returncode != EXIT_OK:
            raise MergeFailed(
                f"terramem merge of {len(parts)} partials failed on {node_name()} "
                f"({describe_returncode(run.returncode)}): {run.message}{_parts_named(run, paths)}",
                run.returncode, run.stderr_tail,
            )
        try:
            with open(out_path, "rb") as f:
                data = f.read()
            header = parse_header(data)
        except (OSError, PartialFormatError) as exc:
            raise MergeFailed(f"terramem merge exited 0 but its output is unusable: {exc}") from exc
    result = MergeResult(
        inputs=len(parts), header=header, node=node_name(),
        wall_seconds=time.monotonic() - started, partial_bytes=len(data),
    )
    return result, data


def bank_argv(part: str, bank: str, opts: ToolOptions, clusters: Optional[int]) -> List[str]:
    """The final ``terramem merge --bank`` arguments."""
    argv = ["merge", part, "--bank", bank, "--seed", str(opts.seed)]
    if clusters is not None:
        argv += ["--clusters", str(clusters)]
    if opts.max_chips is not None:
        argv += ["--max-chips", str(opts.max_chips)]
    return argv


def build_bank(data: bytes, bank: str, opts: ToolOptions, clusters: Optional[int]) -> ToolRun:
    """Driver side: write the last partial to a temp file and build the bank folder."""
    with tempfile.TemporaryDirectory(prefix="terramem-fleet-bank-") as workdir:
        part = os.path.join(workdir, "final.tmpart")
        with open(part, "wb") as f:
            f.write(data)
        return run_tool(bank_argv(part, bank, opts, clusters), opts, workdir)


def forwarded_env(environ: Mapping[str, str]) -> Dict[str, str]:
    """The driver's variables that are passed on to every terramem process.

    These are ``TERRAMEM_*``, ``RUST_LOG``, ``RUST_BACKTRACE`` and
    ``RAYON_NUM_THREADS``; nothing else of the driver's environment reaches
    the workers.
    """
    keep = {"RUST_LOG", "RUST_BACKTRACE", "RAYON_NUM_THREADS"}
    return {k: v for k, v in sorted(environ.items()) if k.startswith("TERRAMEM_") or k in keep}
