"""Compare two ``suspension reproduce`` outputs' metrics to a relative tolerance.

Usage: ``python benchmarks/compare_reproduce.py REF_DIR NEW_DIR [--tol 1e-9]``. Prints
the largest relative difference over every number in ``metrics.json`` (except
the wall time) and exits 1 when it exceeds the tolerance, or when the keys differ;
says first where the two were made with other software (``metrics.json``'s
``software``: Python, MuJoCo, numpy, SciPy).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any


def numbers(doc: Any, path: str = "") -> dict[str, float]:
    """Every number in a JSON document by its key path."""
    out: dict[str, float] = {}
    if isinstance(doc, dict):
        for key, value in doc.items():
            if key != "wall_time_s":
                out |= numbers(value, f"{path}/{key}")
    elif isinstance(doc, list):
        for i, value in enumerate(doc):
            out |= numbers(value, f"{path}[{i}]")
    elif isinstance(doc, (int, float)) and not isinstance(doc, bool):
        out[path] = float(doc)
    return out


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("ref", type=Path)
    parser.add_argument("new", type=Path)
    parser.add_argument("--tol", type=float, default=1e-9)
    args = parser.parse_args()
    docs = [json.loads((d / "metrics.json").read_text()) for d in (args.ref, args.new)]
    software = [doc.get("software") for doc in docs]  # absent in outputs written before it
    if software[0] != software[1]:
        print(f"made with other software: ref {software[0]}, new {software[1]}")
    ref, new = (numbers(doc) for doc in docs)
    if set(ref) != set(new):
        print(f"keys differ: only ref {sorted(set(ref) - set(new))}, only new "
              f"{sorted(set(new) - set(ref))}")  # fmt: skip
        return 1
    worst, where = 0.0, ""
    for key, a in ref.items():
        b = new[key]
        rel = 0.0 if a == b else abs(a - b) / max(abs(a), abs(b), 1e-300)
        if math.isnan(a) != math.isnan(b):
            rel = math.inf
        if rel > worst:
            worst, where = rel, key
    print(f"{len(ref)} numbers, largest relative difference {worst:.3e} {where}")
    return 0 if worst <= args.tol else 1


if __name__ == "__main__":
    sys.exit(main())
