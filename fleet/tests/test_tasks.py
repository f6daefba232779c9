"""The map and reduce task bodies, called directly (no Ray) with the fake terramem."""

import os
import pickle
import signal
import tempfile
import unittest
from unittest import mock

import support
from terramem_fleet.partial import MAGIC, encode, parse_header
from terramem_fleet.tasks import (
    MergeFailed, TerramemKilled, ToolOptions, build_bank, forwarded_env, merge_parts, replay_drive,
)


class Tasks(unittest.TestCase):
    def setUp(self):
        tmp = tempfile.TemporaryDirectory()
        self.addCleanup(tmp.cleanup)
        self.tmp = tmp.name
        self.terramem = support.install_fake(self.tmp)
        self.logs = support.make_logs(os.path.join(self.tmp, "logs"), 4, corrupt=[1], no_labels=[2])
        self.calls = os.path.join(self.tmp, "calls")
        self.opts = ToolOptions(terramem=self.terramem, seed=5, max_chips=11,
                                env={"TERRAMEM_FAKE_CALLS": self.calls})

    def test_a_good_drive_returns_its_partial(self):
        result, data = replay_drive("logs/drive-000.mcap", self.logs[0], self.opts)
        self.assertEqual(result.status, "ok")
        self.assertEqual(result.exit_code, 0)
        self.assertEqual(result.log, "logs/drive-000.mcap")
        self.assertTrue(data.startswith(MAGIC))
        self.assertEqual(result.partial_bytes, len(data))
        self.assertEqual((result.header.chips_seen, result.header.rows), (10, 10))
        self.assertEqual(result.header.seconds, 20.0)
        with open(self.calls) as f:
            self.assertIn("replay " + self.logs[0], f.read())

    def test_max_chips_and_seed_reach_replay(self):
        log = support.make_logs(os.path.join(self.tmp, "big"), 1, chips=[50])[0]
        result, data = replay_drive(log, log, self.opts)
        self.assertEqual((result.header.chips_seen, result.header.rows), (50, 11))

    def test_a_corrupt_drive_is_a_failure_record_with_its_stderr(self):
        result, data = replay_drive("bad", self.logs[1], self.opts)
        self.assertEqual(result.status, "failed")
        self.assertEqual(result.exit_code, 1)
        self.assertEqual(data, b"")
        self.assertRegex(result.message, r"^exit 1: terramem: cannot read .*drive-001\.mcap")
        self.assertEqual(result.stderr_tail[0], f"reading {self.logs[1]}")

    def test_exit_3_is_no_labels(self):
        result, data = replay_drive("none", self.logs[2], self.opts)
        self.assertEqual(result.status, "no_labels")
        self.assertEqual(result.exit_code, 3)
        self.assertEqual(data, b"")
        self.assertIn("no chip got a label", result.message)

    def test_killed_by_a_signal_raises_killed(self):
        markers = os.path.join(self.tmp, "markers")
        os.makedirs(markers)
        opts = ToolOptions(terramem=self.terramem,
                           env={"TERRAMEM_FAKE_KILL": "self", "TERRAMEM_FAKE_MARKERS": markers})
        with self.assertRaises(TerramemKilled) as caught:
            replay_drive("d0", self.logs[0], opts)
        self.assertEqual(caught.exception.returncode, -signal.SIGKILL)
        self.assertIn("SIGKILL", str(caught.exception))
        result, _ = replay_drive("d0", self.logs[0], opts)  # the retry
        self.assertEqual(result.status, "ok")

    def test_a_missing_binary_is_a_failure_record(self):
        opts = ToolOptions(terramem=os.path.join(self.tmp, "nowhere", "terramem-missing"))
        with mock.patch.dict(os.environ, {"PATH": self.tmp + "/nowhere"}):
            result, _ = replay_drive("d0", self.logs[0], opts)
        self.assertEqual(result.status, "failed")
        self.assertIsNone(result.exit_code)
        self.assertIn("terramem not found on node", result.message)

    def test_merge_sums_partials(self):
        parts = [replay_drive(p, p, self.opts)[1] for p in (self.logs[0], self.logs[3])]
        merged, data = merge_parts(self.opts, *parts)
        header = parse_header(data)
        self.assertEqual(merged.inputs, 2)
        self.assertEqual((header.chips_seen, len(header.drives)), (10 + 13, 2))
        self.assertEqual(merged.header, header)
        with open(self.calls) as f:
            merges = [line for line in f if line.startswith("merge ")]
        self.assertEqual(len(merges), 1)
        self.assertRegex(merges[0], r"--partial \S+merged\.tmpart --seed 5 --max-chips 11$")

    def test_a_bad_part_fails_the_merge(self):
        good = replay_drive(self.logs[0], self.logs[0], self.opts)[1]
        with self.assertRaisesRegex(MergeFailed, r"exit 1.*bad part .*part-001\.tmpart") as caught:
            merge_parts(self.opts, good, b"garbage")
        self.assertIn("[part-001.tmpart holds unreadable header]", str(caught.exception))
        bad = encode({"drives": [{"log": "x.mcap"}, {"log": "y.mcap"}], "fake_corrupt_rows": True})
        with self.assertRaises(MergeFailed) as caught:
            merge_parts(self.opts, bad, good)
        self.assertIn("[part-000.tmpart holds x.mcap, y.mcap]", str(caught.exception))

    def test_build_bank(self):
        good = replay_drive(self.logs[0], self.logs[0], self.opts)[1]
        bank = os.path.join(self.tmp, "bank")
        run = build_bank(good, bank, self.opts, clusters=4)
        self.assertEqual(run.returncode, 0)
        built = support.read_bank(bank)
        self.assertEqual((built["clusters"], built["seed"], built["max_chips"]), ("4", "5", "11"))
        empty = encode({"format_version": 1, "chips_seen": 0, "rows": 0, "drives": []})
        self.assertEqual(build_bank(empty, bank, self.opts, None).returncode, 3)
        self.assertEqual(build_bank(b"garbage", bank, self.opts, None).returncode, 1)

    def test_exceptions_survive_pickling(self):
        for err in (TerramemKilled("killed", -9, ["a"]), MergeFailed("bad", 1, ["b"])):
            back = pickle.loads(pickle.dumps(err))
            self.assertEqual((type(back), str(back), back.stderr_tail), (type(err), str(err), err.stderr_tail))

    def test_forwarded_env(self):
        env = forwarded_env({"TERRAMEM_X": "1", "RUST_LOG": "debug", "HOME": "/root", "PATH": "/bin"})
        self.assertEqual(env, {"RUST_LOG": "debug", "TERRAMEM_X": "1"})


if __name__ == "__main__":
    unittest.main()
