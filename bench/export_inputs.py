#!/usr/bin/env python3
"""Writes the anchors' inputs as .npy so the Rust benchmark times the very same data.

- emd_<n>_a.npy / emd_<n>_b.npy: from ../shared/anchors/data/emd_case_<n>.npz (float64), plus
  emd_<n>_expected.json with the SciPy EMD and Chamfer values;
- scene.npy: pointcloud_open3d.make_scene(...) with the script's default arguments and seed.
Usage: export_inputs.py ANCHORS_DIR OUT_DIR
"""
import json
import os
import sys

import numpy as np

anchors, out = sys.argv[1], sys.argv[2]
os.makedirs(out, exist_ok=True)
for n in (300, 1000):
    case = np.load(os.path.join(anchors, "data", "emd_case_%d.npz" % n))
    np.save(os.path.join(out, "emd_%d_a.npy" % n), case["a"])
    np.save(os.path.join(out, "emd_%d_b.npy" % n), case["b"])
    with open(os.path.join(out, "emd_%d_expected.json" % n), "w") as f:
        json.dump({"emd": float(case["emd"]), "chamfer": float(case["chamfer"])}, f)

sys.path.insert(0, anchors)
import pointcloud_open3d as p  # noqa: E402  (the anchor itself, so the scene is identical)

rng = np.random.default_rng(0)
pts, n_box, n_tab, n_out = p.make_scene(rng, 100_000, 0.001, 0.02, 0.35)
np.save(os.path.join(out, "scene.npy"), pts)
print(json.dumps({"exported": out, "scene_points": len(pts)}))
