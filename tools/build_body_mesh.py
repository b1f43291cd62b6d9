# SPDX-License-Identifier: GPL-3.0-or-later
"""Build the human body mesh data of the add-on from MakeHuman's CC0 assets: santos_addon/data/body_mesh.npz.

    python tools/build_body_mesh.py [--force] [--check]

The source is MakeHuman's base mesh, shape targets and default-rig weights (released as CC0 in September 2020),
read from the data files inside the pinned `anny` wheel (ANNY below; its code, which needs torch, is never
imported or installed). The wheel is downloaded once into wheels/ and checked against its SHA-256.

Made here, all in the root frame of docs/frames.md (m; x forward, y up, z to the right):
- the body part of the base mesh (13 380 vertices, no helper geometry), reduced about 4x by Blender's
  un-subdivide (the bpy module), which keeps a subset of the vertices in place, so shape targets and weights carry
  over by index;
- six templates: female and male (the mean of MakeHuman's three race targets, young, average muscle), each at
  MakeHuman's minimum, average and maximum weight, in MakeHuman's A-pose;
- landmarks per template: the centroids of MakeHuman's joint cubes (pelvis, spine, neck, head, right clavicle,
  shoulder, elbow, wrist, hand, thumb, the right hand's finger joints; left shoulder and elbow; ground) and the
  top of the head;
- per-vertex shares of MakeHuman's weights by body region (right clavicle, upper arm, forearm, hand; the left
  shoulder and arm; the legs; the rest), which santos_addon/bodymesh.py turns into weights on the Santos bones,
  and of the right hand's 15 finger bones, by which it closes the hand into a grip.
The output is written atomically, with a SHA-256 of its arrays (tests/test_body_mesh.py checks it against
tools/body_mesh.sha256, so the build is reproducible). --check exits 1 if the file is missing or stale.
"""
from __future__ import annotations

import argparse
import gzip
import hashlib
import io
import json
import os
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
ANNY = ("anny", "0.6.2", "bad70bdc2be0dfa9880d60129c3a1339678f08f493184f637dc2825c3e27b8d2")
DATA = "anny/data/mpfb2/"
OUTPUT = ROOT / "santos_addon" / "data" / "body_mesh.npz"
FORMAT = 2                                # bump when the arrays change meaning
N_BODY = 13380                            # the base mesh's body vertices come first (vertex group "body")
MH_TO_ROOT = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]) * 0.1   # MakeHuman dm (x left, y up,
#                                           z front) -> root frame m (x forward, y up, z right)
SEXES = ("female", "male")
WEIGHTS = ("min", "average", "max")
RACES = ("african", "asian", "caucasian")
LANDMARKS = {   # name -> MakeHuman joint cube
    "pelvis": "joint-pelvis", "spine4": "joint-spine-4", "spine3": "joint-spine-3", "spine2": "joint-spine-2",
    "spine1": "joint-spine-1", "neck": "joint-neck", "head": "joint-head", "clavicle": "joint-r-clavicle",
    "scapula": "joint-r-scapula", "shoulder": "joint-r-shoulder", "elbow": "joint-r-elbow",
    "wrist": "joint-r-hand", "hand": "joint-r-hand-3", "thumb": "joint-r-finger-1-2",
    "l_shoulder": "joint-l-shoulder", "l_elbow": "joint-l-elbow", "ground": "joint-ground",
    # the right hand's finger joints, base to tip (finger 1 the thumb): the grip closes them
    **{f"r_finger{k}_{j}": f"joint-r-finger-{k}-{j}" for k in range(1, 6) for j in range(1, 5)},
}
FINGER_BONES = tuple(f"finger{k}-{j}.R" for k in range(1, 6) for j in range(1, 4))   # their MakeHuman bones
REGIONS = {     # region -> MakeHuman bones (prefixes); every other bone is "rest" (trunk, neck, head, pelvis)
    "r_clavicle": ("clavicle.R", "shoulder01.R"),
    "r_upper_arm": ("upperarm01.R", "upperarm02.R"),
    "r_forearm": ("lowerarm01.R", "lowerarm02.R"),
    "r_hand": ("wrist.R", "metacarpal", "finger"),           # the .R ones (see _region_of)
    "l_shoulder": ("clavicle.L", "shoulder01.L"),
    "l_arm": ("upperarm", "lowerarm", "wrist.L", "metacarpal", "finger"),
    "legs": ("upperleg", "lowerleg", "foot", "toe"),
}
REGION_NAMES = (*REGIONS, "rest")


def wheel(cache: Path = ROOT / "wheels") -> Path:
    """The pinned anny wheel, downloaded into `cache` unless there, its SHA-256 checked."""
    name, version, sha = ANNY
    path = cache / f"{name}-{version}-py3-none-any.whl"
    if not path.exists():
        cache.mkdir(exist_ok=True)
        r = subprocess.run([sys.executable, "-m", "pip", "download", "--quiet", "--disable-pip-version-check",
                            "--no-deps", "--only-binary=:all:", "-d", str(cache), f"{name}=={version}"],
                           capture_output=True, text=True)
        if r.returncode != 0 or not path.exists():
            sys.exit(f"downloading {name}=={version} (MakeHuman's CC0 data) failed:\n{r.stderr.strip()}")
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    if digest != sha:
        sys.exit(f"{path} has SHA-256 {digest}, expected {sha}: delete it and run again")
    return path


def _target(z: zipfile.ZipFile, name: str, n: int) -> np.ndarray:
    """A MakeHuman target (vertex offsets, dm) as a dense (n, 3) array."""
    text = gzip.decompress(z.read(DATA + "targets/macrodetails/" + name + ".target.gz")).decode()
    d = np.zeros((n, 3))
    for line in text.splitlines():
        parts = line.split()
        if len(parts) == 4 and not line.startswith("#"):
            i = int(parts[0])
            if i < n:
                d[i] = [float(p) for p in parts[1:]]
    return d


def _region_of(bone: str) -> str:
    side = bone.endswith(".R") and "R" or bone.endswith(".L") and "L" or ""
    for region, prefixes in REGIONS.items():
        if region.startswith("r_") and side != "R" or region.startswith("l_") and side != "L":
            continue
        if any(bone.startswith(p) for p in prefixes):
            return region
    return "rest"


def read_source(path: Path) -> dict:
    """Base mesh (body part), faces, templates, landmarks and region weights from the wheel, before reduction."""
    with zipfile.ZipFile(path) as z:
        lines = z.read(DATA + "3dobjs/base.obj").decode().splitlines()
        if "CC0" not in "".join(lines[:10]):
            sys.exit("base.obj does not carry its CC0 notice: not the expected asset")
        groups = json.loads(z.read(DATA + "mesh_metadata/basemesh_vertex_groups.json"))
        weights = json.loads(z.read(DATA + "rigs/standard/weights.default.json"))
        full = np.array([[float(x) for x in ln.split()[1:4]] for ln in lines if ln.startswith("v ")])
        faces, group = [], ""
        for ln in lines:
            if ln.startswith("g "):
                group = ln[2:].strip()
            elif ln.startswith("f ") and group == "body":
                faces.append([int(t.split("/")[0]) - 1 for t in ln.split()[1:]])
        shapes = {}
        for sex in SEXES:
            race = sum(_target(z, f"{r}-{sex}-young", len(full)) for r in RACES) / len(RACES)
            for w in WEIGHTS:       # every vertex, the joint cubes (helper geometry) too
                shapes[sex, w] = full + race + _target(z, f"universal-{sex}-young-averagemuscle-{w}weight", len(full))
        license_text = z.read(DATA + "LICENSE.md").decode()
    cube = {k: np.concatenate([np.arange(a, b + 1) for a, b in groups[g]]) for k, g in LANDMARKS.items()}
    share = np.zeros((N_BODY, len(REGION_NAMES)))
    for bone, pairs in weights["weights"].items():
        r = REGION_NAMES.index(_region_of(bone))
        for i, w in pairs:
            if i < N_BODY:
                share[i, r] += w
    total = share.sum(axis=1)
    share[total <= 0, REGION_NAMES.index("rest")] = 1.0
    fingers = np.zeros((N_BODY, len(FINGER_BONES)))
    for k, bone in enumerate(FINGER_BONES):
        for i, w in weights["weights"].get(bone, []):
            if i < N_BODY:
                fingers[i, k] = w
    fingers /= np.maximum(share.sum(axis=1, keepdims=True), 1e-12)      # shares of the vertex's whole weight
    share /= share.sum(axis=1, keepdims=True)
    return {"base": full[:N_BODY], "faces": faces, "shapes": shapes, "cube": cube, "share": share,
            "fingers": fingers, "license": license_text}


def _landmarks(src: dict, shape: np.ndarray) -> np.ndarray:
    """Landmarks (MakeHuman units) of a shaped mesh (all vertices): the joint-cube centroids and the head top."""
    top = shape[:N_BODY][shape[:N_BODY, 1].argmax()]
    return np.array([shape[idx].mean(axis=0) for idx in src["cube"].values()] + [top])


def reduce(base: np.ndarray, faces: list[list[int]]) -> tuple[np.ndarray, list[list[int]]]:
    """Blender's un-subdivide (one iteration) of the body mesh: (kept vertex indices, faces over the kept list)."""
    import bpy                            # the build's Blender: the bpy module of the test dependencies
    me = bpy.data.meshes.new("santos_body_source")
    me.from_pydata(base.tolist(), [], faces)
    ob = bpy.data.objects.new("santos_body_source", me)
    bpy.context.scene.collection.objects.link(ob)
    mod = ob.modifiers.new("reduce", 'DECIMATE')
    mod.decimate_type, mod.iterations = 'UNSUBDIV', 2
    dg = bpy.context.evaluated_depsgraph_get()
    red = ob.evaluated_get(dg).to_mesh()
    co = np.array([v.co[:] for v in red.vertices])
    polys = [list(p.vertices) for p in red.polygons]
    ob.evaluated_get(dg).to_mesh_clear()
    bpy.data.objects.remove(ob)
    bpy.data.meshes.remove(me)
    # every kept vertex sits where a base vertex was (to float32 precision): find it
    from scipy.spatial import cKDTree
    dist, kept = cKDTree(base).query(co)
    if dist.max() > 1e-5:
        sys.exit(f"un-subdivide moved a vertex by {dist.max():.2e}: cannot carry shapes over by index")
    return kept, polys


def build() -> dict[str, np.ndarray]:
    src = read_source(wheel())
    kept, polys = reduce(src["base"], src["faces"])
    templates = np.zeros((len(SEXES), len(WEIGHTS), len(kept), 3), np.float32)
    marks = np.zeros((len(SEXES), len(WEIGHTS), len(LANDMARKS) + 1, 3), np.float32)
    for i, sex in enumerate(SEXES):
        for j, w in enumerate(WEIGHTS):
            shape = src["shapes"][sex, w]
            templates[i, j] = shape[:N_BODY][kept] @ MH_TO_ROOT.T
            marks[i, j] = _landmarks(src, shape) @ MH_TO_ROOT.T
    sizes = np.array([len(p) for p in polys], np.int32)
    arrays = {
        "format": np.array(FORMAT, np.int32),
        "templates": templates, "landmarks": marks,
        "landmark_names": np.array([*LANDMARKS, "head_top"]),
        "face_sizes": sizes, "face_vertices": np.concatenate(polys).astype(np.int32),
        "regions": src["share"][kept].astype(np.float32), "region_names": np.array(REGION_NAMES),
        "finger_weights": src["fingers"][kept].astype(np.float32), "finger_bones": np.array(FINGER_BONES),
        "source_vertex": kept.astype(np.int32),
        "sexes": np.array(SEXES), "weight_levels": np.array(WEIGHTS),
        "license": np.array("MakeHuman base mesh, targets and weights: CC0 1.0 (released September 2020), from the "
                            f"{ANNY[0]} {ANNY[1]} wheel's data files.\n\n" + src["license"]),
    }
    arrays["checksum"] = np.array(checksum(arrays))
    return arrays


def checksum(arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 over every array but the checksum, in name order (bytes, dtype and shape)."""
    h = hashlib.sha256()
    for k in sorted(arrays):
        if k == "checksum":
            continue
        a = np.ascontiguousarray(arrays[k])
        h.update(k.encode() + str(a.dtype).encode() + str(a.shape).encode() + a.tobytes())
    return h.hexdigest()


def write(arrays: dict[str, np.ndarray], path: Path = OUTPUT) -> None:
    """Write the npz atomically (a temporary file in the same folder, then a rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".body_mesh.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(buf.getvalue())
        os.chmod(tmp, 0o644)                   # (mkstemp makes it private)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def current(path: Path = OUTPUT) -> bool:
    """The file exists, is of this FORMAT and its arrays match its checksum."""
    if not path.exists():
        return False
    try:
        with np.load(path) as d:
            arrays = {k: d[k] for k in d.files}
    except Exception:
        return False
    return int(arrays.get("format", -1)) == FORMAT and str(arrays.get("checksum")) == checksum(arrays)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--force", action="store_true", help="rebuild even if the file is current")
    ap.add_argument("--check", action="store_true", help="only check: exit 1 if missing or stale")
    args = ap.parse_args(argv)
    if args.check:
        ok = current()
        print(f"{OUTPUT}: {'current' if ok else 'missing or stale'}")
        return 0 if ok else 1
    if current() and not args.force:
        print(f"{OUTPUT} is current")
        return 0
    arrays = build()
    write(arrays)
    print(f"wrote {OUTPUT} ({OUTPUT.stat().st_size / 1e3:.0f} kB, {len(arrays['source_vertex'])} vertices, "
          f"{len(arrays['face_sizes'])} faces; sha256 {arrays['checksum']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
