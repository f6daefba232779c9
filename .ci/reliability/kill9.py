#!/usr/bin/env python3
"""Reliability: `terramem run` killed with SIGKILL at any moment leaves a bank that loads.

usage: kill9.py BIN WORKDIR [--kills 20] [--seed N] [--min-delay 1] [--max-delay 12]
                            [--seconds 150] [--size 320x240]

README
------
What it checks. It simulates a drive (`BIN simulate --seconds 150 --size 320x240`: `run`
takes about 9 s over it from the replay bank and 15 s from a cold start on the CI machine, with
--checkpoint-every 2: a checkpoint every ~0.15 s, much of the time spent writing them, so a kill
often lands inside a save), a tiny drive for the load checks, and a bank from the drive
(`replay`).
Then --kills times: `BIN run DRIVE --bank WORKDIR/kills/bank-K --checkpoint-every 2`, SIGKILL
after a seeded random delay (--min-delay to --max-delay seconds), and checks the folder. The
runs follow the pattern cold, resume, warm, resume, resume: `cold` starts from no folder (its
delay from 0.2 s; the first one's below 1 s, around its first checkpoint, ~0.7 s in),
`warm` from a copy of the replay bank, `resume` runs again on the folder the previous kill
left, leftovers and all, as a robot restarted after a power cut does (its load_checkpoint has
to recover an interrupted swap and ignore half-written folders).

After each kill:
* the folder exists: it must load as it is (`BIN eval TINY --bank DIR`, which loads with
  ExemplarBank::load: no recovery);
* the folder is missing but `.NAME.new-PID` / `.NAME.old-PID` leftovers are there (killed in
  the middle of save_bank's folder swap): on a scratch copy, `BIN run TINY --bank DIR --learn
  off` (the agent's load_checkpoint, which recovers) must restore a folder that then loads as
  it is, unless none of the leftovers is a whole bank and there was no bank before;
* nothing at all: fine only when no bank existed before this run ("no bank yet": killed before
  its first checkpoint); a folder that had a bank and lost it fails;
* a run that ended before its kill must have exited 0 or 3.
Leftovers are listed per kill and counted (stray `.NAME.new-*` folders are not removed by
anything: disk the robot never gets back). Afterwards, two made-on-purpose states:
* PID reuse. A kill inside save_bank's last step (removing `.NAME.old-PID`: 4 of the 20 kills
  with the default seed) leaves that folder beside a good bank; processes in containers often
  get the same PID again after a restart. The check plants such a leftover (the one a kill
  left, if any did, else a partial copy of the bank) under the PID the next `run` will have
  (`sh -c 'wait for a file; exec BIN run ...'`) and requires that run to checkpoint (exit 0
  or 3) and its bank to load. The current binary fails it: save_bank's rename of the folder
  onto the stale `.NAME.old-PID` fails with ENOTEMPTY, and the run exits 1.
* An interrupted swap (random kills seldom land between save_bank's two renames): the folder
  moved to `.bank.old-4242`, a half-written `.bank.new-4242` beside it; the next `run` must
  say it recovered the bank, checkpoint, and leave a bank that loads.

Prints one line per kill (number, kind, folder, delay, outcome, leftovers) and a summary;
exits 1 on any failure. How long: about 2.5 minutes with the defaults on the 2-core CI machine
(20 runs killed after 1 to 12 s, or ended first: about 6 s each, plus about 1 s of checks each,
15 s of setup and 5 s for the two states made on purpose; measured 2 min 16 s while another
cargo build shared the machine).
"""
from __future__ import annotations

import argparse
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

PATTERN = ("cold", "resume", "warm", "resume", "resume")


def run(cmd, timeout=300, **kw):
    return subprocess.run([str(c) for c in cmd], capture_output=True, text=True,
                          timeout=timeout, **kw)


def must(cmd, what):
    p = run(cmd)
    if p.returncode != 0:
        sys.exit(f"kill9.py: {what} failed (exit {p.returncode}): "
                 f"{' '.join(map(str, cmd))}\n{p.stderr[-3000:]}")
    return p


def leftovers(folder: Path):
    """The swap's leftovers beside `folder` (`.NAME.new-PID`, `.NAME.old-PID`) and stray
    temporary files inside it."""
    name = folder.name
    side = sorted(p for p in folder.parent.iterdir()
                  if p.name.startswith((f".{name}.new-", f".{name}.old-")))
    inside = sorted(p for p in folder.rglob("*") if p.name.endswith((".tmp", ".part"))) \
        if folder.is_dir() else []
    return side, inside


def strict_load(bin_, folder: Path, tiny: Path):
    """(ok, exemplars or None, why): loads the bank as it is (eval: ExemplarBank::load)."""
    p = run([bin_, "eval", tiny, "--bank", folder])
    m = re.search(r"\((\d+) exemplars", p.stdout)
    if p.returncode in (0, 3) and m:
        return True, int(m.group(1)), ""
    err = next((l for l in p.stderr.splitlines() if l.strip()), "")
    if "panicked at" in p.stderr:
        err = "PANIC: " + err
    return False, None, f"eval exit {p.returncode}: {err}"


def recover_load(bin_, folder: Path, tiny: Path, scratch: Path):
    """On a scratch copy of the folder and its leftovers: the agent's load (which recovers an
    interrupted swap), then the strict load. (ok, exemplars, why)."""
    shutil.rmtree(scratch, ignore_errors=True)
    scratch.mkdir(parents=True)
    side, _ = leftovers(folder)
    for p in ([folder] if folder.exists() else []) + side:
        shutil.copytree(p, scratch / p.name, symlinks=True)
    dst = scratch / folder.name
    p = run([bin_, "run", tiny, "--bank", dst, "--learn", "off"])
    if "panicked at" in p.stderr:
        return False, None, "PANIC in run --learn off: " + p.stderr.strip().splitlines()[-1]
    if p.returncode not in (0, 3):
        err = next((l for l in p.stderr.splitlines() if l.startswith("terramem:")), p.stderr[-300:])
        return False, None, f"run --learn off exit {p.returncode}: {err.strip()}"
    return strict_load(bin_, dst, tiny)


def whole_banks(bin_, side, tiny):
    """The leftovers that load as they are."""
    return [p for p in side if strict_load(bin_, p, tiny)[0]]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("bin")
    ap.add_argument("workdir", type=Path)
    ap.add_argument("--kills", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--min-delay", type=float, default=1.0)
    ap.add_argument("--max-delay", type=float, default=12.0)
    ap.add_argument("--seconds", type=int, default=150, help="length of the drive")
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--checkpoint-every", default="2")
    a = ap.parse_args()
    bin_ = str(Path(a.bin).resolve()) if os.sep in a.bin else a.bin
    work = a.workdir.resolve()
    work.mkdir(parents=True, exist_ok=True)
    rng = random.Random(f"kill9:{a.seed}")
    t0 = time.monotonic()

    drive, tiny, warm = work / "drive.mcap", work / "tiny.mcap", work / "warm-bank"
    must([bin_, "simulate", "--out", drive, "--seconds", a.seconds, "--seed", 30 + a.seed,
          "--size", a.size], "simulate")
    must([bin_, "simulate", "--out", tiny, "--seconds", "3", "--seed", 7, "--size", a.size],
         "simulate (tiny)")
    shutil.rmtree(warm, ignore_errors=True)
    must([bin_, "replay", drive, "--bank", warm, "--clusters", "20"], "replay")
    kills_dir = work / "kills"
    shutil.rmtree(kills_dir, ignore_errors=True)
    kills_dir.mkdir()
    print(f"setup: {drive.name} ({a.seconds} s, {a.size}), {tiny.name}, {warm.name} in "
          f"{time.monotonic() - t0:.1f} s; {a.kills} kills, seed {a.seed}")

    failures = []
    stats = {"killed": 0, "finished first": 0, "loads": 0, "recovered": 0, "no bank yet": 0,
             "left .new- (killed writing a checkpoint)": 0,
             "left .old- without the folder (killed between the renames)": 0,
             "left .old- beside the folder (killed removing the old)": 0,
             "stray .new- folders at the end": 0, "resumes that recovered a swap": 0}
    folder = None
    had_bank = False
    old_beside = None  # a real `.NAME.old-PID` left beside a good folder, for the PID check
    for k in range(a.kills):
        kind = PATTERN[k % len(PATTERN)]
        if kind == "resume" and folder is None:
            kind = "cold"
        if kind != "resume":
            folder = kills_dir / f"bank-{k:02d}"
            shutil.rmtree(folder, ignore_errors=True)
            had_bank = kind == "warm"
            if kind == "warm":
                shutil.copytree(warm, folder)
        # The first cold start dies within its first second, around its first checkpoint
        # (~0.7 s in): before it, "no bank yet"; the other cold starts from 0.2 s.
        if kind == "cold" and k == 0:
            delay = rng.uniform(0.2, 1.0)
        else:
            delay = rng.uniform(min(0.2, a.min_delay) if kind == "cold" else a.min_delay,
                                a.max_delay)
        before, _ = leftovers(folder) if folder.parent.exists() else ([], [])
        log = kills_dir / f"kill-{k:02d}.stderr"
        with open(log, "wb") as err:
            p = subprocess.Popen([bin_, "run", drive, "--bank", folder, "--checkpoint-every",
                                  a.checkpoint_every], stdout=subprocess.DEVNULL, stderr=err,
                                 stdin=subprocess.DEVNULL, start_new_session=True)
            started = time.monotonic()
            try:
                p.wait(timeout=delay)
            except subprocess.TimeoutExpired:
                p.send_signal(signal.SIGKILL)
                p.wait()
            ran = time.monotonic() - started
        err_text = log.read_text(errors="replace")
        problems = []
        if p.returncode == -signal.SIGKILL:
            stats["killed"] += 1
            how = f"SIGKILL at {ran:5.2f} s"
        else:
            stats["finished first"] += 1
            how = f"ended at {ran:5.2f} s, exit {p.returncode}"
            if p.returncode not in (0, 3) or "panicked at" in err_text:
                problems.append(f"the run failed before its kill: "
                                f"{err_text.strip().splitlines()[-1:] or ['(no stderr)']}")
        if "panicked at" in err_text:
            problems.append("the run panicked: " + err_text.strip().splitlines()[-1])
        if kind == "resume" and "recovered the bank" in err_text:
            stats["resumes that recovered a swap"] += 1

        side, inside = leftovers(folder)
        news = [s for s in side if ".new-" in s.name and s not in before]
        olds = [s for s in side if ".old-" in s.name and s not in before]
        if news:
            stats["left .new- (killed writing a checkpoint)"] += 1
        if olds and folder.exists():
            stats["left .old- beside the folder (killed removing the old)"] += 1
            old_beside = old_beside or olds[0]
        elif olds:
            stats["left .old- without the folder (killed between the renames)"] += 1
        scratch = work / "scratch"
        if folder.exists():
            ok, n, why = strict_load(bin_, folder, tiny)
            outcome = f"loads ({n} exemplars)" if ok else f"DOES NOT LOAD: {why}"
            if ok:
                stats["loads"] += 1
                had_bank = True
            else:
                problems.append(f"{folder.name} does not load: {why}")
        elif side:
            ok, n, why = recover_load(bin_, folder, tiny, scratch)
            if ok:
                stats["recovered"] += 1
                outcome = f"folder missing; recovers from the leftovers ({n} exemplars)"
                had_bank = True
            elif not had_bank and not whole_banks(bin_, side, tiny):
                stats["no bank yet"] += 1
                outcome = "no bank yet (only half-written leftovers)"
            else:
                outcome = f"folder missing and NOT RECOVERABLE: {why}"
                problems.append(f"{folder.name} is gone and its leftovers do not recover: {why}")
        elif had_bank:
            outcome = "THE BANK IS GONE"
            problems.append(f"{folder.name} had a bank before this run; nothing is left")
        else:
            stats["no bank yet"] += 1
            outcome = "no bank yet"
        if inside:
            problems.append(f"temporary files inside the bank: {[str(p) for p in inside]}")
        left = ", ".join(s.name for s in side) + (f" +{len(inside)} tmp inside" if inside else "")
        status = "FAIL" if problems else "ok  "
        print(f"{status} kill {k:02d} {kind:6s} {folder.name}  {how}  -> {outcome}"
              f"{'; leftovers: ' + left if left else ''}", flush=True)
        for pr in problems:
            print(f"     ^ {pr}")
            failures.append((k, pr))

    # Stray .new- folders never cleaned up (a disk leak, not a load failure).
    for f in sorted(kills_dir.iterdir()):
        if ".new-" in f.name:
            stats["stray .new- folders at the end"] += 1

    # PID reuse: a `.NAME.old-PID` left beside a good folder, and the next run gets that PID.
    print()
    pid_dir = work / "pid-reuse"
    shutil.rmtree(pid_dir, ignore_errors=True)
    pid_dir.mkdir()
    bank = pid_dir / "bank"
    shutil.copytree(warm, bank)
    gate = pid_dir / "go"
    script = f'while [ ! -e "{gate}" ]; do sleep 0.05; done; exec "$0" "$@"'
    with open(pid_dir / "run.stderr", "wb") as err:
        p = subprocess.Popen(["sh", "-c", script, bin_, "run", str(tiny), "--bank", str(bank),
                              "--checkpoint-every", "1"], stdout=subprocess.DEVNULL, stderr=err,
                             stdin=subprocess.DEVNULL, start_new_session=True)
        planted = pid_dir / f".bank.old-{p.pid}"
        if old_beside is not None and old_beside.exists():
            shutil.copytree(old_beside, planted, symlinks=True)
            source = f"the leftover {old_beside.name} a kill left"
        else:
            shutil.copytree(warm, planted)
            for f in [planted / "bank.json"] + sorted((planted / "exemplars").iterdir())[:5]:
                f.unlink()  # as remove_dir_all leaves it part way
            source = "a partial copy of the bank (no kill left one)"
        gate.touch()
        try:
            p.wait(timeout=120)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    err_text = (pid_dir / "run.stderr").read_text(errors="replace")
    ok, n, why = strict_load(bin_, bank, tiny)
    pid_problems = []
    if p.returncode not in (0, 3):
        last = next((l for l in err_text.splitlines() if l.startswith("terramem:")),
                    err_text.strip()[-300:])
        pid_problems.append(f"run with a stale {planted.name} exit {p.returncode}: {last}")
    if not ok:
        pid_problems.append(f"the bank does not load afterwards: {why}")
    print(f"{'FAIL' if pid_problems else 'ok  '} pid-reuse: {planted.name} planted from "
          f"{source}; `run --bank {bank.name}` as PID {p.pid}: exit {p.returncode}; bank "
          f"{'loads (%d exemplars)' % n if ok else 'does not load'}")
    for pr in pid_problems:
        print(f"     ^ {pr}")
        failures.append(("pid-reuse", pr))
    print(f"     $ {' '.join([bin_, 'run', str(tiny), '--bank', str(bank), '--checkpoint-every', '1'])}"
          f"   (with {planted.name} beside it, same PID)")

    # An interrupted swap, made on purpose (random kills seldom land between save_bank's two
    # renames): the folder moved aside as `.bank.old-PID`, a half-written `.bank.new-PID`
    # beside it. The next `run` must recover the folder, checkpoint, and leave it loadable.
    swap = work / "swap"
    shutil.rmtree(swap, ignore_errors=True)
    swap.mkdir()
    bank = swap / "bank"
    shutil.copytree(warm, swap / ".bank.old-4242")
    half = swap / ".bank.new-4242"
    shutil.copytree(warm, half)
    for f in [half / "bank.json"] + sorted((half / "exemplars").iterdir())[::2]:
        f.unlink()
    cmd = [bin_, "run", tiny, "--bank", bank, "--checkpoint-every", "1"]
    p = run(cmd)
    ok, n, why = strict_load(bin_, bank, tiny)
    swap_problems = []
    if p.returncode not in (0, 3) or "panicked at" in p.stderr:
        last = next((l for l in p.stderr.splitlines() if l.startswith("terramem:")),
                    p.stderr.strip()[-300:])
        swap_problems.append(f"run after an interrupted swap exit {p.returncode}: {last}")
    if "recovered the bank" not in p.stderr:
        swap_problems.append("run did not say it recovered the bank from .bank.old-4242")
    if not ok:
        swap_problems.append(f"the bank does not load afterwards: {why}")
    print(f"{'FAIL' if swap_problems else 'ok  '} interrupted swap: bank moved to "
          f".bank.old-4242, half-written .bank.new-4242; `run`: exit {p.returncode}, "
          f"{'recovered' if 'recovered the bank' in p.stderr else 'no recovery message'}; bank "
          f"{'loads (%d exemplars)' % n if ok else 'does not load'}")
    for pr in swap_problems:
        print(f"     ^ {pr}")
        failures.append(("interrupted swap", pr))

    wall = time.monotonic() - t0
    print(f"\n=== kill9 summary: {a.kills} runs, seed {a.seed}, {wall:.0f} s")
    for key, v in stats.items():
        print(f"  {key}: {v}")
    if failures:
        print(f"\n{len(failures)} FAILED (files kept in {work}):")
        for k, pr in failures:
            print(f"  kill {k}: {pr}" if isinstance(k, int) else f"  {k}: {pr}")
        return 1
    print("all passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
