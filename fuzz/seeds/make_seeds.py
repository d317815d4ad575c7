#!/usr/bin/env python3
"""Writes the fuzz targets' seed corpora (tiny valid inputs) next to this script:
seeds/<target>/<name>. Run from anywhere: python3 fuzz/seeds/make_seeds.py"""
import base64, json, os, struct

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(HERE, "..", "..", "..", "shared", "data")

PTS = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1), (0.25, 0.25, 0.25)]
TRIS = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]


def put(target, name, data):
    d = os.path.join(HERE, target)
    os.makedirs(d, exist_ok=True)
    if isinstance(data, str):
        data = data.encode()
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)


def ply_ascii():
    h = "ply\nformat ascii 1.0\ncomment seed\nelement vertex %d\nproperty float x\nproperty float y\nproperty float z\nelement face %d\nproperty list uchar int vertex_indices\nend_header\n" % (len(PTS), len(TRIS))
    return h + "".join("%g %g %g\n" % p for p in PTS) + "".join("3 %d %d %d\n" % t for t in TRIS)


def ply_binary(big, ctype="float", fmt="f"):
    e = ">" if big else "<"
    name = "binary_big_endian" if big else "binary_little_endian"
    h = ("ply\nformat %s 1.0\nelement vertex %d\nproperty %s x\nproperty uchar red\nproperty %s y\nproperty %s z\n"
         "element face %d\nproperty list uchar uint vertex_indices\nend_header\n") % (name, len(PTS), ctype, ctype, ctype, len(TRIS))
    b = h.encode()
    for x, y, z in PTS:
        b += struct.pack(e + fmt, x) + b"\x07" + struct.pack(e + fmt + fmt, y, z)
    for t in TRIS:
        b += struct.pack(e + "B3I", 3, *t)
    return b


def ply_tristrips():
    h = ("ply\nformat binary_little_endian 1.0\nelement vertex %d\nproperty double x\nproperty double y\nproperty double z\n"
         "element tristrips 1\nproperty list int int vertex_indices\nend_header\n") % len(PTS)
    b = h.encode() + b"".join(struct.pack("<3d", *p) for p in PTS)
    strip = [0, 1, 2, 3, -1, 4, 0, 1]
    return b + struct.pack("<i", len(strip)) + struct.pack("<%di" % len(strip), *strip)


def obj():
    s = "# seed\no tetra\n" + "".join("v %g %g %g\n" % p for p in PTS)
    s += "vn 0 0 1\nvt 0 0\nv 0.5 0.5 0.5 1.0 0.2 0.3 0.4\n"
    s += "f 1/1/1 3/1/1 2/1/1\nf 1//1 2//1 4//1\nf -6 -3 -4\nf 2 3 4 5\n"
    return s


def gltf_doc(uri_or_none, pos_bytes, idx_bytes):
    n = len(pos_bytes) // 12
    doc = {
        "asset": {"version": "2.0"},
        "buffers": [{"byteLength": len(pos_bytes) + len(idx_bytes)}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": len(pos_bytes), "byteStride": 12},
            {"buffer": 0, "byteOffset": len(pos_bytes), "byteLength": len(idx_bytes)},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": n, "type": "VEC3",
             "min": [0, 0, 0], "max": [1, 1, 1]},
            {"bufferView": 1, "componentType": 5123, "count": len(idx_bytes) // 2, "type": "SCALAR"},
        ],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "mode": 4},
                                   {"attributes": {"POSITION": 0}, "mode": 5}]}],
        "nodes": [{"mesh": 0}],
        "scenes": [{"nodes": [0]}],
        "scene": 0,
    }
    if uri_or_none is not None:
        doc["buffers"][0]["uri"] = uri_or_none
    return doc


def bins():
    pos = b"".join(struct.pack("<3f", *p) for p in PTS)
    idx = b"".join(struct.pack("<3H", *t) for t in TRIS)
    return pos, idx


def gltf():
    pos, idx = bins()
    uri = "data:application/octet-stream;base64," + base64.b64encode(pos + idx).decode()
    return json.dumps(gltf_doc(uri, pos, idx), indent=1)


def glb_parts():
    pos, idx = bins()
    j = json.dumps(gltf_doc(None, pos, idx), separators=(",", ":")).encode()
    return j, pos + idx


def glb():
    j, b = glb_parts()
    j += b" " * (-len(j) % 4)
    b += b"\0" * (-len(b) % 4)
    total = 12 + 8 + len(j) + 8 + len(b)
    return (b"glTF" + struct.pack("<II", 2, total) + struct.pack("<I", len(j)) + b"JSON" + j
            + struct.pack("<I", len(b)) + b"BIN\0" + b)


def xyz():
    return {
        "space.xyz": "".join("%g %g %g\n" % p for p in PTS),
        "csv.csv": "x,y,z,intensity\n" + "".join("%g,%g,%g,7\n" % p for p in PTS),
        "count.xyz": "5\n# comment\n" + "".join("%g;%g;%g # c\n" % p for p in PTS) + "\n",
    }


def main():
    put("ply", "ascii.ply", ply_ascii())
    put("ply", "binary-le.ply", ply_binary(False))
    put("ply", "binary-be-double.ply", ply_binary(True, "double", "d"))
    put("ply", "tristrips.ply", ply_tristrips())
    spot = os.path.join(DATA, "spot-50k.ply")
    if os.path.exists(spot):  # a truncated real file: its header and the first records
        with open(spot, "rb") as f:
            put("ply", "spot-50k-head.ply", f.read(1024))
    put("obj", "tetra.obj", obj())
    for name, s in xyz().items():
        put("xyz", name, s)
    put("gltf", "tetra.gltf", gltf())
    put("glb", "tetra.glb", glb())
    j, b = glb_parts()
    put("glb", "tetra-split.bin", j + b"\0" + b)  # the target's JSON\0BIN form
    put("detect", "a.ply", ply_ascii())
    put("detect", "b.ply", ply_binary(False))
    put("detect", "a.obj", obj())
    put("detect", "a.xyz", xyz()["csv.csv"])
    put("detect", "a.gltf", gltf())
    put("detect", "a.glb", glb())
    jobs = {
        "minimal.json": {"cloud_id": "c"},
        "full.json": {"cloud_id": "c", "method": "cssm", "frequency": 8, "epochs": 3,
                      "alpha": [0.01, 0.001], "sigma": [0.3, 0.1], "mapping": "conformal",
                      "seed": 7, "preset": "paper", "init_job_id": "j", "snapshot_every": 1,
                      "cutoff": 1e-6, "refine_iterations": 2},
        "ssom.json": {"cloud_id": "c", "method": "ssom", "target_vertices": 2562, "preset": "default"},
        "bad.json": {"cloud_id": "c", "frequency": 1000, "sigma": [0, -1]},
    }
    for name, v in jobs.items():
        put("job_json", name, json.dumps(v))


if __name__ == "__main__":
    main()
