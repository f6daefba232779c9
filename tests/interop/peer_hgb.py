#!/usr/bin/env python3
"""A peer model for terramem's bank: scikit-learn's HistGradientBoostingRegressor.

Fits one HistGradientBoostingRegressor (default hyperparameters, random_state=--seed) per
value (resistance, roughness, friction) on the chips of the training drives, as
`terramem chips` writes them, predicts the chips of the companion drives, and scores the
predictions with the contract's error |p - q| / ((|p| + |q|) / 2) (0 when both are 0),
averaged over the test chips whose measured label is present, and over those whose truth
is present. The training-mean baseline (every chip predicted as the training label mean)
is scored the same way. With --bank-eval, terramem's own figures (the "all" entry of
`terramem eval --json`) are shown beside the peer's.

Usage:
  peer_hgb.py --train-chips train.csv --test-chips test.csv \
      [--bank-eval [NAME=]eval.json ...] [--json out.json] [--seed 0]
  peer_hgb.py --self-test

Exit codes: 0 success; 1 no value could be fitted at all, or the self-test failed;
2 bad input (missing or unreadable file, no feature columns, mismatched columns).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import tempfile

VALUES = ("resistance", "roughness", "friction")
# Columns after which `terramem chips` puts the features.
LAST_FIXED_COLUMN = "rgb_b"
# Columns after `rgb_b` that are not features.
NOT_FEATURE_PREFIXES = ("_frame_", "truth_")
NOT_FEATURE_NAMES = ("friction_min",)


class BadInput(Exception):
    """Input the script cannot use: reported with its message, exit code 2."""


# --- the contract's error ---------------------------------------------------------------


def relative_error(p: float, q: float) -> float:
    """The contract's error of a prediction p against a measurement or truth q:
    |p - q| / ((|p| + |q|) / 2), and 0 when both are 0."""
    denom = (abs(p) + abs(q)) / 2.0
    if denom == 0.0:
        return 0.0
    return abs(p - q) / denom


def mean_relative_error(pred, ref):
    """Mean of relative_error over paired arrays, or None when there are no pairs."""
    import numpy as np

    pred = np.asarray(pred, dtype=float)
    ref = np.asarray(ref, dtype=float)
    if pred.size == 0:
        return None
    denom = (np.abs(pred) + np.abs(ref)) / 2.0
    num = np.abs(pred - ref)
    err = np.divide(num, denom, out=np.zeros_like(num), where=denom != 0.0)
    return float(err.mean())


# --- reading the chips table ------------------------------------------------------------


def parse_float(text: str) -> float:
    text = text.strip()
    if not text:
        return math.nan
    try:
        return float(text)
    except ValueError:
        return math.nan


def feature_columns(header: list[str]) -> list[str]:
    """The feature columns: everything after `rgb_b` that is not `_frame_*`, `truth_*` or
    `friction_min`."""
    if LAST_FIXED_COLUMN not in header:
        raise BadInput(f"no column {LAST_FIXED_COLUMN!r}: not a `terramem chips` table")
    start = header.index(LAST_FIXED_COLUMN) + 1
    return [
        name
        for name in header[start:]
        if name
        and not name.startswith(NOT_FEATURE_PREFIXES)
        and name not in NOT_FEATURE_NAMES
    ]


class Chips:
    """A chips table: the feature matrix, the labels and the truth, located by name."""

    def __init__(self, path: str, features: list[str] | None = None):
        import numpy as np

        self.path = path
        if not os.path.isfile(path):
            raise BadInput(f"{path}: no such file")
        try:
            with open(path, newline="") as f:
                reader = csv.reader(f)
                try:
                    header = next(reader)
                except StopIteration:
                    raise BadInput(f"{path}: empty file (no header)") from None
                rows = [r for r in reader if r]
        except (OSError, UnicodeDecodeError, csv.Error) as e:
            raise BadInput(f"{path}: cannot read: {e}") from None
        header = [h.strip() for h in header]
        self.header = header
        own = feature_columns(header)
        if features is None:
            if not own:
                raise BadInput(f"{path}: no feature columns after {LAST_FIXED_COLUMN!r}")
            features = own
        else:
            missing = [n for n in features if n not in header]
            if missing:
                raise BadInput(
                    f"{path}: lacks the training table's feature column(s): {', '.join(missing)}"
                )
        self.features = features
        index = {name: i for i, name in enumerate(header)}
        width = len(header)
        for k, r in enumerate(rows):
            if len(r) != width:
                raise BadInput(
                    f"{path}: row {k + 2} has {len(r)} fields, the header {width}"
                )
        self.n = len(rows)

        def column(name: str):
            i = index.get(name)
            if i is None:
                return np.full(self.n, np.nan)
            return np.array([parse_float(r[i]) for r in rows], dtype=float)

        fi = [index[n] for n in features]
        self.x = np.array(
            [[parse_float(r[i]) for i in fi] for r in rows], dtype=float
        ).reshape(self.n, len(fi))
        self.labels = {v: column(v) for v in VALUES}
        self.truth = {v: column("truth_" + v) for v in VALUES}
        self.has_label_column = {v: v in index for v in VALUES}


# --- the peer ---------------------------------------------------------------------------


def run_peer(train: Chips, test: Chips, seed: int) -> dict:
    """Fits, predicts and scores every value; a value without labelled training rows is
    n/a (None)."""
    import numpy as np
    from sklearn.ensemble import HistGradientBoostingRegressor

    out = {}
    for v in VALUES:
        y = train.labels[v]
        have = np.isfinite(y)
        entry = {
            "n_train": int(have.sum()),
            "train_mean": None,
            "labels": {"n": 0, "peer": None, "baseline": None},
            "truth": {"n": 0, "peer": None, "baseline": None},
        }
        out[v] = entry
        if not have.any():
            entry["why_na"] = f"no training row has a {v} label"
            continue
        mean = float(y[have].mean())
        entry["train_mean"] = mean
        model = HistGradientBoostingRegressor(random_state=seed)
        model.fit(train.x[have], y[have])
        pred = model.predict(test.x) if test.n else np.zeros(0)
        for key, ref in (("labels", test.labels[v]), ("truth", test.truth[v])):
            m = np.isfinite(ref)
            entry[key]["n"] = int(m.sum())
            entry[key]["peer"] = mean_relative_error(pred[m], ref[m])
            entry[key]["baseline"] = mean_relative_error(np.full(int(m.sum()), mean), ref[m])
    return out


# --- terramem's eval JSON ---------------------------------------------------------------


def read_bank_eval(path: str) -> dict:
    """The `all` figures of `terramem eval --json`: per value, against the labels
    (`measured`) and the truth (null on drives without truth)."""
    if not os.path.isfile(path):
        raise BadInput(f"{path}: no such file")
    try:
        with open(path) as f:
            doc = json.load(f)
    except (OSError, ValueError) as e:
        raise BadInput(f"{path}: not JSON: {e}") from None
    # `terramem eval --json` prints {"drives": [...], "all": {...}}.
    if not isinstance(doc, dict) or not isinstance(doc.get("all"), dict):
        raise BadInput(f"{path}: no 'all' object: not the output of `terramem eval --json`")
    total = doc["all"]
    measured = total.get("measured")
    if not isinstance(measured, list) or len(measured) != 3:
        raise BadInput(f"{path}: 'all.measured' is not a list of three scores")
    truth = total.get("truth")
    if truth is not None and (not isinstance(truth, list) or len(truth) != 3):
        raise BadInput(f"{path}: 'all.truth' is neither null nor a list of three scores")

    def score(s):
        if not isinstance(s, dict):
            return {"n": 0, "error": None, "baseline": None}
        return {"n": s.get("n", 0), "error": s.get("error"), "baseline": s.get("baseline")}

    return {
        v: {
            "labels": score(measured[k]),
            "truth": score(truth[k]) if truth is not None else {"n": 0, "error": None, "baseline": None},
        }
        for k, v in enumerate(VALUES)
    }


def parse_bank_arg(arg: str) -> tuple[str, str]:
    """`[NAME=]PATH`: NAME defaults to `bank`."""
    name, sep, path = arg.partition("=")
    if sep and name and not os.path.exists(arg):
        return name, path
    return "bank", arg


# --- output ------------------------------------------------------------------------------


def pct(x) -> str:
    return "n/a" if x is None else f"{100.0 * x:.1f} %"


def num(x) -> str:
    return "n/a" if x is None else f"{x:.4g}"


def render(peer: dict, banks: dict[str, dict]) -> tuple[str, list[dict]]:
    cols = ["value", "train n", "train mean", "mean (labels)", "peer (labels)",
            "mean (truth)", "peer (truth)"]
    for name in banks:
        cols += [f"{name} (labels)", f"{name} mean (labels)", f"{name} (truth)"]
    rows = []
    for v in VALUES:
        e = peer[v]
        row = [v, str(e["n_train"]), num(e["train_mean"]),
               pct(e["labels"]["baseline"]), pct(e["labels"]["peer"]),
               pct(e["truth"]["baseline"]), pct(e["truth"]["peer"])]
        for b in banks.values():
            row += [pct(b[v]["labels"]["error"]), pct(b[v]["labels"]["baseline"]),
                    pct(b[v]["truth"]["error"])]
        rows.append(row)
    widths = [max(len(c), *(len(r[i]) for r in rows)) for i, c in enumerate(cols)]
    line = lambda cells: "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths)) + " |"
    lines = [line(cols), "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
    lines += [line(r) for r in rows]
    width = max([len("peer"), *(len(n) for n in banks)]) + len(" scored: ")
    n_lines = [
        "peer scored: ".ljust(width)
        + ", ".join(f"{v} {peer[v]['labels']['n']} labelled / {peer[v]['truth']['n']} with truth"
                    for v in VALUES)
    ]
    for name, b in banks.items():
        n_lines.append(
            f"{name} scored: ".ljust(width)
            + ", ".join(f"{v} {b[v]['labels']['n']} labelled / {b[v]['truth']['n']} with truth"
                        for v in VALUES)
        )
    for v in VALUES:
        if "why_na" in peer[v]:
            n_lines.append(f"{v}: n/a ({peer[v]['why_na']})")
    comparison = []
    verdict_lines = []
    for name, b in banks.items():
        for v in VALUES:
            be = b[v]["labels"]["error"]
            pe = peer[v]["labels"]["peer"]
            if be is None or pe is None:
                verdict = "n/a"
            elif be < pe:
                verdict = "bank better"
            elif pe < be:
                verdict = "peer better"
            else:
                verdict = "tie"
            label = "bank" if name == "bank" else f"bank {name}"
            verdict_lines.append(f"peer vs {label}: {v} bank {pct(be)} peer {pct(pe)}: {verdict}")
            comparison.append({"bank": name, "value": v, "bank_error": be,
                               "peer_error": pe, "verdict": verdict})
    text = "\n".join(lines + [""] + n_lines + ([""] + verdict_lines if verdict_lines else []))
    return text, comparison


# --- self-test ---------------------------------------------------------------------------


def self_test() -> int:
    failures = []

    def check(what, got, want, tol=1e-12):
        ok = (got is None and want is None) or (
            got is not None and want is not None and abs(got - want) <= tol
        )
        if not ok:
            failures.append(f"{what}: got {got}, want {want}")

    check("p=1 q=3", relative_error(1.0, 3.0), 1.0)
    check("p=3 q=1", relative_error(3.0, 1.0), 1.0)
    check("p=q=2.5", relative_error(2.5, 2.5), 0.0)
    check("p=q=0", relative_error(0.0, 0.0), 0.0)
    check("p=0 q=1", relative_error(0.0, 1.0), 2.0)
    check("p=-1 q=1", relative_error(-1.0, 1.0), 2.0)
    check("p=2 q=1", relative_error(2.0, 1.0), 2.0 / 3.0)
    check("mean [1,0,2] vs [3,0,2]", mean_relative_error([1, 0, 2], [3, 0, 2]), 1.0 / 3.0)
    check("mean of nothing", mean_relative_error([], []), None)

    # A tiny table: feature selection by name, n/a for a value without labels, and a fit.
    import numpy as np

    rng = np.random.default_rng(0)
    fixed = ("log,frame,stamp_ns,x,y,range_m,cx,cy,resistance,roughness,friction,truth_kind,"
             "truth_state,truth_resistance,truth_roughness,truth_friction,truth_region,"
             "rgb_r,rgb_g,rgb_b").split(",")
    extra = ["f_a", "f_b", "_frame_f_a", "friction_min", "truth_extra"]
    with tempfile.TemporaryDirectory() as d:
        paths = {}
        for part, n in (("train", 400), ("test", 100)):
            p = os.path.join(d, f"{part}.csv")
            with open(p, "w", newline="") as f:
                w = csv.writer(f)
                w.writerow(fixed + extra)
                for _ in range(n):
                    a, b = rng.uniform(0, 1, 2)
                    res = 1.0 + 2.0 * a
                    rough = 0.5 + b
                    row = {c: "" for c in fixed}
                    row.update(log="x.mcap", frame="1", resistance=f"{res}", roughness=f"{rough}",
                               friction="", truth_resistance=f"{res}", truth_roughness="",
                               truth_friction="0.7", rgb_r="1", rgb_g="2", rgb_b="3")
                    w.writerow([row[c] for c in fixed] + [a, b, 99.0, 5.0, 7.0])
            paths[part] = p
        train = Chips(paths["train"])
        test = Chips(paths["test"], train.features)
        if train.features != ["f_a", "f_b"]:
            failures.append(f"features: got {train.features}, want ['f_a', 'f_b']")
        peer = run_peer(train, test, seed=0)
        if peer["friction"]["train_mean"] is not None or peer["friction"]["labels"]["peer"] is not None:
            failures.append("friction without labels should be n/a")
        for v in ("resistance", "roughness"):
            pe, be = peer[v]["labels"]["peer"], peer[v]["labels"]["baseline"]
            if pe is None or be is None or not pe < be:
                failures.append(f"{v}: the peer ({pe}) should beat the mean ({be}) on a clean fit")
        if peer["roughness"]["truth"]["n"] != 0:
            failures.append("roughness truth should have no rows")
        # a table without features is bad input
        p = os.path.join(d, "nofeat.csv")
        with open(p, "w") as f:
            f.write(",".join(fixed + ["_frame_x", "truth_y"]) + "\n")
        try:
            Chips(p)
            failures.append("a table without features should be refused")
        except BadInput:
            pass
        try:
            Chips(os.path.join(d, "missing.csv"))
            failures.append("a missing file should be refused")
        except BadInput:
            pass
        text, _ = render(peer, {})
        if "n/a" not in text:
            failures.append("the table should show n/a for friction")

    if failures:
        for f in failures:
            print(f"self-test FAILED: {f}", file=sys.stderr)
        return 1
    print("self-test passed: 9 error checks, table parsing, n/a handling, a fit")
    return 0


# --- main ---------------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description="Peer model (scikit-learn HistGradientBoostingRegressor) for terramem's bank."
    )
    ap.add_argument("--train-chips", help="`terramem chips` CSV of the training drives")
    ap.add_argument("--test-chips", help="`terramem chips` CSV of the companion drives")
    ap.add_argument("--bank-eval", action="append", default=[], metavar="[NAME=]PATH",
                    help="`terramem eval --json` output of the bank on the same companion "
                         "drives (repeatable; NAME labels it)")
    ap.add_argument("--json", help="write the figures here as JSON")
    ap.add_argument("--seed", type=int, default=0, help="random_state of the models")
    ap.add_argument("--self-test", action="store_true", help="check the error formula and exit")
    args = ap.parse_args(argv)

    if args.self_test:
        return self_test()
    if not args.train_chips or not args.test_chips:
        ap.error("--train-chips and --test-chips are required (or --self-test)")
    try:
        train = Chips(args.train_chips)
        test = Chips(args.test_chips, train.features)
        if train.n == 0:
            raise BadInput(f"{args.train_chips}: no rows")
        if test.n == 0:
            raise BadInput(f"{args.test_chips}: no rows")
        banks = {}
        for arg in args.bank_eval:
            name, path = parse_bank_arg(arg)
            if name in banks:
                raise BadInput(f"--bank-eval: the name {name!r} is given twice")
            banks[name] = read_bank_eval(path)
    except BadInput as e:
        print(f"peer_hgb: error: {e}", file=sys.stderr)
        return 2

    print(f"peer: HistGradientBoostingRegressor (default hyperparameters, random_state={args.seed}), "
          f"{len(train.features)} features; train {train.n} chips ({args.train_chips}), "
          f"test {test.n} chips ({args.test_chips})")
    peer = run_peer(train, test, args.seed)
    text, comparison = render(peer, banks)
    print(text)

    if args.json:
        import sklearn

        doc = {
            "model": "sklearn.ensemble.HistGradientBoostingRegressor",
            "sklearn": sklearn.__version__,
            "seed": args.seed,
            "train_chips": args.train_chips,
            "test_chips": args.test_chips,
            "train_rows": train.n,
            "test_rows": test.n,
            "features": train.features,
            "error": "|p - q| / ((|p| + |q|) / 2), 0 when both are 0; mean over test chips",
            "values": peer,
            "banks": banks,
            "comparison": comparison,
        }
        try:
            with open(args.json, "w") as f:
                json.dump(doc, f, indent=2)
                f.write("\n")
        except OSError as e:
            print(f"peer_hgb: error: writing {args.json}: {e}", file=sys.stderr)
            return 2
    if all(peer[v]["train_mean"] is None for v in VALUES):
        print("peer_hgb: error: no value had labelled training rows", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
