#!/usr/bin/env python3
"""Prints the ratio table (ours / reference, medians) from bench/run_geom.sh's outputs."""
import json
import sys

out = sys.argv[1]
ref = {json.loads(l)["n"]: json.loads(l) for l in open(out + "/anchor_emd.jsonl")}
o3d = json.load(open(out + "/anchor_open3d.json"))["times_ms"]
ours = [json.loads(l) for l in open(out + "/rust.jsonl")]
rows = []
for r in ours:
    if r["bench"] == "geom_emd_chamfer":
        n = r["n"]
        rows.append(("exact EMD %d (cost matrix incl.)" % n, r["emd_ms_med"],
                     "SciPy cdist+linear_sum_assignment", ref[n]["lsa_plus_cdist_ms_med"],
                     0.3 if n == 300 else 0.5))
        rows.append(("Chamfer %d" % n, r["chamfer_ms_med"], "cKDTree", ref[n]["chamfer_kdtree_ms_med"],
                     0.3 if n == 300 else None))
    else:
        for stage in ["ransac_plane", "crop", "voxel_down_sample", "statistical_outlier",
                      "estimate_normals_knn30", "orient_normals_outward", "fps_300"]:
            rows.append((stage, r["times_ms"][stage], "Open3D", o3d[stage], 1.0))
print("| case | ours (ms) | reference | ref (ms) | ratio | target |")
print("| --- | ---: | --- | ---: | ---: | ---: |")
for name, t, refname, rt, target in rows:
    ratio = t / rt
    mark = "" if target is None else ("≤ %.1f %s" % (target, "met" if ratio <= target else "**missed**"))
    print("| %s | %.3f | %s | %.3f | %.2f | %s |" % (name, t, refname, rt, ratio, mark))
