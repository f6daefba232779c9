#!/usr/bin/env python3
"""A stand-in for the terramem binary, implementing just its fleet interface.

replay LOG --partial OUT [--seed S] [--robot F] [--max-chips K] [--features L]
    Reads LOG (a file, or a rosbag2 folder's metadata.yaml). Content starting
    with CORRUPT: exit 1 with "terramem: cannot read LOG: ..." on stderr.
    Starting with NOLABELS: writes an empty partial and exits 3. Starting
    with BADROWS: writes a partial that merge rejects, exits 0. Otherwise
    writes a partial with chips_labelled taken from "chips=N" in the content
    (default 10), 20 s of log and 8 row bytes per chip.
merge PART... --partial OUT [--max-chips K]
merge PART... --bank DIR [--clusters N] [--seed S] [--max-chips K]
    Sums chips_seen and rows, concatenates drives and rows. --bank writes
    DIR/bank.json (exit 3 if there are no rows). A part that is not a partial:
    exit 1 naming it (so does a part whose header has "fake_corrupt_rows": true).

Test hooks (environment):
    TERRAMEM_FAKE_KILL=parent|self with TERRAMEM_FAKE_MARKERS=DIR: the first
        replay of each drive SIGKILLs its parent (the Ray worker) or itself.
    TERRAMEM_FAKE_SLEEP=SECONDS: replay sleeps first.
    TERRAMEM_FAKE_CALLS=FILE: each call appends a line to FILE: "replay LOG", or
        "merge" and all its arguments.
"""

import hashlib
import json
import os
import re
import signal
import struct
import sys
import time

MAGIC = b"TMPART\x00\x00"


def fail(message, code=1):
    sys.stderr.write("terramem: " + message + "\n")
    sys.exit(code)


def options(args):
    positional, flags = [], {}
    i = 0
    while i < len(args):
        if args[i].startswith("--"):
            if i + 1 >= len(args):
                fail("usage: " + args[i] + " needs a value", 2)
            flags[args[i]] = args[i + 1]
            i += 2
        else:
            positional.append(args[i])
            i += 1
    return positional, flags


def write_partial(path, header, rows):
    body = json.dumps(header).encode("utf-8")
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(MAGIC + struct.pack("<II", 1, len(body)) + body + rows)
    os.replace(tmp, path)


def read_partial(path):
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as err:
        fail("cannot read part %s: %s" % (path, err))
    if len(data) < 16 or data[:8] != MAGIC:
        fail("bad part %s: not a partial bank" % path)
    (length,) = struct.unpack("<I", data[12:16])
    try:
        header = json.loads(data[16:16 + length].decode("utf-8"))
    except ValueError as err:
        fail("bad part %s: header: %s" % (path, err))
    if header.get("fake_corrupt_rows"):
        fail("bad part %s: rows are corrupt" % path)
    return header, data[16 + length:]


def log_call(command, arg):
    calls = os.environ.get("TERRAMEM_FAKE_CALLS")
    if calls:
        with open(calls, "a") as f:
            f.write("%s %s\n" % (command, arg))


def maybe_kill(log):
    mode = os.environ.get("TERRAMEM_FAKE_KILL")
    markers = os.environ.get("TERRAMEM_FAKE_MARKERS")
    if not mode or not markers:
        return
    marker = os.path.join(markers, hashlib.sha1(log.encode("utf-8")).hexdigest())
    if os.path.exists(marker):
        return
    with open(marker, "w") as f:
        f.write(log + "\n")
    if mode == "parent":
        os.kill(os.getppid(), signal.SIGKILL)
        time.sleep(1.0)
        fail("parent still alive after SIGKILL")
    os.kill(os.getpid(), signal.SIGKILL)


def replay(args):
    positional, flags = options(args)
    if len(positional) != 1 or "--partial" not in flags:
        fail("usage: terramem replay LOG --partial OUT", 2)
    log = positional[0]
    out = flags["--partial"]
    log_call("replay", log)
    maybe_kill(log)
    time.sleep(float(os.environ.get("TERRAMEM_FAKE_SLEEP", "0")))
    source = os.path.join(log, "metadata.yaml") if os.path.isdir(log) else log
    try:
        with open(source, "rb") as f:
            content = f.read()
    except OSError as err:
        fail("cannot read %s: %s" % (log, err))
    if content.startswith(b"CORRUPT"):
        sys.stderr.write("reading %s\n" % log)
        fail("cannot read %s: bad MCAP magic" % log)
    if content.startswith(b"NOLABELS"):
        header = {"format_version": 1, "chips_seen": 0, "rows": 0,
                  "drives": [{"log": log, "seconds": 20.0, "frames": 100, "chips_labelled": 0}]}
        write_partial(out, header, b"")
        fail("%s: no chip got a label" % log, 3)
    bad_rows = content.startswith(b"BADROWS")
    found = re.search(rb"chips=(\d+)", content)
    chips = int(found.group(1)) if found else 10
    rows = chips
    if "--max-chips" in flags:
        rows = min(rows, int(flags["--max-chips"]))
    header = {"format_version": 1, "chips_seen": chips, "rows": rows, "seed": flags.get("--seed"),
              "drives": [{"log": log, "seconds": 20.0, "frames": 100, "chips_labelled": chips}],
              "unknown_key": {"ignored": True}, "fake_corrupt_rows": bad_rows}
    write_partial(out, header, b"ROW-BYTE" * rows)


def merge(args):
    positional, flags = options(args)
    if not positional or ("--partial" in flags) == ("--bank" in flags):
        fail("usage: terramem merge PART... (--partial OUT | --bank DIR)", 2)
    log_call("merge", " ".join(args))
    chips_seen, rows, drives, row_bytes = 0, 0, [], b""
    for part in positional:
        header, body = read_partial(part)
        chips_seen += header.get("chips_seen", 0)
        rows += header.get("rows", 0)
        drives += header.get("drives", [])
        row_bytes += body
    header = {"format_version": 1, "chips_seen": chips_seen, "rows": rows, "drives": drives}
    if "--partial" in flags:
        write_partial(flags["--partial"], header, row_bytes)
        return
    if rows == 0:
        fail("nothing to build: no rows", 3)
    bank = flags["--bank"]
    os.makedirs(bank, exist_ok=True)
    header["clusters"] = flags.get("--clusters")
    header["seed"] = flags.get("--seed")
    header["max_chips"] = flags.get("--max-chips")
    with open(os.path.join(bank, "bank.json"), "w") as f:
        json.dump(header, f)


def main():
    if len(sys.argv) < 2:
        fail("usage: terramem COMMAND ...", 2)
    command, args = sys.argv[1], sys.argv[2:]
    if command == "replay":
        replay(args)
    elif command == "merge":
        merge(args)
    else:
        fail("unknown command " + command, 2)


if __name__ == "__main__":
    main()
