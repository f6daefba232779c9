"""The end-of-build summary: numbers, failures, exit code; as text and JSON."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Dict, List, Optional

from .tasks import STATUS_OK

if TYPE_CHECKING:  # build imports ray; the CLI imports this module before it needs ray
    from .build import BuildReport

EXIT_OK = 0
EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_SOME_FAILED = 3
EXIT_INTERRUPTED = 130


@dataclass
class Failure:
    """One drive that did not make it into the bank."""

    log: str
    status: str
    """``failed`` or ``no_labels``."""
    exit_code: Optional[int]
    message: str
    node: str
    stderr_tail: List[str] = field(default_factory=list)


@dataclass
class Summary:
    """What a build did; :meth:`to_json` is what ``--json`` writes."""

    bank: str
    bank_built: bool
    exit_code: int
    drives_total: int
    drives_ok: int
    drives_failed: int
    log_seconds: float
    """Seconds of log over the drives whose partial was read (ok or no labels)."""
    chips_labelled: int
    """Sum of ``chips_seen`` over the drives that went into the bank."""
    chips_in_sample: int
    """``rows`` of the final merged partial."""
    drives_in_bank: int
    """Drives listed in the final merged partial's header."""
    merges: int
    wall_seconds: float
    """The whole command, Ray's startup included."""
    build_seconds: float
    """From the first task to the bank built."""
    failures: List[Failure]
    error: Optional[str] = None
    error_tail: List[str] = field(default_factory=list)

    @property
    def log_hours(self) -> float:
        """Hours of log."""
        return self.log_seconds / 3600.0

    @property
    def drives_per_minute(self) -> float:
        """Drives finished (ok or not) per minute of :attr:`build_seconds`."""
        if self.build_seconds <= 0:
            return 0.0
        return self.drives_total * 60.0 / self.build_seconds

    @classmethod
    def from_report(cls, report: "BuildReport", bank: str, wall_seconds: float) -> "Summary":
        """Count up a build report."""
        ok = [r for r in report.results.values() if r.status == STATUS_OK]
        failures = []
        for drive in report.drives:
            result = report.results.get(drive.index)
            if result is None:
                failures.append(Failure(drive.path, "failed", None, "not run", ""))
            elif result.status != STATUS_OK:
                failures.append(Failure(
                    log=result.log, status=result.status, exit_code=result.exit_code,
                    message=result.message, node=result.node, stderr_tail=list(result.stderr_tail),
                ))
        final = report.final_header
        if not ok or not report.bank_built:
            code = EXIT_ERROR
        elif failures:
            code = EXIT_SOME_FAILED
        else:
            code = EXIT_OK
        return cls(
            bank=os.path.abspath(bank),
            bank_built=report.bank_built,
            exit_code=code,
            drives_total=len(report.drives),
            drives_ok=len(ok),
            drives_failed=len(report.drives) - len(ok),
            log_seconds=sum(r.header.seconds for r in report.results.values() if r.header is not None),
            chips_labelled=sum(r.header.chips_seen for r in ok if r.header is not None),
            chips_in_sample=final.rows if final is not None else 0,
            drives_in_bank=len(final.drives) if final is not None else 0,
            merges=report.merges,
            wall_seconds=wall_seconds,
            build_seconds=report.build_seconds,
            failures=failures,
            error=report.error,
            error_tail=list(report.error_tail),
        )

    def to_json(self) -> Dict[str, Any]:
        """The summary as a JSON object."""
        return {
            "bank": self.bank,
            "bank_built": self.bank_built,
            "exit_code": self.exit_code,
            "drives": {"total": self.drives_total, "ok": self.drives_ok, "failed": self.drives_failed},
            "log_seconds": round(self.log_seconds, 3),
            "log_hours": round(self.log_hours, 6),
            "chips_labelled": self.chips_labelled,
            "chips_in_sample": self.chips_in_sample,
            "drives_in_bank": self.drives_in_bank,
            "merge_tasks": self.merges,
            "wall_seconds": round(self.wall_seconds, 3),
            "build_seconds": round(self.build_seconds, 3),
            "drives_per_minute": round(self.drives_per_minute, 3),
            "failures": [
                {
                    "log": f.log, "status": f.status, "exit_code": f.exit_code,
                    "message": f.message, "node": f.node, "stderr_tail": f.stderr_tail,
                }
                for f in self.failures
            ],
            "error": self.error,
            "error_stderr_tail": self.error_tail,
        }

    def write_json(self, path: str) -> None:
        """Write :meth:`to_json` to ``path``."""
        with open(path, "w", encoding="utf-8") as f:
            json.dump(self.to_json(), f, indent=2)
            f.write("\n")

    def render(self) -> str:
        """The summary as text for stdout."""
        if self.bank_built:
            head = f"terramem-fleet: bank built at {self.bank}"
        else:
            head = f"terramem-fleet: NO bank built ({self.error or 'unknown error'})"
        lines = [
            head,
            f"  drives         {self.drives_ok} ok, {self.drives_failed} failed, {self.drives_total} in all"
            f" ({self.drives_in_bank} in the bank)",
            f"  log            {self.log_hours:.2f} h ({self.log_seconds:.1f} s)",
            f"  chips          {self.chips_labelled} labelled, {self.chips_in_sample} in the merged sample",
            f"  wall time      {self.wall_seconds:.1f} s, {self.build_seconds:.1f} s of it building"
            f" ({self.drives_per_minute:.1f} drives/min, {self.merges} merge tasks)",
        ]
        if self.failures:
            lines.append(f"  failures ({len(self.failures)}):")
            for f in self.failures:
                where = f" [{f.node}]" if f.node else ""
                lines.append(f"    {f.log}: {f.message}{where}")
        if self.error and self.error_tail:
            lines.append("  last stderr lines of the failed merge:")
            lines += [f"    | {line}" for line in self.error_tail]
        return "\n".join(lines)
