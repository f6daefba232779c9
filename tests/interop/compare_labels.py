#!/usr/bin/env python3
"""Compares the labels `terramem labels` gives on a fixture with those of the source drive:
the same labelled chips (frame, x, y), and per VTI value the mean contract error between the
two labels of each chip (section 5's measure). Exits 1 when a fixture differs by more than the
tolerance (0.5 % by default) in chips or in any value.

usage: compare_labels.py SOURCE.jsonl FIXTURE.jsonl [--tolerance 0.005] [--name NAME]
"""
import json
import sys


def load(path):
    out = {}
    with open(path) as f:
        for line in f:
            r = json.loads(line)
            out[(r["frame"], r["x"], r["y"])] = r
    return out


def err(p, q):
    d = (abs(p) + abs(q)) / 2
    return 0.0 if d == 0 else abs(p - q) / d


def main():
    args = sys.argv[1:]
    if len(args) < 2:
        print(__doc__)
        return 2
    tol = float(args[args.index("--tolerance") + 1]) if "--tolerance" in args else 0.005
    name = args[args.index("--name") + 1] if "--name" in args else args[1]
    a, b = load(args[0]), load(args[1])
    common = a.keys() & b.keys()
    union = a.keys() | b.keys()
    chip_diff = 1 - len(common) / max(1, len(union))
    worst = chip_diff
    parts = [f"{len(b)} chips ({len(a)} in the source, {100 * chip_diff:.2f} % not shared)"]
    for v in ("resistance", "roughness", "friction"):
        pairs = [(a[k][v], b[k][v]) for k in common if a[k][v] is not None and b[k][v] is not None]
        missing = sum(1 for k in common if (a[k][v] is None) != (b[k][v] is None))
        if pairs:
            e = sum(err(p, q) for p, q in pairs) / len(pairs)
            worst = max(worst, e)
            parts.append(f"{v} {100 * e:.3f} %" + (f" ({missing} chips labelled on one side only)" if missing else ""))
    ok = worst <= tol
    print(f"{'ok  ' if ok else 'FAIL'} {name}: " + ", ".join(parts))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
