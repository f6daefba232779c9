"""`python -m terramem_fleet` as a separate process: help, usage errors, a local-Ray
build started by the CLI itself, and Ctrl-C."""

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import unittest

import support


def fleet(*args, env=None, cwd=None, timeout=120):
    return subprocess.run([sys.executable, "-m", "terramem_fleet", *args], capture_output=True,
                          text=True, env=support.subprocess_env(env), cwd=cwd, timeout=timeout)


def replays_of(logs):
    """PIDs of live ``terramem replay`` processes of logs in the folder ``logs``."""
    text = "replay\x00" + logs
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                if text.encode() in f.read():
                    found.append(int(pid))
        except OSError:
            continue
    return found


class Usage(unittest.TestCase):
    def setUp(self):
        tmp = tempfile.TemporaryDirectory()
        self.addCleanup(tmp.cleanup)
        self.tmp = tmp.name

    def test_help(self):
        run = fleet("--help")
        self.assertEqual(run.returncode, 0)
        self.assertIn("usage: python -m terramem_fleet", run.stdout)
        run = fleet("build", "--help")
        self.assertEqual(run.returncode, 0)
        for flag in ("--logs", "--bank", "--address", "--num-cpus", "--terramem", "--robot", "--seed",
                     "--clusters", "--max-chips", "--fan-in", "--retries", "--json", "--quiet"):
            self.assertIn(flag, run.stdout)

    def test_usage_errors_exit_2(self):
        terramem = support.install_fake(self.tmp)
        support.make_logs(os.path.join(self.tmp, "logs"), 1)
        open(os.path.join(self.tmp, "bank.json"), "w").close()
        logs = os.path.join(self.tmp, "logs")
        cases = [
            (["build", "--bank", "b"], "--logs"),
            (["build", "--logs", logs, "--bank", "b", "--fan-in", "1"], "fan-in"),
            (["build", "--logs", os.path.join(self.tmp, "nothing*"), "--bank", "b", "--terramem", terramem],
             "matched no drive log"),
            (["build", "--logs", logs, "--bank", "b", "--terramem", os.path.join(self.tmp, "nope")],
             "not an executable"),
            (["build", "--logs", logs, "--bank", "b"], "terramem not found"),
            (["build", "--logs", logs, "--bank", "b", "--terramem", terramem, "--robot", "missing.yaml"],
             "--robot"),
            (["build", "--logs", logs, "--bank", "b", "--terramem", terramem, "--json", "no/such/s.json"],
             "--json"),
            (["build", "--logs", logs, "--bank", logs + "/drive-000.mcap", "--terramem", terramem],
             "not a folder"),
            (["build", "--logs", logs, "--bank", self.tmp, "--terramem", terramem], "holds a bank already"),
        ]
        for argv, message in cases:
            with self.subTest(argv=argv):
                run = fleet(*argv, env={"PATH": "/usr/bin:/bin"}, cwd=self.tmp)
                self.assertEqual(run.returncode, 2, run.stderr)
                self.assertIn(message, run.stderr)
                self.assertNotIn("Traceback", run.stderr)


class LocalRay(unittest.TestCase):
    """The CLI starts (and stops) its own local Ray."""

    def setUp(self):
        tmp = tempfile.TemporaryDirectory()
        self.addCleanup(tmp.cleanup)
        self.tmp = tmp.name
        self.terramem = support.install_fake(self.tmp)

    def test_build_with_its_own_ray_and_the_binary_found_on_path(self):
        paths = support.make_logs(os.path.join(self.tmp, "logs"), 4, corrupt=[2])
        bank = os.path.join(self.tmp, "bank")
        summary = os.path.join(self.tmp, "s.json")
        run = fleet("build", "--logs", "logs", "--bank", "bank", "--num-cpus", "2",
                    "--json", summary, "--max-chips", "5", cwd=self.tmp,
                    env={"PATH": self.tmp + os.pathsep + os.environ.get("PATH", "")})
        self.assertEqual(run.returncode, 3, run.stdout + run.stderr)
        built = support.read_bank(bank)
        self.assertEqual([d["log"] for d in built["drives"]], [p for i, p in enumerate(paths) if i != 2])
        self.assertEqual(built["rows"], 3 * 5)
        self.assertEqual(built["max_chips"], "5")
        with open(summary) as f:
            data = json.load(f)
        self.assertEqual(data["failures"][0]["log"], os.path.join("logs", "drive-002.mcap"))
        self.assertIn("logs/drive-002.mcap: exit 1: terramem: cannot read", run.stdout)
        self.assertNotIn("Traceback", run.stderr)

    def test_ctrl_c_cancels_and_exits_130(self):
        support.make_logs(os.path.join(self.tmp, "logs"), 4)
        logs = os.path.join(self.tmp, "logs")
        proc = subprocess.Popen(
            [sys.executable, "-m", "terramem_fleet", "build", "--logs", logs, "--num-cpus", "2",
             "--bank", os.path.join(self.tmp, "bank"), "--terramem", self.terramem],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            env=support.subprocess_env({"TERRAMEM_FAKE_SLEEP": "60",
                                        "TERRAMEM_FAKE_CALLS": os.path.join(self.tmp, "calls")}),
        )
        try:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not replays_of(logs):
                time.sleep(0.2)  # until terramem replays are running
            self.assertTrue(replays_of(logs), "no replay started")
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        self.assertEqual(proc.returncode, 130, err)
        self.assertIn("interrupted", err)
        self.assertNotIn("Traceback", err)
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and replays_of(logs):
            time.sleep(0.2)
        self.assertEqual(replays_of(logs), [], "replays left running")


if __name__ == "__main__":
    unittest.main()
