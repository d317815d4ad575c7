"""The Poisson reference for `cssm bench --shapes --anchor`: Open3D's screened Poisson
reconstruction of one cloud, decimated by QEM to the vertex counts of cssm's domes.

    tools/anchor/run.sh CLOUD.ply --vertices 2562,10242 --out DIR

Steps, all Open3D 0.20 defaults except where named:
  1. normals: estimate_normals(KDTreeSearchParamKNN(30));
  2. orientation: orient_normals_consistent_tangent_plane(k=30), the same neighbourhood as
     the estimate (Hoppe et al.'s minimum spanning tree over the k-NN graph);
  3. screened Poisson at depth 9 (create_from_point_cloud_poisson, point_weight 2.0, scale
     1.1, no density trimming, so the surface is closed);
  4. for each target V: simplify_quadric_decimation to 2V - 4 triangles (what a closed
     genus-0 mesh with V vertices has), unreferenced vertices dropped, written as binary PLY
     (positions and triangles only) into DIR.

Steps 1-3 are timed together (`poisson_wall_s`) and each on its own; decimation is timed per
target and not part of `poisson_wall_s`. Prints one JSON object, on the last line of stdout.
"""

import argparse
import json
import os
import sys
import time

import numpy as np
import open3d as o3d


def parse_vertices(text):
    out = []
    for part in text.split(","):
        part = part.strip()
        if part:
            v = int(part)
            if v < 4:
                raise argparse.ArgumentTypeError(f"a closed mesh needs at least 4 vertices, got {v}")
            out.append(v)
    if not out:
        raise argparse.ArgumentTypeError("no vertex count given")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("input", help="the cloud (PLY with x y z)")
    ap.add_argument("--vertices", type=parse_vertices, required=True,
                    help="target vertex counts, comma-separated")
    ap.add_argument("--out", required=True, help="folder for the decimated meshes (created)")
    ap.add_argument("--depth", type=int, default=9)
    ap.add_argument("--knn", type=int, default=30, help="neighbours for the normal estimate")
    ap.add_argument("--orient-k", type=int, default=30, help="neighbours for the orientation graph")
    args = ap.parse_args()

    # Open3D logs to stdout; keep it to errors so the JSON line is the only output.
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    os.makedirs(args.out, exist_ok=True)

    t_read = time.perf_counter()
    pcd = o3d.io.read_point_cloud(args.input)
    read_s = time.perf_counter() - t_read
    n_points = len(pcd.points)
    if n_points < 4:
        sys.exit(f"anchor: {args.input}: {n_points} points read")
    # Any normals the file carried are discarded: the reference estimates its own.
    pcd.normals = o3d.utility.Vector3dVector(np.zeros((0, 3)))

    t0 = time.perf_counter()
    pcd.estimate_normals(search_param=o3d.geometry.KDTreeSearchParamKNN(args.knn))
    t1 = time.perf_counter()
    pcd.orient_normals_consistent_tangent_plane(args.orient_k)
    t2 = time.perf_counter()
    mesh, _densities = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(pcd, depth=args.depth)
    t3 = time.perf_counter()

    stem = os.path.splitext(os.path.basename(args.input))[0]
    targets = []
    for v in args.vertices:
        td = time.perf_counter()
        dec = mesh.simplify_quadric_decimation(target_number_of_triangles=2 * v - 4)
        dec.remove_unreferenced_vertices()
        decimate_s = time.perf_counter() - td
        path = os.path.abspath(os.path.join(args.out, f"{stem}-poisson-d{args.depth}-v{v}.ply"))
        ok = o3d.io.write_triangle_mesh(path, dec, write_ascii=False, write_vertex_normals=False,
                                        write_vertex_colors=False, write_triangle_uvs=False)
        if not ok:
            sys.exit(f"anchor: cannot write {path}")
        targets.append({
            "target_vertices": v,
            "target_triangles": 2 * v - 4,
            "vertices": len(dec.vertices),
            "triangles": len(dec.triangles),
            "decimate_s": decimate_s,
            "path": path,
        })

    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:
        affinity = os.cpu_count()
    out = {
        "open3d_version": o3d.__version__,
        "numpy_version": np.__version__,
        "python_version": sys.version.split()[0],
        "input": os.path.abspath(args.input),
        "points": n_points,
        "params": {"depth": args.depth, "normals_knn": args.knn, "orient_k": args.orient_k,
                   "point_weight": 2.0, "scale": 1.1, "density_trim": None},
        "threads": {"cpu_count": os.cpu_count(), "affinity": affinity,
                    "omp_num_threads": os.environ.get("OMP_NUM_THREADS")},
        "read_s": read_s,
        "normals_s": t1 - t0,
        "orient_s": t2 - t1,
        "poisson_s": t3 - t2,
        "poisson_wall_s": t3 - t0,
        "poisson_vertices": len(mesh.vertices),
        "poisson_triangles": len(mesh.triangles),
        "targets": targets,
    }
    sys.stdout.flush()
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
