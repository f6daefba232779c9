"""The fixed reduce tree (no Ray needed to run it)."""

import unittest

import support  # noqa: F401
from terramem_fleet.build import ReduceTree


class Tree(unittest.TestCase):
    def test_level_sizes(self):
        self.assertEqual(ReduceTree(1, 8).sizes, [1])
        self.assertEqual(ReduceTree(8, 8).sizes, [8, 1])
        self.assertEqual(ReduceTree(9, 8).sizes, [9, 2, 1])
        self.assertEqual(ReduceTree(20, 3).sizes, [20, 7, 3, 1])

    def test_one_leaf_is_the_root(self):
        tree = ReduceTree(1, 8)
        self.assertEqual(tree.resolve(0, 0, "a"), [])
        self.assertTrue(tree.done)
        self.assertEqual(tree.root, "a")

    def test_groups_are_ready_when_all_members_are_in_any_order(self):
        tree = ReduceTree(5, 2)  # [5, 3, 2, 1]
        self.assertEqual(tree.resolve(0, 1, "b"), [])
        self.assertEqual(tree.resolve(0, 4, "e"), [(1, 2, ["e"])])  # a group of one
        self.assertEqual(tree.resolve(0, 0, "a"), [(1, 0, ["a", "b"])])
        self.assertEqual(tree.resolve(1, 2, "E"), [(2, 1, ["E"])])  # alone one level up too
        self.assertEqual(tree.resolve(2, 1, "E"), [])
        self.assertEqual(tree.resolve(0, 3, None), [])
        self.assertEqual(tree.resolve(0, 2, "c"), [(1, 1, ["c", None])])
        self.assertEqual(tree.resolve(1, 0, "AB"), [])
        self.assertEqual(tree.resolve(1, 1, "C"), [(2, 0, ["AB", "C"])])
        self.assertEqual(tree.resolve(2, 0, "ABC"), [(3, 0, ["ABC", "E"])])
        self.assertFalse(tree.done)
        self.assertEqual(tree.resolve(3, 0, "ALL"), [])
        self.assertEqual(tree.root, "ALL")

    def test_resolving_twice_is_a_bug(self):
        tree = ReduceTree(3, 2)
        tree.resolve(0, 0, "a")
        with self.assertRaises(ValueError):
            tree.resolve(0, 0, "a")

    def test_bad_shapes(self):
        with self.assertRaises(ValueError):
            ReduceTree(0, 8)
        with self.assertRaises(ValueError):
            ReduceTree(4, 1)


if __name__ == "__main__":
    unittest.main()
