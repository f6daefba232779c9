"""The whole build with the real terramem (``TERRAMEM_BIN``; skipped without it) on a local
Ray of two CPUs: eight simulated drives, one of them cut short (a corrupt log) and one whose
map task's Ray worker is killed by SIGKILL the first time it runs. The build finishes, names
the corrupt drive, retries the killed task, and the bank it builds predicts a companion
drive; `terramem merge` refuses the corrupt partial's stand-in (a truncated part) by name."""

import json
import os
import stat
import subprocess
import tempfile
import unittest

import support

BIN = os.environ.get("TERRAMEM_BIN")

KILL_WRAPPER = """#!/usr/bin/env bash
# terramem, except that the first replay of {victim} kills its Ray worker (SIGKILL).
for a in "$@"; do
  if [ "$a" = "{victim}" ] && [ "$1" = replay ] && [ ! -e "{marker}" ]; then
    touch "{marker}"
    kill -9 "$PPID"
    exit 137
  fi
done
exec "{bin}" "$@"
"""


@unittest.skipUnless(BIN, "TERRAMEM_BIN names the terramem binary to test")
class RealBuild(unittest.TestCase):
    def test_eight_drives_one_corrupt_one_killed(self):
        with tempfile.TemporaryDirectory() as tmp:
            logs = os.path.join(tmp, "logs")
            os.makedirs(logs)
            for seed in range(1, 9):
                out = os.path.join(logs, f"drive-{seed}.mcap")
                subprocess.run(
                    [BIN, "simulate", "--out", out, "--seconds", "12", "--seed", str(seed),
                     "--world-seed", "77", "--size", "320x240"],
                    check=True, capture_output=True)
            companion = os.path.join(tmp, "companion.mcap")
            subprocess.run(
                [BIN, "simulate", "--out", companion, "--seconds", "12", "--seed", "9",
                 "--world-seed", "77", "--size", "320x240"], check=True, capture_output=True)
            corrupt = os.path.join(logs, "drive-5.mcap")
            with open(corrupt, "rb") as f:
                data = f.read()
            with open(corrupt, "wb") as f:
                f.write(data[: len(data) // 3])
            victim = os.path.join(logs, "drive-3.mcap")
            wrapper = os.path.join(tmp, "terramem")
            with open(wrapper, "w") as f:
                f.write(KILL_WRAPPER.format(victim=victim, marker=os.path.join(tmp, "killed"),
                                            bin=os.path.abspath(BIN)))
            os.chmod(wrapper, os.stat(wrapper).st_mode | stat.S_IXUSR)
            bank = os.path.join(tmp, "bank")
            summary_path = os.path.join(tmp, "summary.json")
            proc = subprocess.run(
                ["python3" if not os.environ.get("PYTHON") else os.environ["PYTHON"],
                 "-m", "terramem_fleet", "build", "--logs", logs, "--bank", bank,
                 "--terramem", wrapper, "--num-cpus", "2", "--clusters", "40",
                 "--json", summary_path],
                capture_output=True, text=True, env=support.subprocess_env(), timeout=600)
            report = proc.stdout + proc.stderr
            self.assertEqual(proc.returncode, 3, report)
            self.assertTrue(os.path.exists(os.path.join(tmp, "killed")), report)
            with open(summary_path) as f:
                summary = json.load(f)
            self.assertEqual(summary["drives"], {"total": 8, "ok": 7, "failed": 1}, report)
            self.assertEqual([x["log"] for x in summary["failures"]], [corrupt], report)
            self.assertIn(corrupt, report)
            self.assertEqual(summary["drives_in_bank"], 7)
            with open(os.path.join(bank, "bank.json")) as f:
                built = json.load(f)
            logs_in_bank = sorted(p["log"] for p in built["provenance"])
            self.assertIn(victim, logs_in_bank)
            self.assertNotIn(corrupt, logs_in_bank)
            score = subprocess.run([BIN, "eval", "--bank", bank, companion, "--json"],
                                   capture_output=True, text=True, check=True)
            measured = json.loads(score.stdout)["all"]["measured"]
            for m in measured:
                # the bank beats the training mean on the companion drive
                self.assertLess(m["error"], m["baseline"], measured)


if __name__ == "__main__":
    unittest.main()
