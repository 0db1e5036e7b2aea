"""glTF 2.0 export (docs/gltf.md): validity under the Khronos glTF-Validator, and exactness.

The exactness tests read the .glb back with pygltflib and evaluate it with the glTF skinning
rules written out here from the glTF 2.0 specification, independently of the exporter's own
mapping code: node TRS -> local matrices, the node hierarchy -> global matrices, joint matrix =
global(joint) * inverseBindMatrix, the vertex = sum over JOINTS_n/WEIGHTS_n of weight * joint
matrix * position; accessors decoded from their bufferViews (normalized integers by glTF's
``max(c / (2^(b-1) - 1), -1)`` / ``c / (2^b - 1)``), Draco primitives decoded with DracoPy. The
result must match the skin the archive stores, ``stretchskin.open(...).frames(residual=False)``, within
1e-4 of the bounding-box diagonal (glTF has no residual layer; docs/gltf.md).

A second opinion comes from three.js: tests/gltf/three_skin.mjs loads the same files with
GLTFLoader (Draco through draco3d), plays the animation with an AnimationMixer and reads the
skinned vertices back (SkinnedMesh.getVertexPosition); they must match the decoder too.

The validator and three.js tests need node and the npm packages of tests/gltf
(``bash tests/gltf/ci.sh``); without them they fail, they do not skip.
"""
from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import stretchskin
from stretchskin.geometry import matrix_to_quat
from stretchskin.gltf import export_gltf, parse_frames

ROOT = Path(__file__).resolve().parents[1]
VALID = ROOT / "tests" / "vectors" / "valid"
VALIDATE_JS = ROOT / "tests" / "gltf" / "validate.js"
THREE_JS = ROOT / "tests" / "gltf" / "three_skin.mjs"
HORSE = ROOT.parent / "shared" / "data" / "mesh-animations" / "horse-gallop.npz"
TOLERANCE = 1e-4          # of the rest pose's bounding-box diagonal

import pygltflib  # noqa: E402  (the gltf extra is a test requirement: an ImportError fails the run)

# --------------------------------------------------------------------------------------------
# glTF semantics, from the specification


_NP = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


class Glb:
    """A loaded .glb: its JSON document, binary chunk, and decoded Draco primitives."""

    def __init__(self, path):
        self.doc = pygltflib.GLTF2().load_binary(str(path))
        self.bin = self.doc.binary_blob()
        self._draco = {}

    def view_bytes(self, index):
        bv = self.doc.bufferViews[index]
        return self.bin[bv.byteOffset or 0:(bv.byteOffset or 0) + bv.byteLength], bv.byteStride

    def accessor(self, index, *, raw=False):
        """Accessor values [count, components], as float64 (normalized ints dequantized) unless raw."""
        acc = self.doc.accessors[index]
        dtype = np.dtype(_NP[acc.componentType]).newbyteorder("<")
        c = _NCOMP[acc.type]
        data, stride = self.view_bytes(acc.bufferView)
        size = dtype.itemsize * c
        at = (acc.byteOffset or 0) + np.arange(acc.count)[:, None] * (stride or size) + np.arange(size)
        vals = np.frombuffer(data, dtype=np.uint8)[at].copy().view(dtype).reshape(acc.count, c)
        if raw:
            return vals
        vals = vals.astype(np.float64)
        if acc.normalized:
            bits = dtype.itemsize * 8
            if dtype.kind == "i":
                vals = np.maximum(vals / (2 ** (bits - 1) - 1), -1.0)
            else:
                vals = vals / (2 ** bits - 1)
        return vals

    def primitive_attributes(self, prim):
        """{semantic: values}, indices: from accessors, or from the Draco bitstream."""
        ext = (prim.extensions or {}).get("KHR_draco_mesh_compression")
        names = [k for k, v in vars(prim.attributes).items() if v is not None and not k.startswith("_")]
        if ext is None:
            out = {k: self.accessor(getattr(prim.attributes, k)) for k in names}
            out["indices"] = self.accessor(prim.indices, raw=True).reshape(-1, 3).astype(np.int64)
            return out
        import DracoPy
        data, _ = self.view_bytes(ext["bufferView"])
        m = DracoPy.decode(bytes(data))
        out = {}
        for k in names:
            acc = self.doc.accessors[getattr(prim.attributes, k)]
            vals = np.asarray(m.get_attribute_by_unique_id(ext["attributes"][k])["data"])
            assert len(vals) == acc.count, f"{k}: accessor count {acc.count}, Draco decoded {len(vals)}"
            vals = vals.astype(_NP[acc.componentType]).astype(np.float64)
            if acc.normalized:
                vals = vals / (2 ** (8 * np.dtype(_NP[acc.componentType]).itemsize) - 1)
            out[k] = vals
        out["indices"] = np.asarray(m.faces, dtype=np.int64).reshape(-1, 3)
        return out


def quat_xyzw_to_matrix(q):
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def trs(t, r, s):
    m = np.eye(4)
    m[:3, :3] = quat_xyzw_to_matrix(np.asarray(r, dtype=np.float64)) @ np.diag(s)
    m[:3, 3] = t
    return m


def slerp(a, b, u):
    d = float(np.dot(a, b))
    if d < 0:
        b, d = -b, -d
    if d > 0.9995:
        q = a + u * (b - a)
    else:
        th = np.arccos(d)
        q = (np.sin((1 - u) * th) * a + np.sin(u * th) * b) / np.sin(th)
    return q / np.linalg.norm(q)


def animated_trs(glb, anim, time):
    """{node: {path: value}} of the animation at ``time`` (LINEAR, glTF 3.11 / Appendix C)."""
    out = {}
    for ch in anim.channels:
        smp = anim.samplers[ch.sampler]
        assert smp.interpolation in (None, "LINEAR")         # the default is LINEAR
        t = glb.accessor(smp.input)[:, 0]
        v = glb.accessor(smp.output)
        k = int(np.clip(np.searchsorted(t, time, side="right") - 1, 0, len(t) - 1))
        if k == len(t) - 1 or time <= t[0]:
            val = v[k if time > t[0] else 0]
        else:
            u = (time - t[k]) / (t[k + 1] - t[k])
            val = slerp(v[k], v[k + 1], u) if ch.target.path == "rotation" else (1 - u) * v[k] + u * v[k + 1]
        out.setdefault(ch.target.node, {})[ch.target.path] = val
    return out


def global_matrices(glb, overrides):
    doc = glb.doc
    local = []
    for i, node in enumerate(doc.nodes):
        if node.matrix is not None:
            local.append(np.asarray(node.matrix, dtype=np.float64).reshape(4, 4).T)
            continue
        o = overrides.get(i, {})
        local.append(trs(o.get("translation", node.translation or [0, 0, 0]),
                         o.get("rotation", node.rotation or [0, 0, 0, 1]),
                         o.get("scale", node.scale or [1, 1, 1])))
    glob = [None] * len(doc.nodes)

    def visit(i, parent):
        glob[i] = parent @ local[i]
        for c in doc.nodes[i].children or []:
            visit(c, glob[i])
    for root in doc.scenes[doc.scene or 0].nodes:
        visit(root, np.eye(4))
    return glob


def skinned_positions(glb, time):
    """World positions [P, 3] of the (single) skinned primitive at ``time`` seconds."""
    doc = glb.doc
    node = next(n for n in doc.nodes if n.skin is not None)
    skin = doc.skins[node.skin]
    glob = global_matrices(glb, animated_trs(glb, doc.animations[0], time) if doc.animations else {})
    ibm = glb.accessor(skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)   # column-major
    joint = np.stack([glob[j] for j in skin.joints]) @ ibm                                  # [B, 4, 4]
    (prim,) = doc.meshes[node.mesh].primitives
    attr = glb.primitive_attributes(prim)
    pos = np.concatenate([attr["POSITION"], np.ones((len(attr["POSITION"]), 1))], axis=1)
    out = np.zeros((len(pos), 3))
    s = 0
    while f"JOINTS_{s}" in attr:
        jidx = attr[f"JOINTS_{s}"].astype(np.int64)
        w = attr[f"WEIGHTS_{s}"]
        for k in range(4):
            out += w[:, k:k + 1] * np.einsum("nij,nj->ni", joint[jidx[:, k], :3, :], pos)
        s += 1
    return out, attr


def frame_times(glb):
    doc = glb.doc
    return glb.accessor(doc.animations[0].samplers[0].input)[:, 0]


def diag(archive):
    v = archive.rig.vertices.astype(np.float64)
    return float(np.linalg.norm(v.max(0) - v.min(0)))


def max_error(glb_path, archive, frames, *, start=0, scene=np.eye(3), three=False):
    """Largest distance between the glTF's skinned vertices and the archive's decoded frames,
    over ``frames`` (archive frame indices), as a fraction of the bbox diagonal. The glTF is
    evaluated here (glTF semantics above) or, with ``three``, by three.js under node."""
    glb = Glb(glb_path)
    times = frame_times(glb)
    frames = list(frames)
    rest_points = glb.primitive_attributes(glb.doc.meshes[0].primitives[0])["POSITION"]
    if three:
        played = run_three(glb_path, [times[f - start] for f in frames])
    worst = 0.0
    for k, f in enumerate(frames):
        got = played[k] if three else skinned_positions(glb, float(times[f - start]))[0]
        want = archive.frames(f, f + 1, residual=False)[0].astype(np.float64) @ scene.T
        if "KHR_draco_mesh_compression" not in (glb.doc.extensionsUsed or []):
            assert len(got) == archive.rig.vertex_count
            err = np.linalg.norm(got - want, axis=1)
        else:          # Draco reorders vertices: match each point to the rest vertex it came from
            from scipy.spatial import cKDTree
            rest = archive.rig.vertices.astype(np.float64)
            d, cand = cKDTree(rest).query(rest_points, k=4)
            ok = d <= d[:, :1] + 1e-9 * diag(archive)
            e = np.linalg.norm(got[:, None, :] - want[cand], axis=2)
            err = np.where(ok, e, np.inf).min(1)
        worst = max(worst, float(err.max()))
    return worst / diag(archive)


# --------------------------------------------------------------------------------------------
# fixtures


def _node(package):
    node = shutil.which("node")
    if node is None:
        pytest.fail("node is not installed: the glTF-Validator and three.js tests need node and npm "
                    "(apt-get install nodejs npm, then bash tests/gltf/ci.sh)")
    if not (ROOT / "tests" / "gltf" / "node_modules" / package).is_dir():
        pytest.fail(f"the npm package {package} is not installed in tests/gltf: run bash tests/gltf/ci.sh")
    return node


def run_three(glb_path, times):
    """Skinned world positions [len(times), P, 3] as three.js's GLTFLoader + AnimationMixer play them."""
    node = _node("three")
    out = Path(str(glb_path) + ".three.f32")
    args = [repr(float(np.float32(t))) for t in times]          # the file's own float32 key times
    proc = subprocess.run([node, str(THREE_JS), str(glb_path), str(out), *args], capture_output=True, text=True,
                          timeout=300)
    if proc.returncode != 0:
        pytest.fail(f"three_skin.mjs failed ({proc.returncode}): {proc.stderr}")
    n = json.loads(proc.stdout)["vertices"]
    return np.fromfile(out, dtype="<f4").reshape(len(times), n, 3).astype(np.float64)


def run_validator(paths):
    node = _node("gltf-validator")
    proc = subprocess.run([node, str(VALIDATE_JS), *map(str, paths)], capture_output=True, text=True, timeout=300)
    if proc.returncode not in (0, 1):
        pytest.fail(f"validate.js failed ({proc.returncode}): {proc.stderr}")
    return [json.loads(line) for line in proc.stdout.splitlines() if line.strip()]


@pytest.fixture(scope="session")
def horse_archive(tmp_path_factory):
    """horse-gallop (48 frames, 8,431 vertices) encoded with the default options."""
    if not HORSE.is_file():
        pytest.fail(f"{HORSE} is missing (shared/data lies beside the repository)")
    d = np.load(HORSE)
    path = tmp_path_factory.mktemp("gltf") / "horse-gallop.ssk"
    stretchskin.encode(d["positions"], d["faces"], path)
    return path


@pytest.fixture(scope="session")
def horse_rig_archive(tmp_path_factory):
    """A hand-made rig on the horse: 12 bones fitted by Kabsch to vertex clusters, rest axes from
    the clusters' principal axes, per-frame scale along them, 6 influences (JOINTS_1 / WEIGHTS_1)
    with 16-bit weights; written with stretchskin.write."""
    from scipy.cluster.vq import kmeans2
    d = np.load(HORSE)
    pos = d["positions"].astype(np.float64)[:24]
    rest = pos[0]
    b, k = 12, 6
    centres, label = kmeans2(rest, b, seed=7, minit="++")
    pivots = np.array([rest[label == j].mean(0) for j in range(b)])
    ori, rot, trans, scale = [], [], [], []
    for j in range(b):
        x = rest[label == j] - pivots[j]
        _, _, vt = np.linalg.svd(x, full_matrices=False)
        o = vt.T * np.sign(np.linalg.det(vt.T))
        ori.append(matrix_to_quat(o))
        r_j, t_j, s_j = [], [], []
        for f in range(len(pos)):
            y = pos[f][label == j]
            c = y.mean(0)
            u, _, wt = np.linalg.svd((y - c).T @ x)
            r = u @ np.diag([1, 1, np.linalg.det(u @ wt)]) @ wt
            sd = np.sqrt(((y - c) @ r @ o) ** 2).mean(0) / np.sqrt((x @ o) ** 2).mean(0)
            r_j.append(matrix_to_quat(r))
            t_j.append(c)
            s_j.append(np.clip(sd, 0.5, 2.0))
        rot.append(r_j), trans.append(t_j), scale.append(s_j)
    dist = np.linalg.norm(rest[:, None, :] - pivots[None], axis=2)
    near = np.argsort(dist, axis=1)[:, :k]
    w = np.exp(-(np.take_along_axis(dist, near, 1) / (0.3 * dist.min(1, keepdims=True) + 0.05)) ** 2)
    w[:, 0] += 1e-3
    w /= w.sum(1, keepdims=True)
    rig = stretchskin.Rig(vertices=rest, faces=d["faces"], parents=[-1] * b, pivots=pivots, orientations=ori,
                          weight_indices=near, weight_values=w)
    motion = stretchskin.Motion(np.swapaxes(rot, 0, 1), np.swapaxes(trans, 0, 1), np.swapaxes(scale, 0, 1),
                                times=np.arange(len(pos)) / 24.0)
    path = tmp_path_factory.mktemp("gltf") / "horse-rig.ssk"
    stretchskin.write(path, rig, motion, metadata={"up": [1.0, 0.0, 0.0], "unit_m": 0.5}, weight_bits=16)
    return path


# --------------------------------------------------------------------------------------------
# the tests


def test_validator_runs_and_finds_errors(tmp_path):
    """The validator is really run: a broken file is reported with errors."""
    out = tmp_path / "minimal.glb"
    export_gltf(VALID / "minimal.ssk", out)
    doc = pygltflib.GLTF2().load_binary(str(out))
    doc.accessors[0].count += 1000                         # POSITION past its bufferView
    doc.save_binary(str(tmp_path / "broken.glb"))
    (report,) = run_validator([tmp_path / "broken.glb"])
    assert report["errors"] > 0, report


@pytest.mark.parametrize("options", [{}, {"quantize": True}, {"draco": True}, {"draco": True, "quantize": True},
                                     {"normals": False, "scene_axes": False}],
                         ids=["plain", "quantize", "draco", "draco+quantize", "bare"])
def test_validator_worm_and_horse(tmp_path, horse_archive, options):
    paths = []
    for name, src in (("worm-100", VALID / "worm-100.ssk"), ("horse-gallop", horse_archive)):
        paths.append(tmp_path / f"{name}.glb")
        export_gltf(src, paths[-1], **options)
    for report in run_validator(paths):
        errors = [m for m in report["messages"] if m["severity"] == 0]
        warnings = [m for m in report["messages"] if m["severity"] == 1]
        assert report["errors"] == 0, (report["file"], errors[:10])
        assert report["warnings"] == 0, (report["file"], warnings[:10])


def test_validator_other_vectors(tmp_path, horse_rig_archive):
    paths = []
    for name in ("worm-scaled", "sibernetic-split", "minimal"):
        paths.append(tmp_path / f"{name}.glb")
        export_gltf(VALID / f"{name}.ssk", paths[-1])
    paths.append(tmp_path / "horse-rig.glb")
    export_gltf(horse_rig_archive, paths[-1], quantize=True)
    for report in run_validator(paths):
        assert report["errors"] == 0, (report["file"], report["messages"][:10])


@pytest.mark.parametrize("options", [{}, {"quantize": True}, {"draco": True}],
                         ids=["plain", "quantize", "draco"])
def test_matches_decoder_worm(tmp_path, options):
    out = tmp_path / "worm.glb"
    archive = stretchskin.open(VALID / "worm-100.ssk")
    export_gltf(archive, out, scene_axes=False, **options)
    err = max_error(out, archive, [0, 1, 31, 32, 63, 64, 99])
    assert err < TOLERANCE, err


def test_matches_decoder_with_scale(tmp_path):
    """worm-scaled: per-bone scale along the rest axes becomes the joint node's scale."""
    out = tmp_path / "worm-scaled.glb"
    archive = stretchskin.open(VALID / "worm-scaled.ssk")
    assert archive.motion(0, 1).scales is not None
    export_gltf(archive, out, scene_axes=False)
    err = max_error(out, archive, range(0, 24, 3))
    assert err < 1e-5, err


def test_matches_decoder_horse(tmp_path, horse_archive):
    archive = stretchskin.open(horse_archive)
    for options in ({}, {"quantize": True}, {"draco": True}):
        out = tmp_path / "horse.glb"
        export_gltf(archive, out, scene_axes=False, **options)
        err = max_error(out, archive, [0, 7, 23, 47])
        assert err < TOLERANCE, (options, err)


def test_matches_decoder_six_influences_scale_u16(tmp_path, horse_rig_archive):
    """6 influences (two joint sets), 16-bit weights, rest orientations not identity, scale."""
    archive = stretchskin.open(horse_rig_archive)
    assert archive.rig.influences == 6 and archive.weight_max == 65535
    for options in ({}, {"quantize": True}, {"draco": True}):
        out = tmp_path / "horse-rig.glb"
        export_gltf(archive, out, scene_axes=False, **options)
        doc = pygltflib.GLTF2().load_binary(str(out))
        attrs = vars(doc.meshes[0].primitives[0].attributes)
        assert attrs.get("JOINTS_1") is not None and attrs.get("WEIGHTS_1") is not None
        assert doc.accessors[attrs["WEIGHTS_0"]].componentType == 5123          # u16 normalized
        err = max_error(out, archive, [0, 5, 17, 23])
        assert err < TOLERANCE, (options, err)


def test_many_bones_u16_joints(tmp_path):
    """300 bones: u16 joint indices; a bone repeated in two slots of a vertex is merged."""
    rng = np.random.default_rng(3)
    n, b = 900, 300
    xy = np.stack(np.meshgrid(np.arange(30.0), np.arange(30.0)), -1).reshape(-1, 2)
    verts = np.concatenate([xy, np.zeros((n, 1))], 1)
    i = np.arange(29 * 30).reshape(29, 30)[:, :29].ravel()
    faces = np.concatenate([np.stack([i, i + 1, i + 30], 1), np.stack([i + 1, i + 31, i + 30], 1)])
    pivots = np.concatenate([rng.uniform(0, 29, (b, 2)), np.zeros((b, 1))], 1)
    near = np.argsort(np.linalg.norm(verts[:, None] - pivots[None], axis=2), 1)[:, :3]
    near[::7, 2] = near[::7, 0]                                        # a repeated bone
    w = rng.uniform(0.2, 1.0, (n, 3))
    w /= w.sum(1, keepdims=True)
    ori = rng.normal(size=(b, 4))
    ori /= np.linalg.norm(ori, axis=1, keepdims=True)
    rig = stretchskin.Rig(vertices=verts, faces=faces, parents=[-1] * b, pivots=pivots, orientations=ori,
                          weight_indices=near, weight_values=w)
    f = 5
    ang = rng.normal(scale=0.2, size=(f, b, 3))
    from stretchskin.geometry import rotvec_to_quat
    motion = stretchskin.Motion(rotvec_to_quat(ang), pivots + rng.normal(scale=0.3, size=(f, b, 3)),
                                np.exp(rng.normal(scale=0.1, size=(f, b, 3))))
    src = tmp_path / "grid.ssk"
    stretchskin.write(src, rig, motion)
    archive = stretchskin.open(src)
    out = tmp_path / "grid.glb"
    export_gltf(archive, out, scene_axes=False)
    doc = pygltflib.GLTF2().load_binary(str(out))
    assert doc.accessors[doc.meshes[0].primitives[0].attributes.JOINTS_0].componentType == 5123
    (report,) = run_validator([out])
    assert report["errors"] == 0 and report["warnings"] == 0, report["messages"][:10]
    assert max_error(out, archive, range(f)) < TOLERANCE


def test_weights_sum_exactly(tmp_path, horse_rig_archive):
    for src, wmax in ((VALID / "worm-100.ssk", 255), (horse_rig_archive, 65535)):
        out = tmp_path / "w.glb"
        export_gltf(src, out)
        glb = Glb(out)
        prim = glb.doc.meshes[0].primitives[0]
        total = 0
        s = 0
        while getattr(prim.attributes, f"WEIGHTS_{s}", None) is not None:
            total = total + glb.accessor(getattr(prim.attributes, f"WEIGHTS_{s}"), raw=True).astype(np.int64).sum(1)
            s += 1
        assert np.all(total == wmax)


def test_scene_axes_up_is_y(tmp_path, horse_rig_archive):
    """With scene_axes, the skeleton node turns META up to +Y and scales by unit_m, nothing else."""
    archive = stretchskin.open(horse_rig_archive)
    out = tmp_path / "axes.glb"
    export_gltf(archive, out)
    doc = pygltflib.GLTF2().load_binary(str(out))
    skel = doc.nodes[doc.skins[0].skeleton]
    m = quat_xyzw_to_matrix(np.asarray(skel.rotation, dtype=np.float64))
    assert np.allclose(m @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-7)
    assert skel.scale == [0.5, 0.5, 0.5]
    err = max_error(out, archive, [0, 9], scene=0.5 * m)
    assert err < TOLERANCE * 0.5, err


def test_frames_and_fps(tmp_path):
    archive = stretchskin.open(VALID / "worm-100.ssk")
    out = tmp_path / "part.glb"
    r = export_gltf(archive, out, frames="40:60", fps=10, scene_axes=False)
    assert r.frames == (40, 60)
    t = frame_times(Glb(out))
    assert len(t) == 20 and np.allclose(t, np.arange(20) / 10)
    assert max_error(out, archive, [40, 51, 59], start=40) < TOLERANCE
    r = export_gltf(archive, out, frames="90:", scene_axes=False)
    t = frame_times(Glb(out))
    assert np.allclose(t, archive.times[90:] - archive.times[90], atol=1e-6)
    assert parse_frames(":10", 100) == (0, 10) and parse_frames("-5:", 100) == (95, 100)
    for bad in ("5:5", "a:b", "1:2:3"):
        with pytest.raises(stretchskin.InputError):
            parse_frames(bad, 100)


@pytest.mark.parametrize("options", [{}, {"quantize": True}, {"draco": True, "quantize": True}],
                         ids=["plain", "quantize", "draco+quantize"])
def test_three_js_plays_it_like_the_decoder(tmp_path, horse_archive, horse_rig_archive, options):
    """three.js (GLTFLoader, AnimationMixer, SkinnedMesh) reproduces the decoder's frames."""
    for src, frames, opts in ((VALID / "worm-100.ssk", [0, 1, 50, 99], {}),
                              (VALID / "worm-scaled.ssk", [0, 11, 23], {}),
                              (horse_archive, [0, 24, 47], {"fps": 30}),
                              (horse_rig_archive, [0, 12, 23], {})):
        archive = stretchskin.open(src)
        out = tmp_path / f"{Path(src).stem}.glb"
        export_gltf(archive, out, **opts, **options)
        q, unit = scene_rotation(out)
        err = max_error(out, archive, frames, scene=unit * q, three=True)
        assert err < TOLERANCE, (src, options, err)


def scene_rotation(glb_path):
    """The skeleton node's rotation matrix and uniform scale."""
    doc = pygltflib.GLTF2().load_binary(str(glb_path))
    skel = doc.nodes[doc.skins[0].skeleton]
    r = quat_xyzw_to_matrix(np.asarray(skel.rotation or [0, 0, 0, 1], dtype=np.float64))
    s = skel.scale or [1.0, 1.0, 1.0]
    assert s[0] == s[1] == s[2]
    return r, float(s[0])


def test_deterministic(tmp_path):
    """The same archive and options give the same bytes."""
    for options in ({}, {"draco": True, "quantize": True}):
        a, b = tmp_path / "a.glb", tmp_path / "b.glb"
        export_gltf(VALID / "worm-scaled.ssk", a, **options)
        export_gltf(VALID / "worm-scaled.ssk", b, **options)
        assert a.read_bytes() == b.read_bytes()


def test_cli(tmp_path, capsys):
    from stretchskin.cli import main
    out = tmp_path / "cli.glb"
    assert main(["export-gltf", str(VALID / "worm-100.ssk"), str(out), "--frames", "0:10", "--fps", "30",
                 "--draco"]) == 0
    assert "KHR_draco_mesh_compression" in capsys.readouterr().out
    assert out.stat().st_size > 0
    assert not list(tmp_path.glob(".*.part"))                  # atomic: no temporary left behind
    assert main(["export-gltf", str(VALID / "worm-100.ssk"), str(out), "--frames", "7:3"]) == 64     # usage
