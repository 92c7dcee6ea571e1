"""Recomputes expected.json: Chamfer, EMD and Hausdorff of each pair of clouds here, by SciPy.

RoboCraft's conventions, unsquared Euclidean: cd = mean nearest distance A->B + B->A; emd = mean
matched distance of the optimal one-to-one assignment; hd = max nearest distance A->B + B->A.

    pip install numpy scipy
    python3 make_expected.py          # writes expected.json beside this file
    python3 make_expected.py --check  # exits 1 if expected.json differs by more than 1e-12
"""
import json
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

HERE = Path(__file__).resolve().parent
CASES = ["uniform_300", "shifted_1000"]


def scores(a, b):
    ab = cKDTree(b).query(a)[0]
    ba = cKDTree(a).query(b)[0]
    cost = cdist(a, b)
    rows, cols = linear_sum_assignment(cost)
    return {
        "cd": float(ab.mean() + ba.mean()),
        "emd": float(cost[rows, cols].mean()),
        "hd": float(ab.max() + ba.max()),
    }


def main():
    out = {}
    for case in CASES:
        a = np.load(HERE / f"{case}_a.npy").astype(np.float64)
        b = np.load(HERE / f"{case}_b.npy").astype(np.float64)
        out[case] = scores(a, b)
    path = HERE / "expected.json"
    if "--check" in sys.argv:
        old = json.loads(path.read_text())
        worst = max(abs(old[c][k] - out[c][k]) for c in CASES for k in out[c])
        print(f"largest difference from {path.name}: {worst:.3e}")
        sys.exit(0 if worst <= 1e-12 else 1)
    path.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
