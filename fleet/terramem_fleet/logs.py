"""Finding the drive logs named by ``--logs``.

A drive log is either an MCAP file (``*.mcap``) or a rosbag2 folder (a folder
holding ``metadata.yaml``). Each ``--logs`` value is:

* a rosbag2 folder: that one drive;
* any other folder: every ``*.mcap`` file directly in it, plus every direct
  subfolder holding ``metadata.yaml``, sorted by name;
* an existing file: that file, whatever its name;
* otherwise a glob pattern (``**`` recurses): every matching file, and every
  matching folder that is a rosbag2 folder, sorted.

A value that yields no drive is an error, so a typo is never a silent no-op.
The same log named twice (by any path) is kept once, at its first place.
"""

from __future__ import annotations

import glob
import os
from dataclasses import dataclass
from typing import Iterable, List


class NoLogsError(ValueError):
    """A ``--logs`` value matched no drive log."""


@dataclass(frozen=True)
class Drive:
    """One drive to replay."""

    index: int
    """Its place in the build (the tree reduce groups drives by this)."""
    path: str
    """The path as found from the user's ``--logs`` value, for reports."""
    abspath: str
    """The absolute path handed to ``terramem replay`` on a worker."""


def is_rosbag2(path: str) -> bool:
    """True if ``path`` is a folder holding ``metadata.yaml``."""
    return os.path.isfile(os.path.join(path, "metadata.yaml"))


def _in_folder(folder: str) -> List[str]:
    found = []
    for name in sorted(os.listdir(folder)):
        path = os.path.join(folder, name)
        if os.path.isdir(path):
            if is_rosbag2(path):
                found.append(path)
        elif name.endswith(".mcap") and os.path.isfile(path):
            found.append(path)
    return found


def _expand(spec: str) -> List[str]:
    if os.path.isdir(spec):
        return [spec] if is_rosbag2(spec) else _in_folder(spec)
    if os.path.isfile(spec):
        return [spec]
    found = []
    for path in sorted(glob.glob(spec, recursive=True)):
        if os.path.isfile(path) or (os.path.isdir(path) and is_rosbag2(path)):
            found.append(path)
    return found


def discover(specs: Iterable[str]) -> List[Drive]:
    """Resolve ``--logs`` values into drives, in order, without duplicates.

    Raises :class:`NoLogsError` naming the first value that matched nothing.
    """
    drives: List[Drive] = []
    seen = set()
    for spec in specs:
        found = _expand(spec)
        if not found:
            if glob.has_magic(spec):
                raise NoLogsError(f"--logs {spec!r}: the pattern matched no drive log")
            if os.path.isdir(spec):
                raise NoLogsError(
                    f"--logs {spec!r}: the folder has no *.mcap file and no rosbag2 "
                    "subfolder (one holding metadata.yaml)"
                )
            raise NoLogsError(f"--logs {spec!r}: no such file or folder")
        for path in found:
            key = os.path.realpath(path)
            if key in seen:
                continue
            seen.add(key)
            drives.append(Drive(index=len(drives), path=path, abspath=os.path.abspath(path)))
    return drives
