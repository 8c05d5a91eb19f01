#!/usr/bin/env python3
"""Writes the small bad and odd input files of tests/data (run from anywhere; idempotent).

Each file breaks one thing, so a test can check that the reader names it. The glTF files
embed their buffer as a base64 data URI so that each is a single file.
"""
import base64
import json
import math
import os
import struct

HERE = os.path.dirname(os.path.abspath(__file__))


def write(name, text, binary=False):
    with open(os.path.join(HERE, name), "wb" if binary else "w") as f:
        f.write(text)


def gltf(positions, indices, extra_accessor=None, accessor_count=None, view_index=0,
         skin=None, joints=None, weights=None, ibm=None, nodes=None, materials=None,
         scene_nodes=(0,)):
    """A one-mesh glTF with float VEC3 positions and uint32 indices in one embedded buffer."""
    blob = b"".join(struct.pack("<3f", *p) for p in positions)
    index_offset = len(blob)
    blob += b"".join(struct.pack("<I", i) for i in indices)
    views = [{"buffer": 0, "byteOffset": 0, "byteLength": index_offset},
             {"buffer": 0, "byteOffset": index_offset, "byteLength": 4 * len(indices)}]
    accessors = [{"bufferView": view_index, "componentType": 5126, "type": "VEC3",
                  "count": accessor_count if accessor_count is not None else len(positions),
                  "min": [min(p[k] for p in positions) for k in range(3)],
                  "max": [max(p[k] for p in positions) for k in range(3)]},
                 {"bufferView": 1, "componentType": 5125, "type": "SCALAR", "count": len(indices)}]
    attributes = {"POSITION": 0}
    if joints is not None:
        offset = len(blob)
        blob += b"".join(struct.pack("<4H", *j) for j in joints)
        views.append({"buffer": 0, "byteOffset": offset, "byteLength": len(blob) - offset})
        accessors.append({"bufferView": len(views) - 1, "componentType": 5123, "type": "VEC4",
                          "count": len(joints)})
        attributes["JOINTS_0"] = len(accessors) - 1
        offset = len(blob)
        blob += b"".join(struct.pack("<4f", *w) for w in weights)
        views.append({"buffer": 0, "byteOffset": offset, "byteLength": len(blob) - offset})
        accessors.append({"bufferView": len(views) - 1, "componentType": 5126, "type": "VEC4",
                          "count": len(weights)})
        attributes["WEIGHTS_0"] = len(accessors) - 1
    if ibm is not None:
        offset = len(blob)
        blob += b"".join(struct.pack("<16f", *m) for m in ibm)
        views.append({"buffer": 0, "byteOffset": offset, "byteLength": len(blob) - offset})
        accessors.append({"bufferView": len(views) - 1, "componentType": 5126, "type": "MAT4",
                          "count": len(ibm)})
        skin["inverseBindMatrices"] = len(accessors) - 1
    primitive = {"attributes": attributes, "indices": 1, "mode": 4}
    if materials:
        primitive["material"] = 0
    document = {
        "asset": {"version": "2.0", "generator": "tests/data/make_files.py"},
        "scene": 0,
        "scenes": [{"nodes": list(scene_nodes)}],
        "nodes": nodes or [{"name": "mesh", "mesh": 0}],
        "meshes": [{"primitives": [primitive]}],
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": len(blob),
                     "uri": "data:application/octet-stream;base64," +
                            base64.b64encode(blob).decode()}],
    }
    if materials:
        document["materials"] = materials
    if skin is not None:
        document["skins"] = [skin]
    if extra_accessor:
        extra_accessor(document)
    return json.dumps(document, indent=1) + "\n"


def tube(base, tip, radius, sides=8, rings=4):
    """Ring vertices and triangles of an open tube from base to tip (along +Y-ish)."""
    bx, by, bz = base
    tx, ty, tz = tip
    axis = (tx - bx, ty - by, tz - bz)
    length = math.sqrt(sum(a * a for a in axis))
    a = tuple(c / length for c in axis)
    helper = (1.0, 0.0, 0.0) if abs(a[1]) > 0.9 else (0.0, 1.0, 0.0)
    u = (a[1] * helper[2] - a[2] * helper[1], a[2] * helper[0] - a[0] * helper[2],
         a[0] * helper[1] - a[1] * helper[0])
    un = math.sqrt(sum(c * c for c in u))
    u = tuple(c / un for c in u)
    v = (a[1] * u[2] - a[2] * u[1], a[2] * u[0] - a[0] * u[2], a[0] * u[1] - a[1] * u[0])
    positions, triangles = [], []
    for r in range(rings):
        t = r / (rings - 1)
        centre = (bx + t * axis[0], by + t * axis[1], bz + t * axis[2])
        for s in range(sides):
            phi = 2 * math.pi * s / sides
            positions.append(tuple(centre[k] + radius * (math.cos(phi) * u[k] +
                                                         math.sin(phi) * v[k])
                                   for k in range(3)))
    for r in range(rings - 1):
        for s in range(sides):
            a0, a1 = r * sides + s, r * sides + (s + 1) % sides
            b0, b1 = a0 + sides, a1 + sides
            triangles += [a0, a1, b1, a0, b1, b0]
    return positions, triangles


def obj(positions, triangles, header=""):
    lines = [header] if header else []
    lines += ["v %r %r %r" % p for p in positions]
    lines += ["f %d %d %d" % (triangles[i] + 1, triangles[i + 1] + 1, triangles[i + 2] + 1)
              for i in range(0, len(triangles), 3)]
    return "\n".join(lines) + "\n"


TRIANGLE = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)]

# --- glTF ---------------------------------------------------------------------------------
write("index_out_of_range.gltf", gltf(TRIANGLE, [0, 1, 7]))
write("nan_position.gltf", gltf([(0.0, 0.0, 0.0), (float("nan"), 0.0, 0.0), (0.0, 1.0, 0.0)],
                                [0, 1, 2]).replace("NaN", "0"))
write("accessor_overrun.gltf", gltf(TRIANGLE, [0, 1, 2], accessor_count=1000))
write("missing_buffer_view.gltf", gltf(TRIANGLE, [0, 1, 2], view_index=9))
write("no_meshes.gltf", json.dumps({"asset": {"version": "2.0"}, "scene": 0,
                                    "scenes": [{"nodes": [0]}],
                                    "nodes": [{"name": "empty"}]}, indent=1) + "\n")
write("not_json.gltf", "this is not a glTF file, nor JSON at all\n")
write("missing_bin.gltf", json.dumps({
    "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
    "nodes": [{"name": "mesh", "mesh": 0}],
    "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "mode": 4}]}],
    "accessors": [{"bufferView": 0, "componentType": 5126, "type": "VEC3", "count": 3,
                   "min": [0, 0, 0], "max": [1, 1, 0]}],
    "bufferViews": [{"buffer": 0, "byteLength": 36}],
    "buffers": [{"byteLength": 36, "uri": "does_not_exist.bin"}]}, indent=1) + "\n")
# Bytes that are not a glTF binary, one with the right magic and a lying length field.
write("garbage.glb", bytes(range(7, 250, 3)) * 4, binary=True)
write("garbage_with_magic.glb",
      b"glTF" + struct.pack("<II", 2, 4000) + bytes((i * 37) % 256 for i in range(300)),
      binary=True)

# A third-party-style skinned tree: a trunk joint and a limb joint, every vertex weighted
# between both; the strongest weight decides the branch.
trunk_positions, trunk_triangles = tube((0.0, 0.0, 0.0), (0.0, 2.0, 0.0), 0.15)
limb_positions, limb_triangles = tube((0.0, 1.2, 0.0), (1.0, 2.2, 0.0), 0.06)
positions = trunk_positions + limb_positions
triangles = trunk_triangles + [i + len(trunk_positions) for i in limb_triangles]
joints = [(0, 1, 0, 0)] * len(positions)
weights = [(0.8, 0.2, 0.0, 0.0)] * len(trunk_positions) + \
          [(0.3, 0.7, 0.0, 0.0)] * len(limb_positions)
identity = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
limb_ibm = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, -1.2, 0, 1]
write("skinned_tree.gltf",
      gltf(positions, triangles, joints=joints, weights=weights, ibm=[identity, limb_ibm],
           skin={"joints": [1, 2], "skeleton": 1},
           nodes=[{"name": "tree_mesh", "mesh": 0, "skin": 0},
                  {"name": "Trunk", "children": [2]},
                  {"name": "Limb", "translation": [0.0, 1.2, 0.0]}],
           scene_nodes=(0, 1)))

# --- OBJ ----------------------------------------------------------------------------------
write("nan_vertex.obj", "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n")
write("index_out_of_range.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 9\n")
write("two_corner_face.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n")
write("vertices_only.obj", "# a point cloud: no faces\nv 0 0 0\nv 1 0 0\nv 0 1 0\n")
write("bad_number.obj", "v 0 0 0\nv 1 zero 0\nv 0 1 0\nf 1 2 3\n")
write("garbage.obj", bytes([0x7F, 0x45, 0x4C, 0x46, 0, 0, 0, 1]) + bytes(range(256)), binary=True)
one_blob_positions, one_blob_triangles = tube((0.0, 0.0, 0.0), (0.2, 3.0, 0.1), 0.2, 10, 8)
write("one_blob.obj", obj(one_blob_positions, one_blob_triangles,
                          "# one connected tube: no way to tell branches apart"))

# --- skeleton files -----------------------------------------------------------------------
def skeleton(branches):
    return json.dumps({"format": "treecage-skeleton", "version": 1, "branches": branches},
                      indent=1) + "\n"


POINTS = [[0, 0, 0, 0.1], [0, 1, 0, 0.05]]
write("cycle.skeleton.json", skeleton([
    {"name": "trunk", "parent": None, "points": POINTS},
    {"name": "a", "parent": "b", "points": POINTS},
    {"name": "b", "parent": "a", "points": POINTS}]))
write("missing_parent.skeleton.json", skeleton([
    {"name": "trunk", "parent": None, "points": POINTS},
    {"name": "limb", "parent": "ghost", "points": POINTS}]))
write("malformed.skeleton.json",
      '{"format": "treecage-skeleton", "version": 1, "branches": [\n'
      '  {"name": "trunk", "parent": null, "points": [[0, 0, 0, 0.1], [0, 1, 0 0.05]]}\n]}\n')
# The one-blob tube with a skeleton: a trunk and the top third as a "leader".
write("one_blob.skeleton.json", json.dumps({
    "format": "treecage-skeleton", "version": 1, "assign": "vertices",
    "branches": [
        {"name": "trunk", "parent": None, "points": [[0, 0, 0, 0.2], [0.133, 2.0, 0.067, 0.2]]},
        {"name": "leader", "parent": "trunk",
         "points": [[0.133, 2.0, 0.067, 0.2], [0.2, 3.0, 0.1, 0.2]]}]}, indent=1) + "\n")
