"""Whole builds on a real local Ray (started once for the module), with the fake terramem."""

import json
import os
import tempfile
import unittest
from unittest import mock

import support
from terramem_fleet.cluster import connect

import ray


def setUpModule():
    connect(address=None, num_cpus=2, quiet=True, environ={})


def tearDownModule():
    ray.shutdown()


class Build(unittest.TestCase):
    def setUp(self):
        tmp = tempfile.TemporaryDirectory()
        self.addCleanup(tmp.cleanup)
        self.tmp = tmp.name
        self.terramem = support.install_fake(self.tmp)
        self.bank = os.path.join(self.tmp, "bank")
        self.json = os.path.join(self.tmp, "summary.json")

    def build(self, logs, *extra, env=None):
        argv = ["build", "--logs", logs, "--bank", self.bank, "--terramem", self.terramem,
                "--json", self.json, *extra]
        with mock.patch.dict(os.environ, env or {}):
            code, out, err = support.run_main(argv)
        with open(self.json) as f:
            summary = json.load(f)
        return code, out, err, summary

    def test_eight_drives_build_a_bank(self):
        paths = support.make_logs(os.path.join(self.tmp, "logs"), 8)
        code, out, err, summary = self.build(os.path.join(self.tmp, "logs"),
                                             "--clusters", "5", "--seed", "7")
        self.assertEqual(code, 0, out + err)
        bank = support.read_bank(self.bank)
        self.assertEqual([d["log"] for d in bank["drives"]], paths)
        self.assertEqual((bank["clusters"], bank["seed"]), ("5", "7"))
        chips = sum(10 + i for i in range(8))
        self.assertEqual(summary["drives"], {"total": 8, "ok": 8, "failed": 0})
        self.assertEqual(summary["log_seconds"], 8 * 20.0)
        self.assertAlmostEqual(summary["log_hours"], 8 * 20.0 / 3600, places=5)
        self.assertEqual((summary["chips_labelled"], summary["chips_in_sample"]), (chips, chips))
        self.assertEqual(summary["drives_in_bank"], 8)
        self.assertEqual(summary["failures"], [])
        self.assertTrue(summary["bank_built"])
        self.assertGreater(summary["drives_per_minute"], 0)
        self.assertIn("8 ok, 0 failed, 8 in all", out)
        self.assertIn(f"{chips} labelled, {chips} in the merged sample", out)
        self.assertIn("[8/8 drives]", err)

    def test_a_corrupt_drive_is_reported_and_the_rest_merged(self):
        paths = support.make_logs(os.path.join(self.tmp, "logs"), 8, corrupt=[3])
        code, out, err, summary = self.build(os.path.join(self.tmp, "logs", "*.mcap"))
        self.assertEqual(code, 3, out + err)
        bank = support.read_bank(self.bank)
        self.assertEqual([d["log"] for d in bank["drives"]], paths[:3] + paths[4:])
        self.assertEqual(summary["drives"], {"total": 8, "ok": 7, "failed": 1})
        self.assertEqual(summary["drives_in_bank"], 7)
        self.assertEqual(summary["log_seconds"], 7 * 20.0)
        [failure] = summary["failures"]
        self.assertEqual(failure["log"], paths[3])
        self.assertEqual(failure["exit_code"], 1)
        self.assertIn("terramem: cannot read", failure["message"])
        self.assertIn(f"reading {paths[3]}", failure["stderr_tail"])
        self.assertRegex(out, r"drive-003\.mcap: exit 1: terramem: cannot read")
        self.assertRegex(err, r"FAILED .*drive-003\.mcap")

    def check_retried(self, mode):
        paths = support.make_logs(os.path.join(self.tmp, "logs"), 8)
        markers = os.path.join(self.tmp, "markers")
        os.makedirs(markers)
        code, out, err, summary = self.build(
            os.path.join(self.tmp, "logs"), "--quiet",
            env={"TERRAMEM_FAKE_KILL": mode, "TERRAMEM_FAKE_MARKERS": markers})
        self.assertEqual(code, 0, out + err)
        self.assertEqual(len(os.listdir(markers)), 8)  # every drive was killed once
        self.assertEqual([d["log"] for d in support.read_bank(self.bank)["drives"]], paths)
        self.assertEqual(summary["drives"]["ok"], 8)

    def test_a_killed_ray_worker_is_retried(self):
        self.check_retried("parent")

    def test_a_killed_terramem_is_retried(self):
        self.check_retried("self")

    def test_killed_on_every_try_is_a_failure(self):
        support.make_logs(os.path.join(self.tmp, "logs"), 3)
        markers = os.path.join(self.tmp, "markers")
        os.makedirs(markers)
        code, out, err, summary = self.build(
            os.path.join(self.tmp, "logs"), "--retries", "0",
            env={"TERRAMEM_FAKE_KILL": "self", "TERRAMEM_FAKE_MARKERS": markers})
        self.assertEqual(code, 1, out + err)
        self.assertFalse(summary["bank_built"])
        self.assertEqual(summary["drives"]["failed"], 3)
        self.assertIn("killed by SIGKILL", summary["failures"][0]["message"])

    def test_a_tree_of_merges_with_fan_in_3(self):
        paths = support.make_logs(os.path.join(self.tmp, "logs"), 20)
        code, out, err, summary = self.build(os.path.join(self.tmp, "logs"), "--fan-in", "3")
        self.assertEqual(code, 0, out + err)
        bank = support.read_bank(self.bank)
        self.assertEqual([d["log"] for d in bank["drives"]], paths)  # merged in drive order
        self.assertEqual(summary["drives_in_bank"], 20)
        # 20 -> 7 groups (six of 3, one of 2) -> 3 groups (3, 3, and 1 passed up unmerged) -> 1
        self.assertEqual(summary["merge_tasks"], 7 + 2 + 1)
        self.assertIn("[merge L3]", err)

    def test_no_labels_is_skipped_and_counts_as_failed(self):
        support.make_logs(os.path.join(self.tmp, "logs"), 3, no_labels=[0])
        code, out, err, summary = self.build(os.path.join(self.tmp, "logs"))
        self.assertEqual(code, 3, out + err)
        [failure] = summary["failures"]
        self.assertEqual((failure["status"], failure["exit_code"]), ("no_labels", 3))
        self.assertEqual(summary["drives_in_bank"], 2)
        self.assertEqual(summary["log_seconds"], 3 * 20.0)  # the skipped drive was read
        self.assertIn("SKIPPED", err)

    def test_no_good_drive_builds_nothing(self):
        support.make_logs(os.path.join(self.tmp, "logs"), 2, corrupt=[0, 1])
        code, out, err, summary = self.build(os.path.join(self.tmp, "logs"), "--quiet")
        self.assertEqual(code, 1, out + err)
        self.assertFalse(os.path.exists(self.bank))
        self.assertIn("NO bank built", out)
        self.assertEqual(err, "")
        self.assertEqual(len(summary["failures"]), 2)

    def test_a_failed_merge_stops_the_build(self):
        paths = support.make_logs(os.path.join(self.tmp, "logs"), 4, bad_rows=[1])
        code, out, err, summary = self.build(os.path.join(self.tmp, "logs"), "--fan-in", "2")
        self.assertEqual(code, 1, out + err)
        self.assertFalse(summary["bank_built"])
        self.assertRegex(summary["error"], r"terramem merge of 2 partials failed .*rows are corrupt")
        self.assertIn(f"holds {paths[1]}", summary["error"])
        self.assertIn("NO bank built", out)

    def test_one_drive_still_goes_through_merge_bank(self):
        support.make_logs(os.path.join(self.tmp, "logs"), 1)
        code, out, err, summary = self.build(os.path.join(self.tmp, "logs"))
        self.assertEqual(code, 0, out + err)
        self.assertEqual(len(support.read_bank(self.bank)["drives"]), 1)
        self.assertEqual(summary["merge_tasks"], 0)


if __name__ == "__main__":
    unittest.main()
