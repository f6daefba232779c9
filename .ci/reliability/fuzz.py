#!/usr/bin/env python3
"""Reliability: terramem on damaged logs must fail cleanly, never panic, hang or crash.

usage: fuzz.py BIN WORKDIR [--seed N] [--cases N] [--jobs N] [--timeout S] [--only SUBSTR]
                           [--keep] [--list]

README
------
What it checks. From one small simulated drive (`BIN simulate --seconds 6 --seed 5 --size
160x120`) and a bank built from it (`BIN replay --clusters 8`), this derives a corpus of
damaged logs, deterministic from --seed:

* MCAP, from three sources: the drive as simulated (one zstd chunk), the same messages
  rewritten unchunked without CRCs (so damage reaches the message payloads, not just a chunk's
  CRC) and rewritten as 32 KiB lz4 chunks without CRCs (several chunks; damage reaches lz4 and
  the records a damaged chunk decompresses to).
  Damage: truncation (empty, inside the magic and the header, random offsets, the last few
  bytes), 1 / 8 / 64 flipped bytes, a run of noise overwritten or inserted in the middle, and
  structure-aware damage: absurd record / string / chunk lengths, footer and summary offsets
  pointing anywhere, a damaged robot.toml attachment, count bombs in CDR payloads (a TF
  message claiming 4 billion transforms, a CameraInfo of 4294967295 x 4294967295 pixels...),
  extreme or backwards log times and header stamps, NaN / inf readings.
* rosbag2 sqlite3 folders, written by tests/interop/make_ros_fixtures.py (Python's
  `rosbags`; variants realsense_sqlite3 and sqlite3_zstd_message): truncated and byte-flipped
  .db3 files, `messages.data` blobs truncated / emptied / replaced by noise / given count
  bombs / NaNs / extreme stamps (via Python's sqlite3 module), extreme and backwards
  `messages.timestamp`, rows pointing at no topic, an unknown message type, and the folder's
  metadata.yaml missing, truncated, replaced by garbage or naming a missing .db3.

Each case goes through `inspect`, `labels --out`, `eval --bank`, `run --bank COPY --learn off`
and `run --bank FRESH` (learning from a cold start), each with a timeout (default 60 s) and a
4 GiB address-space cap (`ulimit -v`: a runaway allocation aborts at once instead of eating
the machine's memory). A command passes when it did not panic ("panicked at" /
"RUST_BACKTRACE" on stderr, exit 101), was not killed by a signal (e.g. SIGABRT after "memory
allocation of N bytes failed"), did not time out, and either exited 0, or exited 1 (error) or
3 (finished, but some input was skipped or lost: src/main.rs) with stderr that reports it: a
line of main's `terramem: ...`, `warning:`, `note:`, `skipped N bad messages`, tracing's WARN
/ ERROR, naming the file or a problem. A summary alone (`run`'s "frames: ... checkpoints: ...")
does not count. Exit 2 (usage) or any other code fails. Besides: `labels` that succeeds
leaves its --out file (valid JSON Lines) and no .part file; `run --learn off` leaves the bank
byte for byte as it was; a bank that `run --bank FRESH` wrote must load (`eval` with it on
the undamaged drive). Every pristine source must pass every command with exit 0, so a harness
mistake cannot pass as robustness.

Bugs this found are kept as fixed cases, run whatever the seed (KNOWN_BUGS, KNOWN_MCAP_BUGS
below: `*-known-*` cases); the script fails until they are fixed.

Prints one line per case (name, each command's exit code, the first error line), one more
line per failing command (why), then a summary: per command the exit codes, how the non-zero
exits named their cause, and the failures grouped by command and kind, the first two of each
with the full command and stderr. Exits 1 if any command failed. A failing case's files stay
in WORKDIR/cases and WORKDIR/runs (all of them with --keep).

How long: the default 600 random cases plus 23 fixed ones (about 3100 commands) take 2 to 3
minutes on the 2-core CI machine with --jobs 2 (the default): 3 min 7 s measured while another
cargo build shared the machine, 1 min 44 s for 500 cases under a lighter load; the sources take
about 5 s. --cases N takes the fixed cases (pristine sources, metadata.yaml and .db3 variants,
known bugs) and the first N seeded random ones (3/5 MCAP, 2/5 rosbag2), so a larger N is a
superset of a smaller one.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import hashlib
import json
import os
import random
import re
import shutil
import signal
import sqlite3
import struct
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
MAKE_ROS = REPO / "tests" / "interop" / "make_ros_fixtures.py"
ROS_VARIANTS = ("realsense_sqlite3", "sqlite3_zstd_message")
MEM_CAP_KB = 4 * 1024 * 1024  # ulimit -v: 4 GiB of address space per command
PANIC_MARKS = ("panicked at", "RUST_BACKTRACE")
OK_FAIL_CODES = (1, 3)  # src/main.rs: 1 error, 3 finished but some input skipped or lost
PROBLEM_WORDS = ("corrupt", "truncat", "invalid", "malformed", "missing", "not a", "cannot",
                 "can't", "could not", "failed", "error", "unexpected", "bad ", "unknown",
                 "unsupported", "no such", "skipped", "too large", "absurd", "empty")

# ---------------------------------------------------------------------------------------------
# Running the binary
# ---------------------------------------------------------------------------------------------


@dataclass
class Result:
    cmd: list
    rc: int | None  # None: timed out
    out: str
    err: str
    secs: float


def run_bin(cmd, timeout, cwd=None) -> Result:
    """Runs cmd under `ulimit -v`, in its own process group, killed whole on timeout."""
    env = dict(os.environ)
    env.pop("RUST_BACKTRACE", None)
    env.pop("TERRAMEM_LOG", None)
    env["NO_COLOR"] = "1"
    wrapped = ["sh", "-c", f'ulimit -v {MEM_CAP_KB} && exec "$0" "$@"'] + [str(c) for c in cmd]
    t0 = time.monotonic()
    p = subprocess.Popen(wrapped, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=cwd,
                         env=env, start_new_session=True, stdin=subprocess.DEVNULL)
    try:
        out, err = p.communicate(timeout=timeout)
        rc = p.returncode
    except subprocess.TimeoutExpired:
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        out, err = p.communicate()
        rc = None
    return Result([str(c) for c in cmd], rc,
                  out.decode("utf-8", "replace"), err.decode("utf-8", "replace"),
                  time.monotonic() - t0)


def must(cmd, what, timeout=600):
    r = run_bin(cmd, timeout)
    if r.rc != 0:
        sys.exit(f"fuzz.py: {what} failed (exit {r.rc}): {' '.join(r.cmd)}\n{r.err[-3000:]}")
    return r


TRACING_TIME = re.compile(r"^\d{4}-\d\d-\d\dT[\d:.]+Z\s+")


def first_error_line(err: str) -> str:
    lines = [TRACING_TIME.sub("", l.strip()) for l in err.splitlines() if l.strip()]
    for l in lines:
        if any(m in l for m in PANIC_MARKS) or l.startswith(("terramem:", "error", "warning:",
                                                              "memory allocation")):
            return l
    for l in lines:
        low = l.lower()
        if any(w in low for w in PROBLEM_WORDS):
            return l
    return lines[0] if lines else ""


def short(line: str, case) -> str:
    """An error line for the log: the case's path as its name, tracing's time stamp dropped."""
    return TRACING_TIME.sub("", line.replace(str(case.log), case.log.name))[:160]


def signal_name(rc: int) -> str:
    try:
        return signal.Signals(-rc).name
    except ValueError:
        return f"signal {-rc}"


def judge(r: Result, names) -> str | None:
    """None when the command behaved; else why not."""
    if r.rc is None:
        return f"hang: no exit after {r.secs:.0f} s (killed)"
    if r.rc < 0:
        return f"killed by {signal_name(r.rc)}"
    if any(m in r.err for m in PANIC_MARKS) or r.rc == 101:
        return "panic"
    if r.rc == 0:
        return None
    if r.rc not in OK_FAIL_CODES:
        return f"unexpected exit code {r.rc}"
    if not r.err.strip():
        return f"exit {r.rc} with an empty stderr"
    lines = error_lines(r.err)
    if any(n and n in l for l in lines for n in names):
        NAMED["file"] += 1
        return None
    if any(w in l.lower() for l in lines for w in PROBLEM_WORDS):
        NAMED["problem only"] += 1
        if len(PROBLEM_ONLY) < 5:
            PROBLEM_ONLY.append(f"{r.cmd[1]} exit {r.rc}: {first_error_line(r.err)[:200]}")
        return None
    if not lines:
        return f"exit {r.rc}, but stderr has no error or warning line, only: {one_line(r.err)}"
    return f"exit {r.rc}, but stderr names neither the file nor a problem"


def error_lines(err: str):
    """The lines of stderr that report something: `terramem: ...` (main's error), `warning:`,
    `note:`, `error...`, `skipped N bad messages`, tracing's WARN / ERROR lines; not summaries
    (`learning work dropped: 0 (... 0 skipped)` names no problem)."""
    out = []
    for l in err.splitlines():
        s = l.strip()
        if s.startswith(("terramem:", "warning:", "error", "note:", "skipped ",
                         "memory allocation", "input ended with an error")) \
                or " WARN " in s[:48] or " ERROR " in s[:48]:
            out.append(s)
    return out


def one_line(err: str) -> str:
    s = " | ".join(l.strip() for l in err.strip().splitlines()[:3])
    return s[:120] + " ..."


NAMED = {"file": 0, "problem only": 0}  # how the non-zero exits that passed named it
PROBLEM_ONLY = []  # a few of those that named only the problem


# ---------------------------------------------------------------------------------------------
# MCAP structure (stdlib only): records, channels, message records
# ---------------------------------------------------------------------------------------------
OP = {"header": 0x01, "footer": 0x02, "schema": 0x03, "channel": 0x04, "message": 0x05,
      "chunk": 0x06, "message_index": 0x07, "chunk_index": 0x08, "attachment": 0x09,
      "attachment_index": 0x0A, "statistics": 0x0B, "metadata": 0x0C,
      "metadata_index": 0x0D, "summary_offset": 0x0E, "data_end": 0x0F}


def mcap_records(b: bytes):
    """[(offset, opcode, body length)] from after the magic, through the footer."""
    out, pos = [], 8
    while pos + 9 <= len(b):
        op = b[pos]
        ln = struct.unpack_from("<Q", b, pos + 1)[0]
        out.append((pos, op, ln))
        if op == OP["footer"] or pos + 9 + ln > len(b):
            break
        pos += 9 + ln
    return out


def mcap_channels(b: bytes, recs):
    """{channel id: topic} of the top-level channel records."""
    chans = {}
    for pos, op, _ln in recs:
        if op == OP["channel"]:
            cid, _sid, tl = struct.unpack_from("<HHI", b, pos + 9)
            chans.setdefault(cid, b[pos + 17:pos + 17 + tl].decode("utf-8", "replace"))
    return chans


# ---------------------------------------------------------------------------------------------
# CDR payload mutations (shared by MCAP messages and rosbag2 blobs)
# ---------------------------------------------------------------------------------------------


def cdr_align(pos: int, n: int) -> int:
    """Aligns `pos` (an offset in the whole payload) to n, CDR's origin after the 4-byte
    encapsulation header."""
    rel = pos - 4
    return 4 + (rel + n - 1) // n * n


def cdr_header_end(d: bytes) -> int | None:
    """End of a leading std_msgs/Header (stamp, frame_id), or None if it does not fit."""
    if len(d) < 16:
        return None
    n = struct.unpack_from("<I", d, 12)[0]
    end = 16 + n
    return end if end <= len(d) else None


def put_u32(d: bytearray, at: int, v: int) -> bool:
    if 0 <= at and at + 4 <= len(d):
        struct.pack_into("<I", d, at, v & 0xFFFFFFFF)
        return True
    return False


def cdr_mutate(d: bytes, kind: str, rng: random.Random, topic_type: str) -> bytes:
    """One CDR-aware mutation of a payload; falls back to a random u32 bomb when the layout
    does not fit."""
    b = bytearray(d)
    bomb = rng.choice([0xFFFFFFFF, 0x7FFFFFFF, 0x10000000, 0x00FFFFFF])
    he = cdr_header_end(d)
    if kind == "count-bomb":
        t = topic_type
        if "TFMessage" in t:
            put_u32(b, 4, bomb)  # transforms count
        elif he is not None and "JointState" in t:
            put_u32(b, cdr_align(he, 4), bomb)  # name count
        elif he is not None and "CompressedImage" in t:
            at = cdr_align(he, 4)
            if at + 4 <= len(b):
                fl = struct.unpack_from("<I", b, at)[0]
                at2 = cdr_align(at + 4 + fl, 4)
                put_u32(b, at2 if rng.random() < 0.7 else at, bomb)  # data count or format
        elif he is not None and "CameraInfo" in t:
            at = cdr_align(he, 4)
            put_u32(b, at, bomb)  # height
            put_u32(b, at + 4, bomb)  # width
        elif he is not None and rng.random() < 0.5:
            put_u32(b, 12, bomb)  # frame_id length
        else:
            put_u32(b, 4 + 4 * rng.randrange(max(1, (len(b) - 4) // 4)), bomb)
    elif kind == "frame-id-bomb":
        put_u32(b, 12, bomb)
    elif kind == "u32-bombs":
        for _ in range(rng.choice([1, 3, 10])):
            put_u32(b, 4 + 4 * rng.randrange(max(1, (len(b) - 4) // 4)), bomb)
    elif kind == "nan":
        vals = [float("nan"), float("inf"), float("-inf"), 1e308, -1e308, 5e-324]
        if len(b) >= 16:
            start = he if he is not None else 4
            slots = [p for p in range(cdr_align(start, 8), len(b) - 7, 8)]
            for p in rng.sample(slots, min(len(slots), rng.choice([1, 4, 64]))):
                struct.pack_into("<d", b, p, rng.choice(vals))
    elif kind == "stamp":
        if len(b) >= 12:
            sec = rng.choice([0, 1, 0x7FFFFFFF, -0x80000000, -1])
            nsec = rng.choice([0, 999_999_999, 1_000_000_000, 0xFFFFFFFF])
            struct.pack_into("<iI", b, 4, sec, nsec)
    elif kind == "encapsulation":
        if len(b) >= 4:
            b[0:4] = bytes(rng.choice([[0, 0, 0, 0], [0, 0xFF, 0, 0], [0xFF] * 4, [0, 2, 0, 0]]))
    elif kind == "truncate":
        return bytes(b[:rng.randrange(0, max(1, len(b)))])
    elif kind == "empty":
        return b""
    elif kind == "noise":
        return rng.randbytes(len(b) if rng.random() < 0.5 else rng.randrange(1, 64))
    elif kind == "flip":
        for _ in range(rng.choice([1, 4, 16])):
            if b:
                b[rng.randrange(len(b))] ^= rng.randrange(1, 256)
    return bytes(b)


CDR_KINDS = ("count-bomb", "frame-id-bomb", "u32-bombs", "nan", "stamp", "encapsulation",
             "truncate", "empty", "noise", "flip")

# ---------------------------------------------------------------------------------------------
# The corpus
# ---------------------------------------------------------------------------------------------


@dataclass
class Case:
    name: str
    log: Path  # what the commands read (a file, or a rosbag2 folder)
    robot: Path | None = None  # --robot, for rosbag2 folders
    note: str = ""
    names: list = field(default_factory=list)  # strings an error may name


def flip_bytes(b: bytes, n: int, rng: random.Random, lo=0, hi=None) -> bytes:
    hi = len(b) if hi is None else hi
    out = bytearray(b)
    for p in rng.sample(range(lo, hi), min(n, hi - lo)):
        out[p] ^= rng.randrange(1, 256)
    return bytes(out)


class Corpus:
    def __init__(self, work: Path, seed: int):
        self.dir = work / "cases"
        self.seed = seed
        self.cases: list[Case] = []
        self.fixed: list[Case] = []

    # -- MCAP ----------------------------------------------------------------------------------
    def write_mcap(self, name, data: bytes, note, fixed=False):
        p = self.dir / f"{name}.mcap"
        p.write_bytes(data)
        c = Case(name, p, note=note, names=[p.name, str(p)])
        (self.fixed if fixed else self.cases).append(c)

    def mcap_random(self, src_name: str, b: bytes, n: int):
        """n seeded random mutations of MCAP bytes `b`: case i depends on (seed, source, i)
        only, so a larger n gives a superset."""
        recs = mcap_records(b)
        chans = mcap_channels(b, recs)
        msgs = [(p, ln) for p, op, ln in recs if op == OP["message"]]
        data_end = next((p for p, op, _ in recs if op == OP["data_end"]), len(b) - 8)
        kinds = ["trunc", "trunc-head", "trunc-tail", "flip1", "flip8", "flip64", "splice-over",
                 "splice-insert", "len-bomb", "struct"]
        if msgs:
            kinds += ["msg-cdr", "msg-cdr", "msg-time", "msg-channel", "msg-len"]
        for i in range(n):
            rng = random.Random(f"{self.seed}:{src_name}:{i}")
            k = kinds[i] if i < len(kinds) else rng.choice(kinds)
            tag, out = k, b
            if k == "trunc":
                at = rng.randrange(1, len(b))
                tag, out = f"trunc@{at}", b[:at]
            elif k == "trunc-head":
                at = rng.choice([0, 1, 4, 7, 8, 9, 12, 17, 30, rng.randrange(8, recs[1][0] + 9)])
                tag, out = f"trunc@{at}", b[:at]
            elif k == "trunc-tail":
                cut = rng.choice([1, 2, 5, 8, 9, 20, 28, rng.randrange(1, len(b) - data_end)])
                tag, out = f"trunc@{len(b) - cut}(-{cut})", b[:len(b) - cut]
            elif k.startswith("flip"):
                nflip = int(k[4:])
                s = rng.randrange(1 << 30)
                tag, out = f"flip{nflip}-s{s}", flip_bytes(b, nflip, random.Random(s))
            elif k == "splice-over":
                at = rng.randrange(len(b) // 5, len(b) * 4 // 5)
                ln = rng.choice([1, 16, 256, 4096])
                tag, out = f"noise-over@{at}+{ln}", b[:at] + rng.randbytes(ln) + b[at + ln:]
            elif k == "splice-insert":
                at = rng.randrange(len(b) // 5, len(b) * 4 // 5)
                ln = rng.choice([1, 7, 256, 4096])
                tag, out = f"noise-ins@{at}+{ln}", b[:at] + rng.randbytes(ln) + b[at:]
            elif k == "len-bomb":
                pos, op, _ = rng.choice(recs)
                v = rng.choice([2**64 - 1, 2**63, 2**32 + 5, 4 * len(b), 0])
                o = bytearray(b)
                struct.pack_into("<Q", o, pos + 1, v)
                tag, out = f"reclen-op{op:02x}@{pos}={v:#x}", bytes(o)
            elif k == "struct":
                tag, out = self.mcap_struct(b, recs, rng)
            elif k == "msg-cdr":
                cid_topics = sorted(set(chans.values()))
                topic = rng.choice(cid_topics) if cid_topics else ""
                kind = rng.choice(CDR_KINDS)
                o = bytearray(b)
                pick = [(p, ln) for p, ln in msgs
                        if chans.get(struct.unpack_from("<H", b, p + 9)[0]) == topic] or msgs
                share = rng.choice(["one", "tenth", "all"])
                chosen = {"one": pick[:1], "all": pick,
                          "tenth": rng.sample(pick, max(1, len(pick) // 10))}[share]
                ttype = topic_type_of(topic)
                sub = random.Random(rng.randrange(1 << 30))
                for p, ln in chosen:  # same-length mutations only (the records stay framed)
                    body = b[p + 9 + 22:p + 9 + ln]
                    nd = cdr_mutate(body, kind, sub, ttype)
                    nd = (nd + b"\0" * len(body))[:len(body)]
                    o[p + 9 + 22:p + 9 + ln] = nd
                tag = f"msg-{kind}-{topic.strip('/').replace('/', '_')}-{share}"
                out = bytes(o)
            elif k == "msg-time":
                o = bytearray(b)
                chosen = rng.sample(msgs, max(1, len(msgs) // rng.choice([1, 10, 200])))
                mode = rng.choice(["max", "zero", "random", "reverse"])
                for j, (p, _ln) in enumerate(chosen):
                    t = {"max": 2**64 - 1, "zero": 0, "random": rng.randrange(2**64),
                         "reverse": 2**61 - j * 10**9}[mode]
                    struct.pack_into("<QQ", o, p + 9 + 6, t, t)
                tag, out = f"msg-logtime-{mode}-{len(chosen)}", bytes(o)
            elif k == "msg-channel":
                o = bytearray(b)
                chosen = rng.sample(msgs, max(1, len(msgs) // rng.choice([1, 10, 200])))
                for p, _ln in chosen:
                    struct.pack_into("<H", o, p + 9, rng.choice([0xFFFF, 999, 0]))
                tag, out = f"msg-channel-id-{len(chosen)}", bytes(o)
            elif k == "msg-len":
                p, ln = rng.choice(msgs)
                v = rng.choice([0, 1, 21, ln - 1, ln + 1, ln + 1000])
                o = bytearray(b)
                struct.pack_into("<Q", o, p + 1, v)
                tag, out = f"msg-reclen@{p}={v}", bytes(o)
            self.write_mcap(f"{src_name}-{i:03d}-{tag}", out, k)

    def mcap_struct(self, b, recs, rng):
        """A structure-aware mutation: lengths and offsets in the records that frame the
        file."""
        o = bytearray(b)
        by_op = {}
        for r in recs:
            by_op.setdefault(r[1], []).append(r)
        choices = []
        if OP["chunk"] in by_op:
            choices += ["chunk-usize", "chunk-csize", "chunk-comp"]
        if OP["channel"] in by_op or OP["schema"] in by_op:
            choices += ["str-bomb"]
        if OP["attachment"] in by_op:
            choices += ["attach-garbage", "attach-len"]
        if OP["footer"] in by_op:
            choices += ["footer-summary"]
        if OP["summary_offset"] in by_op:
            choices += ["summary-offset"]
        if OP["chunk_index"] in by_op:
            choices += ["chunk-index"]
        if OP["message_index"] in by_op:
            choices += ["msg-index"]
        if OP["schema"] in by_op:
            choices += ["schema-text"]
        k = rng.choice(choices)
        big = rng.choice([2**64 - 1, 2**62, 2**40, 2**32 + 1])
        if k == "chunk-usize":
            pos = rng.choice(by_op[OP["chunk"]])[0]
            v = rng.choice([big, 0, 1])
            struct.pack_into("<Q", o, pos + 9 + 16, v)
            return f"chunk-uncompressed-size={v:#x}", bytes(o)
        if k == "chunk-csize":
            pos = rng.choice(by_op[OP["chunk"]])[0]
            cl = struct.unpack_from("<I", b, pos + 9 + 28)[0]
            v = rng.choice([big, 0])
            struct.pack_into("<Q", o, pos + 9 + 32 + cl, v)
            return f"chunk-records-len={v:#x}", bytes(o)
        if k == "chunk-comp":
            pos = rng.choice(by_op[OP["chunk"]])[0]
            cl = struct.unpack_from("<I", b, pos + 9 + 28)[0]
            if cl:
                o[pos + 9 + 32:pos + 9 + 32 + cl] = b"x" * cl
                return "chunk-compression-unknown", bytes(o)
            struct.pack_into("<I", o, pos + 9 + 28, 0xFFFFFFFF)
            return "chunk-compression-len-bomb", bytes(o)
        if k == "str-bomb":
            pos, op, _ = rng.choice(by_op.get(OP["channel"], []) + by_op.get(OP["schema"], []))
            at = pos + 9 + (4 if op == OP["channel"] else 2)
            struct.pack_into("<I", o, at, rng.choice([0xFFFFFFFF, 0x7FFFFFF0, 1 << 20]))
            return f"string-len-bomb-op{op:02x}@{pos}", bytes(o)
        if k == "attach-garbage":
            pos, _op, ln = by_op[OP["attachment"]][0]
            # log_time, create_time, name, media_type, data (u64 length), crc
            at = pos + 9 + 16
            nl = struct.unpack_from("<I", b, at)[0]
            at += 4 + nl
            ml = struct.unpack_from("<I", b, at)[0]
            at += 4 + ml
            dl = struct.unpack_from("<Q", b, at)[0]
            at += 8
            junk = bytes(rng.choice(b"[]=\"'\n\t abcxyz0123456789.-{}#\xff\x00")
                         for _ in range(dl))
            o[at:at + dl] = junk
            struct.pack_into("<I", o, at + dl, 0)  # crc 0: not checked, so the TOML is read
            return "robot-attachment-garbage", bytes(o)
        if k == "attach-len":
            pos = by_op[OP["attachment"]][0][0]
            at = pos + 9 + 16
            nl = struct.unpack_from("<I", b, at)[0]
            at += 4 + nl
            ml = struct.unpack_from("<I", b, at)[0]
            at += 4 + ml
            struct.pack_into("<Q", o, at, big)
            return f"attachment-data-len={big:#x}", bytes(o)
        if k == "footer-summary":
            pos = by_op[OP["footer"]][0][0]
            v = rng.choice([big, len(b) - 5, 8, 9, rng.randrange(len(b))])
            struct.pack_into("<Q", o, pos + 9 + rng.choice([0, 8]), v)
            return f"footer-offset={v:#x}", bytes(o)
        if k == "summary-offset":
            pos = rng.choice(by_op[OP["summary_offset"]])[0]
            v = rng.choice([big, len(b) - 3, 0, rng.randrange(len(b))])
            struct.pack_into("<Q", o, pos + 9 + 1 + rng.choice([0, 8]), v)
            return f"summary-offset-record={v:#x}", bytes(o)
        if k == "chunk-index":
            pos = rng.choice(by_op[OP["chunk_index"]])[0]
            field_at = rng.choice([16, 24])  # chunk_start_offset, chunk_length
            v = rng.choice([big, 0, len(b) - 10, 9])
            struct.pack_into("<Q", o, pos + 9 + field_at, v)
            return f"chunk-index-{'start' if field_at == 16 else 'len'}={v:#x}", bytes(o)
        if k == "msg-index":
            pos = rng.choice(by_op[OP["message_index"]])[0]
            struct.pack_into("<I", o, pos + 9 + 2, rng.choice([0xFFFFFFFF, 17, 0]))
            return f"message-index-len@{pos}", bytes(o)
        if k == "schema-text":
            pos, _op, ln = rng.choice(by_op[OP["schema"]])
            nl = struct.unpack_from("<I", b, pos + 9 + 2)[0]
            at = pos + 9 + 2 + 4 + nl
            el = struct.unpack_from("<I", b, at)[0]
            at += 4 + el + 4
            end = pos + 9 + ln
            if end > at:
                o[at:end] = bytes(rng.choice(b"#=[]<> \nabc0123456789/_") for _ in range(end - at))
            return f"schema-text-garbage@{pos}", bytes(o)
        return "noop", b

    # -- known bugs: kept in the corpus whatever the seed ----------------------------------------
    def known_bugs(self, mcaps, bags):
        """Cases that broke terramem when this script was written (see KNOWN_BUGS)."""
        for name, (what, mutate) in KNOWN_MCAP_BUGS.items():
            for src in ("base", "lz4"):
                if src in mcaps:
                    b = bytearray(mcaps[src].read_bytes())
                    if mutate(b):
                        self.write_mcap(f"{src}-known-{name}", bytes(b), what, fixed=True)
        for name, (what, mutate) in KNOWN_BUGS.items():
            if "plain" in mcaps:
                b = bytearray(mcaps["plain"].read_bytes())
                recs = mcap_records(b)
                chans = mcap_channels(b, recs)
                msgs = [(p + 9 + 22, p + 9 + ln, chans.get(struct.unpack_from("<H", b, p + 9)[0]))
                        for p, op, ln in recs if op == OP["message"]]
                if mutate(lambda topic: [(lo, hi) for lo, hi, t in msgs if t == topic], b):
                    self.write_mcap(f"plain-known-{name}", bytes(b), what, fixed=True)
            for v, (folder, robot) in bags.items():
                if "zstd" in v:
                    continue
                d = self.bag_copy(folder, f"{v}-known-{name}")
                db3 = sorted(d.glob("*.db3"))[0]
                con = sqlite3.connect(db3)
                rows = {}
                for tname, mid, data in con.execute(
                        "SELECT t.name, m.id, m.data FROM messages m JOIN topics t "
                        "ON t.id = m.topic_id ORDER BY m.timestamp, m.id"):
                    rows.setdefault(tname, []).append((mid, bytearray(data)))
                blob = bytearray()
                spans, where = {}, []
                for tname, lst in rows.items():  # all payloads in one buffer, as for MCAP
                    for mid, data in lst:
                        where.append((mid, len(blob), len(blob) + len(data)))
                        spans.setdefault(tname, []).append((len(blob), len(blob) + len(data)))
                        blob += data
                if mutate(lambda topic: spans.get(topic, []), blob):
                    for mid, lo, hi in where:
                        con.execute("UPDATE messages SET data = ? WHERE id = ?",
                                    (bytes(blob[lo:hi]), mid))
                    con.commit()
                con.close()
                self.add_bag(f"{v}-known-{name}", d, robot, what, fixed=True)

    # -- rosbag2 sqlite3 -------------------------------------------------------------------------
    def bag_copy(self, src: Path, name: str) -> Path:
        dst = self.dir / name
        shutil.copytree(src, dst)
        return dst

    def add_bag(self, name, folder: Path, robot: Path, note, fixed=False):
        names = [folder.name, str(folder), "metadata.yaml", ".db3"]
        c = Case(name, folder, robot=robot, note=note, names=names)
        (self.fixed if fixed else self.cases).append(c)

    def bag_fixed(self, variant: str, src: Path, robot: Path):
        """The metadata.yaml and file-level cases: always run."""
        db3 = sorted(src.glob("*.db3*"))[0]
        meta = (src / "metadata.yaml").read_bytes()
        n = f"{variant}-meta-missing"
        d = self.bag_copy(src, n)
        (d / "metadata.yaml").unlink()
        self.add_bag(n, d, robot, "no metadata.yaml", fixed=True)
        n = f"{variant}-meta-truncated"
        d = self.bag_copy(src, n)
        (d / "metadata.yaml").write_bytes(meta[:len(meta) // 3])
        self.add_bag(n, d, robot, "metadata.yaml cut", fixed=True)
        n = f"{variant}-meta-garbage"
        d = self.bag_copy(src, n)
        (d / "metadata.yaml").write_bytes(b"\x00\xff: [ {\n\t- !!python/object\n" * 20)
        self.add_bag(n, d, robot, "metadata.yaml garbage", fixed=True)
        n = f"{variant}-meta-empty"
        d = self.bag_copy(src, n)
        (d / "metadata.yaml").write_bytes(b"")
        self.add_bag(n, d, robot, "metadata.yaml empty", fixed=True)
        n = f"{variant}-db3-missing"
        d = self.bag_copy(src, n)
        (d / db3.name).unlink()
        self.add_bag(n, d, robot, "the .db3 metadata.yaml names is gone", fixed=True)
        n = f"{variant}-db3-empty"
        d = self.bag_copy(src, n)
        (d / db3.name).write_bytes(b"")
        self.add_bag(n, d, robot, "the .db3 is empty", fixed=True)

    def bag_random(self, variant: str, src: Path, robot: Path, n: int):
        db3 = sorted(src.glob("*.db3"))[0]
        size = db3.stat().st_size
        con = sqlite3.connect(db3)
        topics = con.execute("SELECT id, name, type FROM topics ORDER BY id").fetchall()
        page = con.execute("PRAGMA page_size").fetchone()[0]
        con.close()
        kinds = ["db3-trunc", "db3-trunc-head", "db3-trunc-tail", "db3-flip1", "db3-flip8",
                 "db3-flip64", "blob", "blob", "blob", "blob", "blob", "blob", "row-time",
                 "row-topic", "topic-type"]
        for i in range(n):
            rng = random.Random(f"{self.seed}:{variant}:{i}")
            k = kinds[i] if i < len(kinds) else rng.choice(kinds)
            tag = k
            if k.startswith("db3-trunc"):
                if k == "db3-trunc-head":
                    at = rng.choice([0, 1, 16, 50, 99, 100, page - 1, page, 2 * page + 7])
                elif k == "db3-trunc-tail":
                    at = size - rng.choice([1, 2, 8, 100, page - 1, page, page + 1])
                else:
                    at = rng.randrange(1, size)
                tag = f"db3-trunc@{at}"
                d = self.bag_copy(src, f"{variant}-{i:03d}-{tag}")
                p = d / db3.name
                p.write_bytes(p.read_bytes()[:at])
            elif k.startswith("db3-flip"):
                nflip = int(k[8:])
                s = rng.randrange(1 << 30)
                tag = f"db3-flip{nflip}-s{s}"
                d = self.bag_copy(src, f"{variant}-{i:03d}-{tag}")
                p = d / db3.name
                p.write_bytes(flip_bytes(p.read_bytes(), nflip, random.Random(s)))
            else:
                d, tag = self.bag_sql(variant, i, k, src, db3, topics, rng)
            self.add_bag(f"{variant}-{i:03d}-{tag}", d, robot, k)

    def bag_sql(self, variant, i, k, src, db3, topics, rng):
        tid, tname, ttype = rng.choice(topics)
        short = tname.strip("/").replace("/", "_")
        if k == "blob":
            kind = rng.choice(CDR_KINDS)
            share = rng.choice(["one", "tenth", "all"])
            tag = f"blob-{kind}-{short}-{share}"
        elif k == "row-time":
            mode = rng.choice(["max", "min", "zero", "reverse", "random"])
            tag = f"timestamp-{mode}-{short}"
        elif k == "row-topic":
            tag = f"topic-id-dangling-{short}"
        else:
            tag = f"topic-type-unknown-{short}"
        d = self.bag_copy(src, f"{variant}-{i:03d}-{tag}")
        con = sqlite3.connect(d / db3.name)
        ids = [r[0] for r in con.execute(
            "SELECT id FROM messages WHERE topic_id = ? ORDER BY id", (tid,))]
        if k == "blob":
            chosen = {"one": ids[:1] if ids else [],
                      "tenth": rng.sample(ids, max(1, len(ids) // 10)) if ids else [],
                      "all": ids}[share]
            zstd_msg = "zstd_message" in variant
            sub = random.Random(rng.randrange(1 << 30))
            for mid in chosen:
                (data,) = con.execute("SELECT data FROM messages WHERE id = ?", (mid,)).fetchone()
                new = self.blob_mutate(bytes(data), kind, sub, ttype, zstd_msg)
                con.execute("UPDATE messages SET data = ? WHERE id = ?", (new, mid))
        elif k == "row-time":
            chosen = rng.sample(ids, max(1, len(ids) // rng.choice([1, 10]))) if ids else []
            for j, mid in enumerate(chosen):
                t = {"max": 2**63 - 1, "min": -2**63, "zero": 0, "reverse": 2**61 - j * 10**9,
                     "random": rng.randrange(-2**63, 2**63)}[mode]
                con.execute("UPDATE messages SET timestamp = ? WHERE id = ?", (t, mid))
        elif k == "row-topic":
            chosen = rng.sample(ids, max(1, len(ids) // 10)) if ids else []
            for mid in chosen:
                con.execute("UPDATE messages SET topic_id = ? WHERE id = ?", (9999, mid))
        else:
            con.execute("UPDATE topics SET type = ? WHERE id = ?", ("foo_msgs/msg/Nope", tid))
        con.commit()
        con.close()
        for extra in d.glob("*-journal"):
            extra.unlink()
        return d, tag

    @staticmethod
    def blob_mutate(data: bytes, kind, rng, ttype, zstd_msg):
        """A CDR mutation; for per-message zstd, of the decompressed payload (recompressed)
        or, half the time, of the zstd frame itself."""
        if zstd_msg:
            try:
                import zstandard
            except ImportError:
                zstandard = None
            if zstandard is None or rng.random() < 0.5:
                return cdr_mutate(data, rng.choice(["truncate", "empty", "noise", "flip"]),
                                  rng, "")
            plain = zstandard.ZstdDecompressor().decompress(data)
            return zstandard.ZstdCompressor().compress(cdr_mutate(plain, kind, rng, ttype))
        return cdr_mutate(data, kind, rng, ttype)


TOPIC_TYPES = {"/camera/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
               "/camera/camera_info": "sensor_msgs/msg/CameraInfo",
               "/imu/data": "sensor_msgs/msg/Imu", "/joint_states": "sensor_msgs/msg/JointState",
               "/odom": "nav_msgs/msg/Odometry", "/tf_static": "tf2_msgs/msg/TFMessage"}


def topic_type_of(topic: str) -> str:
    return TOPIC_TYPES.get(topic, "")


def _caminfo_size(size):
    """A mutation setting the 41st CameraInfo's height and width to `size`."""
    def mutate(spans_of, buf):
        spans = spans_of("/camera/camera_info") or spans_of("/camera/color/camera_info")
        if len(spans) < 41:
            return False
        lo, hi = spans[40]
        d = bytes(buf[lo:hi])
        he = cdr_header_end(d)
        at = cdr_align(he, 4)
        struct.pack_into("<II", buf, lo + at, size, size)
        return True
    return mutate


def _bad_encapsulation(topics, index):
    """A mutation giving message #index+1 of the first of `topics` present a CDR
    encapsulation header of 0xFFFFFFFF."""
    def mutate(spans_of, buf):
        for t in topics:
            spans = spans_of(t)
            if len(spans) > index:
                lo, _hi = spans[index]
                buf[lo:lo + 4] = b"\xff\xff\xff\xff"
                return True
        return False
    return mutate


# Found by this script (December 2025), kept in every run until fixed. Each is (what, mutation
# of the payload buffer): run on the plain MCAP and on the realsense_sqlite3 bag.
KNOWN_BUGS = {
    # One undecodable Odometry message: the reader skips and counts it (`labels` exits 3 with
    # "skipped 1 bad messages (see `terramem inspect LOG`)"), but `run` (frozen or learning)
    # exits 3 with only its summary on stderr: no count of skipped messages, no file, no
    # problem (cli::run's exit 3 for summary.problems > 0; RunSummary::render has no line for
    # them). Any skipped message does it: 59 of 521 cases with seed 2.
    "odom-bad-cdr-header": ("Odometry #11 with CDR encapsulation 0xFFFFFFFF",
                            _bad_encapsulation(["/odom", "/odometry/filtered"], 10)),
    # One CameraInfo mid-drive claims a 16777215 x 16777215 image: `inspect` and `labels`
    # build that image's whole chip grid (geometry::chips::chip_grid, from
    # labels::check::label_drive) and abort on a 4 GiB allocation; without a memory cap the
    # process grows to all RAM (23 GB here) and is OOM-killed after ~35 s. eval and run are fine.
    "caminfo-16777215px": ("CameraInfo #41 of 16777215 x 16777215 px", _caminfo_size(16777215)),
}


def _summary_channel_topic_len(b: bytearray) -> bool:
    """The first channel record of the summary section claims a 4294967295-byte topic."""
    recs = mcap_records(b)
    data_end = next((p for p, op, _ in recs if op == OP["data_end"]), None)
    for pos, op, _ln in recs:
        if op == OP["channel"] and data_end is not None and pos > data_end:
            struct.pack_into("<I", b, pos + 9 + 4, 0xFFFFFFFF)
            return True
    return False


# The same, for damage to the MCAP framing: run on the simulated and the lz4 MCAP.
KNOWN_MCAP_BUGS = {
    # A channel record in the summary section whose topic string claims 4294967295 bytes:
    # every command aborts on "memory allocation of 4294967295 bytes failed", in mcap's
    # McapString BinRead, from mcap::parse_record called by terramem::log::reader::
    # summary_topics (from Drive::open), which does not bound string lengths by the record's
    # body. It passes where 4 GiB of address space can be reserved (this 23 GB machine without
    # a cap) and aborts where it cannot (ulimit -v, vm.overcommit_memory=2, a small robot
    # computer).
    "summary-channel-topic-4GiB": ("summary channel record, topic length 0xFFFFFFFF",
                                   _summary_channel_topic_len),
}


# ---------------------------------------------------------------------------------------------
# Sources
# ---------------------------------------------------------------------------------------------


def rewrite_mcap(src: Path, dst: Path, **writer_kw) -> bool:
    """The same messages and attachments, written by Python's mcap with other chunking and
    compression. False when the `mcap` package is not there."""
    try:
        from mcap.reader import make_reader
        from mcap.writer import CompressionType, Writer
    except ImportError:
        return False
    comp = writer_kw.pop("compression", "none")
    comp = {"none": CompressionType.NONE, "lz4": CompressionType.LZ4,
            "zstd": CompressionType.ZSTD}[comp]
    with open(src, "rb") as f, open(dst, "wb") as o:
        r = make_reader(f)
        h = r.get_header()
        w = Writer(o, compression=comp, **writer_kw)
        w.start(h.profile, h.library)
        for a in r.iter_attachments():
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        for m in r.iter_metadata():
            w.add_metadata(m.name, m.metadata)
        schemas, chans = {}, {}
        for schema, channel, msg in r.iter_messages(log_time_order=False):
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in chans:
                chans[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding,
                    schemas.get(channel.schema_id, 0), channel.metadata)
            w.add_message(chans[channel.id], msg.log_time, msg.data, msg.publish_time,
                          msg.sequence)
        w.finish()
    return True


def make_sources(bin_: str, work: Path, timeout: float):
    """base.mcap, bank/, the rewritten MCAPs and the rosbag2 folders."""
    src = work / "src"
    shutil.rmtree(src, ignore_errors=True)
    src.mkdir(parents=True)
    base = src / "base.mcap"
    must([bin_, "simulate", "--out", base, "--seconds", "6", "--seed", "5", "--size", "160x120"],
         "simulate")
    bank = work / "bank"
    shutil.rmtree(bank, ignore_errors=True)
    must([bin_, "replay", base, "--bank", bank, "--clusters", "8"], "replay")
    mcaps = {"base": base}
    notes = []
    plain = src / "plain.mcap"
    if rewrite_mcap(base, plain, compression="none", use_chunking=False, enable_crcs=False):
        mcaps["plain"] = plain
        lz4 = src / "lz4.mcap"
        rewrite_mcap(base, lz4, compression="lz4", chunk_size=32 * 1024, enable_crcs=False)
        mcaps["lz4"] = lz4
    else:
        notes.append("python `mcap` missing: only the simulated MCAP is damaged")
    bags = {}
    ros = src / "ros"
    p = subprocess.run([sys.executable, str(MAKE_ROS), str(base), str(ros), "--variants",
                        ",".join(ROS_VARIANTS)], capture_output=True, text=True)
    if p.returncode == 0:
        for v in ROS_VARIANTS:
            bags[v] = (ros / v, ros / f"{v}.robot.toml")
    else:
        notes.append("make_ros_fixtures.py failed (no rosbags?): no sqlite3 cases:\n"
                     + p.stderr[-2000:])
    return base, bank, mcaps, bags, notes


# ---------------------------------------------------------------------------------------------
# One case through every command
# ---------------------------------------------------------------------------------------------
COMMANDS = ("inspect", "labels", "eval", "run-frozen", "run-cold")


def tree_digest(d: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(d.rglob("*")):
        h.update(str(p.relative_to(d)).encode())
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()


def run_case(bin_, case: Case, bank: Path, bank_digest: str, base: Path, runs: Path,
             timeout: float, pristine: bool):
    """[(command, Result, why-not or None)] for the case."""
    rd = runs / case.name
    shutil.rmtree(rd, ignore_errors=True)
    rd.mkdir(parents=True)
    robot = ["--robot", case.robot] if case.robot else []
    log = str(case.log)
    out = []

    def one(label, cmd):
        r = run_bin(cmd, timeout)
        why = judge(r, case.names)
        if why is None and pristine and r.rc != 0:
            why = f"the undamaged source must pass, exit {r.rc}"
        out.append((label, r, why))
        return r, why

    one("inspect", [bin_, "inspect", log] + robot)

    labels_out = rd / "labels.jsonl"
    r, why = one("labels", [bin_, "labels", log, "--out", labels_out] + robot)
    if why is None and r.rc in (0, 3):
        part = labels_out.with_suffix(".jsonl.part")
        problem = None
        if not labels_out.exists():
            problem = f"labels exited {r.rc} but wrote no {labels_out.name}"
        elif part.exists():
            problem = f"labels exited {r.rc} and left {part.name}"
        else:
            try:
                for line in labels_out.read_text().splitlines():
                    json.loads(line)
            except (ValueError, UnicodeDecodeError) as e:
                problem = f"{labels_out.name} is not JSON Lines: {e}"
        if problem:
            out[-1] = ("labels", r, problem)

    one("eval", [bin_, "eval", log, "--bank", bank] + robot)

    frozen = rd / "bank-frozen"
    shutil.copytree(bank, frozen)
    r, why = one("run-frozen", [bin_, "run", log, "--bank", frozen, "--learn", "off"] + robot)
    if why is None and tree_digest(frozen) != bank_digest:
        out[-1] = ("run-frozen", r, "`run --learn off` changed the bank it was given")

    fresh = rd / "bank-fresh"
    r, why = one("run-cold", [bin_, "run", log, "--bank", fresh] + robot)
    if why is None:
        strays = [p.name for p in rd.iterdir() if p.name.startswith(".bank-fresh.")]
        if fresh.exists():
            rr = run_bin([bin_, "eval", base, "--bank", fresh], timeout)
            if rr.rc not in (0, 3) or "exemplars" not in rr.out:
                out[-1] = ("run-cold", r, f"the bank it wrote does not load: eval exit {rr.rc}: "
                           f"{first_error_line(rr.err)}")
        elif strays:
            out[-1] = ("run-cold", r, f"no bank, but leftovers {strays}")
    return out


# ---------------------------------------------------------------------------------------------
# Main
# ---------------------------------------------------------------------------------------------


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("bin")
    ap.add_argument("workdir", type=Path)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--cases", type=int, default=600,
                    help="seeded random cases (besides the fixed ones); default 600")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds per command")
    ap.add_argument("--only", default="", help="run only the cases whose name contains this")
    ap.add_argument("--keep", action="store_true", help="keep every case's files")
    ap.add_argument("--list", action="store_true", help="build the corpus, list it, run nothing")
    a = ap.parse_args()
    bin_ = str(Path(a.bin).resolve()) if os.sep in a.bin else a.bin
    work = a.workdir.resolve()
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()

    base, bank, mcaps, bags, notes = make_sources(bin_, work, a.timeout)
    for n in notes:
        print(f"note: {n}")
    corpus = Corpus(work, a.seed)
    shutil.rmtree(corpus.dir, ignore_errors=True)
    corpus.dir.mkdir(parents=True)
    # The pristine sources (must pass with exit 0), then the always-run cases.
    for name, p in mcaps.items():
        corpus.fixed.append(Case(f"{name}-pristine", p, note="pristine", names=[p.name]))
    for v, (folder, robot) in bags.items():
        corpus.fixed.append(Case(f"{v}-pristine", folder, robot=robot, note="pristine",
                                 names=[folder.name]))
    for v, (folder, robot) in bags.items():
        corpus.bag_fixed(v, folder, robot)
    corpus.known_bugs(mcaps, bags)
    # Seeded random cases: MCAP sources about 60 %, rosbag2 folders about 40 %; each source
    # gets its own share, generated in a fixed order so --cases N is a prefix.
    n_mcap = a.cases * 3 // 5 if bags else a.cases
    n_bag = a.cases - n_mcap
    for j, (name, p) in enumerate(mcaps.items()):
        k = n_mcap // len(mcaps) + (1 if j < n_mcap % len(mcaps) else 0)
        corpus.mcap_random(name, p.read_bytes(), k)
    for j, (v, (folder, robot)) in enumerate(bags.items()):
        k = n_bag // len(bags) + (1 if j < n_bag % len(bags) else 0)
        corpus.bag_random(v, folder, robot, k)
    cases = corpus.fixed + corpus.cases
    if a.only:
        cases = [c for c in cases if a.only in c.name]
    t_corpus = time.monotonic() - t0
    print(f"corpus: {len(cases)} cases in {corpus.dir} (seed {a.seed}; sources and corpus "
          f"{t_corpus:.1f} s)")
    if a.list:
        for c in cases:
            print(f"  {c.name}  [{c.note}]")
        return 0

    runs = work / "runs"
    shutil.rmtree(runs, ignore_errors=True)
    runs.mkdir()
    bank_digest = tree_digest(bank)
    lock = threading.Lock()
    failures = []
    counts = {c: {"ok": 0, "exit0": 0, "exit1": 0, "exit3": 0, "bad": 0} for c in COMMANDS}

    def work_one(case: Case):
        res = run_case(bin_, case, bank, bank_digest, base, runs, a.timeout,
                       case.note == "pristine")
        with lock:
            bad = [(label, r, why) for label, r, why in res if why]
            codes = " ".join(f"{label}={'T/O' if r.rc is None else r.rc}" for label, r, _ in res)
            errs = [first_error_line(r.err) for _l, r, _w in res if r.rc != 0]
            msg = short(errs[0], case) if errs else ""
            print(f"{'FAIL' if bad else 'ok  '} {case.name}  [{codes}]  {msg}", flush=True)
            for label, r, why in bad:
                print(f"     ^ {label}: {why}: {short(first_error_line(r.err), case)}",
                      flush=True)
            for label, r, why in res:
                c = counts[label]
                if why is None:
                    c["ok"] += 1
                    key = f"exit{r.rc}"
                    if key in c:
                        c[key] += 1
                else:
                    c["bad"] += 1
                    failures.append((case, label, r, why))
            if not bad and not a.keep:
                shutil.rmtree(runs / case.name, ignore_errors=True)
                if case.log.parent == corpus.dir or case.log.parent.parent == corpus.dir:
                    if case.log.is_dir():
                        shutil.rmtree(case.log, ignore_errors=True)
                    elif case.log.exists():
                        case.log.unlink()

    with cf.ThreadPoolExecutor(max_workers=max(1, a.jobs)) as ex:
        for f in [ex.submit(work_one, c) for c in cases]:
            f.result()

    wall = time.monotonic() - t0
    print()
    print(f"=== fuzz summary: {len(cases)} cases x {len(COMMANDS)} commands, seed {a.seed}, "
          f"{wall:.0f} s")
    for label, c in counts.items():
        print(f"  {label:10s} passed {c['ok']:4d} (exit 0: {c['exit0']}, exit 1: {c['exit1']}, "
              f"exit 3: {c['exit3']}), failed {c['bad']}")
    print(f"  non-zero exits that passed: {NAMED['file']} named the file, "
          f"{NAMED['problem only']} only the problem")
    for e in PROBLEM_ONLY:
        print(f"    e.g. {e}")
    if failures:
        # Grouped by command and kind of failure: the first cases of each in full.
        groups = {}
        for f in failures:
            case, label, r, why = f
            kind = re.sub(r"\d+", "N", why.split(":")[0])
            err = re.sub(r"\d+", "N", short(first_error_line(r.err), case))[:60]
            groups.setdefault((label, kind, err if "SIG" in kind else ""), []).append(f)
        print(f"\n{len(failures)} FAILED in {len(groups)} groups (files kept in {corpus.dir} "
              f"and {runs}):")
        for (label, kind, _e), fs in groups.items():
            print(f"\n=== [{label}] {kind}: {len(fs)} case(s)")
            for case, _label, r, why in fs[:2]:
                print(f"--- {case.name}: {why}")
                print("    $ " + " ".join(r.cmd))
                for l in r.err.strip().splitlines()[-12:]:
                    print(f"    | {l}")
            if len(fs) > 2:
                print("    also: " + ", ".join(c.name for c, *_ in fs[2:]))
        return 1
    print("all passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
