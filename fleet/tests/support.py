"""Shared test helpers: the fake terramem, drive logs, reading a bank."""

from __future__ import annotations

import io
import json
import os
import shutil
import stat
import sys
from contextlib import redirect_stderr, redirect_stdout
from typing import Any, Dict, List, Optional, Sequence, Tuple

TESTS = os.path.dirname(os.path.abspath(__file__))
FLEET = os.path.dirname(TESTS)

# Test the source tree, whether or not the package is installed.
if FLEET not in sys.path:
    sys.path.insert(0, FLEET)


def install_fake(folder: str) -> str:
    """Copy the fake terramem into ``folder`` as an executable named terramem."""
    path = os.path.join(folder, "terramem")
    shutil.copyfile(os.path.join(TESTS, "fake_terramem.py"), path)
    os.chmod(path, os.stat(path).st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
    return path


def make_logs(folder: str, count: int, corrupt: Sequence[int] = (), no_labels: Sequence[int] = (),
              chips: Optional[Sequence[int]] = None, bad_rows: Sequence[int] = ()) -> List[str]:
    """Write ``count`` fake MCAP logs; return their paths. Drive i has ``chips[i]`` chips."""
    os.makedirs(folder, exist_ok=True)
    paths = []
    for i in range(count):
        path = os.path.join(folder, f"drive-{i:03d}.mcap")
        with open(path, "w") as f:
            if i in corrupt:
                f.write("CORRUPT bytes\n")
            elif i in no_labels:
                f.write("NOLABELS\n")
            elif i in bad_rows:
                f.write("BADROWS chips=5\n")
            else:
                f.write(f"DRIVE {i} chips={chips[i] if chips else 10 + i}\n")
        paths.append(path)
    return paths


def read_bank(bank: str) -> Dict[str, Any]:
    """The fake terramem's bank.json in ``bank``."""
    with open(os.path.join(bank, "bank.json")) as f:
        return json.load(f)


def run_main(argv: Sequence[str]) -> Tuple[int, str, str]:
    """Run the CLI in this process; return (exit code, stdout, stderr)."""
    from terramem_fleet.cli import main

    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


def subprocess_env(extra: Optional[Dict[str, str]] = None) -> Dict[str, str]:
    """An environment for ``python -m terramem_fleet`` that imports the source tree."""
    env = dict(os.environ)
    env["PYTHONPATH"] = FLEET + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.pop("RAY_ADDRESS", None)
    env.update(extra or {})
    return env
