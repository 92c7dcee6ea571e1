"""Open3D's Poisson reconstruction (depth 8, as ../shared/anchors/pointcloud_open3d.py) of one
frame's object and finger points, with normals estimated (30 neighbours) and oriented toward the
cameras' side: the reference for perception's surface stage.

python3 bench/poisson_open3d.py DIR/3_object_and_fingers.ply [--threads 2] [--reps 3]
"""
import argparse
import json
import time

import numpy as np
import open3d as o3d

ap = argparse.ArgumentParser()
ap.add_argument("ply")
ap.add_argument("--threads", type=int, default=2)
ap.add_argument("--reps", type=int, default=3)
ap.add_argument("--depth", type=int, default=8)
a = ap.parse_args()
pcd = o3d.io.read_point_cloud(a.ply)
times = {"normals": [], "poisson": []}
for _ in range(a.reps):
    p = o3d.geometry.PointCloud(pcd)
    t = time.perf_counter()
    p.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=30))
    p.orient_normals_towards_camera_location(np.array([0.0, 0.0, 1.0]))
    times["normals"].append(time.perf_counter() - t)
    t = time.perf_counter()
    mesh, _ = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(p, depth=a.depth, n_threads=a.threads)
    times["poisson"].append(time.perf_counter() - t)
print(json.dumps({"points": len(pcd.points), "depth": a.depth,
                  "normals_ms": 1e3 * float(np.median(times["normals"])),
                  "poisson_ms": 1e3 * float(np.median(times["poisson"])),
                  "triangles": len(mesh.triangles)}))
