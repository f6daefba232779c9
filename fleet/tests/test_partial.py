"""The partial header reader."""

import os
import struct
import tempfile
import unittest

import support  # noqa: F401  (puts the source tree on sys.path)
from terramem_fleet.partial import MAGIC, PartialFormatError, encode, parse_header, read_header


class ParseHeader(unittest.TestCase):
    def test_reads_the_documented_keys_and_ignores_the_rest(self):
        data = encode({
            "format_version": 1, "chips_seen": 42, "rows": 7, "extra": [1, 2],
            "drives": [{"log": "a.mcap", "seconds": 20.5, "frames": 100, "chips_labelled": 42, "x": 1}],
        }, rows=b"\x00" * 64)
        header = parse_header(data)
        self.assertEqual(header.format_version, 1)
        self.assertEqual((header.chips_seen, header.rows), (42, 7))
        self.assertEqual(len(header.drives), 1)
        drive = header.drives[0]
        self.assertEqual((drive.log, drive.seconds, drive.frames, drive.chips_labelled),
                         ("a.mcap", 20.5, 100, 42))
        self.assertEqual(header.seconds, 20.5)

    def test_missing_and_mistyped_keys_read_as_zero(self):
        header = parse_header(encode({"chips_seen": "many", "drives": [None, {"seconds": "x"}, 3]}))
        self.assertEqual((header.chips_seen, header.rows), (0, 0))
        self.assertEqual(len(header.drives), 3)
        self.assertEqual(header.seconds, 0.0)
        self.assertEqual(parse_header(encode({"drives": {"not": "a list"}})).drives, [])

    def test_a_header_that_is_not_an_object_reads_as_empty(self):
        body = b"[1, 2, 3]"
        header = parse_header(MAGIC + struct.pack("<II", 1, len(body)) + body)
        self.assertEqual((header.chips_seen, header.rows, header.drives), (0, 0, []))

    def test_not_a_partial_is_an_error(self):
        for data in (b"", b"TMPART", b"NOTPART\x00" + bytes(8),
                     MAGIC + struct.pack("<II", 1, 100) + b"{}",
                     MAGIC + struct.pack("<II", 1, 3) + b"{x}",
                     MAGIC + struct.pack("<II", 1, 2) + b"\xff\xfe"):
            with self.subTest(data=data):
                with self.assertRaises(PartialFormatError):
                    parse_header(data)

    def test_read_header_reads_only_the_header_from_a_file(self):
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "x.tmpart")
            with open(path, "wb") as f:
                f.write(encode({"rows": 3}, rows=b"R" * 10000))
            self.assertEqual(read_header(path).rows, 3)
            with open(path, "wb") as f:
                f.write(b"junk")
            with self.assertRaises(PartialFormatError):
                read_header(path)


if __name__ == "__main__":
    unittest.main()
