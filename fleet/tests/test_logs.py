"""Finding drive logs from --logs values."""

import os
import tempfile
import unittest

import support  # noqa: F401
from terramem_fleet.logs import NoLogsError, discover


class Discover(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.TemporaryDirectory()
        self.addCleanup(self.tmp.cleanup)
        root = self.root = self.tmp.name
        for name in ("b.mcap", "a.mcap", "notes.txt"):
            open(os.path.join(root, name), "w").close()
        os.makedirs(os.path.join(root, "bag1"))
        open(os.path.join(root, "bag1", "metadata.yaml"), "w").close()
        os.makedirs(os.path.join(root, "plain", "deep"))
        open(os.path.join(root, "plain", "deep", "c.mcap"), "w").close()

    def paths(self, *specs):
        return [os.path.relpath(d.path, self.root) for d in discover(list(specs))]

    def test_a_folder_gives_its_mcaps_and_rosbag2_subfolders(self):
        self.assertEqual(self.paths(self.root), ["a.mcap", "b.mcap", "bag1"])

    def test_a_rosbag2_folder_is_one_drive(self):
        self.assertEqual(self.paths(os.path.join(self.root, "bag1")), ["bag1"])

    def test_globs_and_files(self):
        self.assertEqual(self.paths(os.path.join(self.root, "**", "*.mcap")),
                         ["a.mcap", "b.mcap", os.path.join("plain", "deep", "c.mcap")])
        self.assertEqual(self.paths(os.path.join(self.root, "notes.txt")), ["notes.txt"])
        self.assertEqual(self.paths(os.path.join(self.root, "ba*")), ["bag1"])

    def test_duplicates_are_kept_once_and_indexes_follow_order(self):
        drives = discover([os.path.join(self.root, "b.mcap"), self.root])
        self.assertEqual([os.path.basename(d.path) for d in drives], ["b.mcap", "a.mcap", "bag1"])
        self.assertEqual([d.index for d in drives], [0, 1, 2])
        self.assertTrue(all(os.path.isabs(d.abspath) for d in drives))

    def test_nothing_matched_is_an_error_naming_the_value(self):
        for spec in (os.path.join(self.root, "*.bag"), os.path.join(self.root, "missing.mcap"),
                     os.path.join(self.root, "plain")):
            with self.subTest(spec=spec):
                with self.assertRaisesRegex(NoLogsError, "--logs '.*'"):
                    discover([self.root, spec])


if __name__ == "__main__":
    unittest.main()
