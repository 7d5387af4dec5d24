"""The procedural reference hand: proportions, mesh quality, bones, landmarks, mirror, CLI."""
import subprocess
import sys
import time

import numpy as np

from anatomic_hand.backend import geometry, naming
from anatomic_hand.backend.anatomy import tables
from shapes import edge_lengths


def _extent_along(points, direction):
    s = points @ direction
    return s.max() - s.min()


def test_proportions_of_a_50th_percentile_adult(ref):
    skel, v = ref.skeleton, ref.skin_vertices
    wrist = skel.heads[skel.bone("wrist")]
    hand_len = np.linalg.norm(ref.landmarks["tip3"] - wrist)
    assert tables.HAND_LENGTH_MM[0] <= hand_len <= tables.HAND_LENGTH_MM[1]
    # breadth at the metacarpal heads: skin extent across the palm (z) in a thin slab through MCP2..5
    mcp_y = np.mean([skel.heads[skel.bone(naming.proximal(d))][1] for d in (2, 3, 4, 5)])
    slab = v[np.abs(v[:, 1] - mcp_y) < 4.0]
    breadth = slab[:, 2].max() - slab[slab[:, 0] < 30][:, 2].min()
    hand_width = _extent_along(slab[slab[:, 2] < 48], np.array([0, 0, 1.0]))
    assert tables.HAND_BREADTH_MM[0] <= min(breadth, hand_width) <= tables.HAND_BREADTH_MM[1] + 2
    forearm = np.linalg.norm(skel.heads[skel.bone("humerus")] - wrist)
    assert tables.FOREARM_LENGTH_MM[0] <= forearm <= tables.FOREARM_LENGTH_MM[1]
    assert v[:, 1].max() > skel.heads[skel.bone("humerus")][1] + 40  # an upper-arm stub above the elbow


def test_skin_is_one_closed_manifold_without_self_intersections(ref):
    v, f = ref.skin_vertices, ref.skin_faces
    assert 8000 <= len(v) <= 15000
    rep = geometry.mesh_topology_report(v, f)
    assert rep == {"watertight": True, "winding_consistent": True, "euler": 2, "components": 1, "unreferenced": 0}
    assert len(geometry.self_intersections(v, f)) == 0
    # outward orientation: positive volume
    assert np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() > 0


def test_skin_is_fairly_uniform_and_smooth(ref):
    v, f = ref.skin_vertices, ref.skin_faces
    e = edge_lengths(v, f)
    assert e.std() / e.mean() < 0.35
    assert np.percentile(e, 1) > 0.3 * e.mean()
    # smooth: neighbouring face normals turn by little (no voxel staircase)
    n = geometry.face_normals(v, f)
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    key = np.sort(edges, axis=1)
    order = np.lexsort(key.T[::-1])
    k = key[order]
    faces_of = np.tile(np.arange(len(f)), 3)[order]
    same = (k[1:] == k[:-1]).all(axis=1)
    cos = np.einsum("ij,ij->i", n[faces_of[1:][same]], n[faces_of[:-1][same]])
    assert np.median(np.degrees(np.arccos(np.clip(cos, -1, 1)))) < 12


def test_mechanical_skin_and_embedding(ref):
    lv, lf = ref.low_vertices, ref.low_faces
    assert 2500 <= len(lf) <= 3500
    rep = geometry.mesh_topology_report(lv, lf)
    assert rep["watertight"] and rep["components"] == 1
    _, d, _, _ = geometry.MeshQuery(lv, lf).closest(ref.skin_vertices)
    assert d.max() <= 2.0
    assert np.allclose(ref.high_from_low(lv), ref.skin_vertices, atol=1e-6)
    # moving the low-res mesh rigidly moves the high-res skin with it
    R = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    assert np.allclose(ref.high_from_low(lv @ R.T + 5.0), ref.skin_vertices @ R.T + 5.0, atol=1e-6)


def test_points_off_the_mechanical_skin_are_embedded_exactly(ref):
    """Points a few millimetres off the mechanical mesh (a personal hand's skin re-embedded after a warp, a
    skin of other proportions) are reproduced exactly, each in a triangle it lies over or just beside: Newton
    from the closest triangle alone ran far off it for some of them (errors of metres at 3 mm off, before
    geometry.embed tried the triangles around it)."""
    normals = geometry.vertex_normals(ref.skin_vertices, ref.skin_faces)
    for offset in (-4.0, -2.0, 2.0, 4.0):
        points = ref.skin_vertices + offset * normals
        fid, coords = geometry.embed(points, ref.low_vertices, ref.low_faces)
        assert np.abs(geometry.unembed(ref.low_vertices, ref.low_faces, fid, coords) - points).max() < 1e-6
        assert geometry._excursion(coords).max() < 0.5       # over its triangle or just beside it


def test_bone_meshes_closed_and_inside_the_skin(ref):
    expected = set(naming.CARPALS) | {"radius", "ulna", "humerus"} | {
        b for d in naming.DIGITS for b in (naming.metacarpal(d),) + naming.phalanges(d)}
    assert set(ref.bones) == expected and len(expected) == 30
    q = geometry.MeshQuery(ref.skin_vertices, ref.skin_faces)
    for name, (v, f) in ref.bones.items():
        rep = geometry.mesh_topology_report(v, f)
        assert rep["watertight"] and rep["euler"] == 2, name
        assert geometry.points_inside(v[:1], ref.skin_vertices, ref.skin_faces).all(), name
        _, d, _, _ = q.closest(v)
        assert d.min() >= 1.5, f"{name}: only {d.min():.2f} mm of soft tissue"


def test_joint_centres_sit_in_the_articular_heads(ref):
    skel = ref.skeleton
    for d in (2, 3, 4, 5):
        mcp = skel.heads[skel.bone(naming.proximal(d))]
        v, _ = ref.bones[naming.metacarpal(d)]
        # the metacarpal head surrounds the MCP centre: its distal end lies just beyond it
        axis = mcp - skel.heads[skel.bone(naming.metacarpal(d))]
        axis /= np.linalg.norm(axis)
        beyond = (v - mcp) @ axis
        assert 3.0 < beyond.max() < 7.0


def test_landmarks_and_feature_points(ref):
    assert list(ref.landmarks) == list(tables.LANDMARKS)
    assert list(ref.feature_points) == list(tables.FEATURE_POINTS)
    q = geometry.MeshQuery(ref.skin_vertices, ref.skin_faces)
    pts = np.array(list(ref.landmarks.values()) + list(ref.feature_points.values()))
    assert q.closest(pts)[1].max() < 1e-6  # on the skin
    skel = ref.skeleton
    for d in (2, 3, 4, 5):
        b = skel.bone(naming.middle(d))
        dorsal = -skel.frames[b][0]
        assert (ref.landmarks[f"pip{d}"] - skel.heads[b]) @ dorsal > 5.0
    assert ref.landmarks["wrist_radial"][2] > 25 > -25 > ref.landmarks["wrist_ulnar"][2]
    assert ref.landmarks["elbow_pit"][0] > 20


def test_left_reference_is_the_mirror(ref, ref_left):
    assert ref_left.side == "left"
    assert np.allclose(ref_left.skin_vertices, ref.skin_vertices * [1, 1, -1])
    rep = geometry.mesh_topology_report(ref_left.skin_vertices, ref_left.skin_faces)
    assert rep["winding_consistent"]
    assert np.einsum("ij,ij->i", ref_left.skin_vertices[ref_left.skin_faces[:, 0]],
                     np.cross(ref_left.skin_vertices[ref_left.skin_faces[:, 1]],
                              ref_left.skin_vertices[ref_left.skin_faces[:, 2]])).sum() > 0
    assert np.allclose(ref_left.high_from_low(ref_left.low_vertices), ref_left.skin_vertices, atol=1e-6)
    assert all(n.endswith(".L") for n in ref_left.skeleton.names)


def test_masses_are_plausible(ref):
    m = dict(zip(ref.skeleton.base_names, ref.masses_kg))
    hand = sum(v for k, v in m.items() if k not in ("radius", "ulna", "humerus"))
    assert 0.3 < hand < 0.7           # Winter (2009): hand ~0.6% of 75 kg = 0.45 kg
    assert 0.8 < m["radius"] + m["ulna"] < 1.8   # forearm ~1.6% of 75 kg = 1.2 kg
    assert 0.002 < m["distal5"] < m["proximal3"] < 0.05


def test_reference_command_writes_the_folder(tmp_path):
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "anatomic_hand.backend.cli", "reference", "--out", str(tmp_path / "r"),
                          "--side", "left"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert time.perf_counter() - t0 < 60  # the 10 s budget is measured by `make bench`
    r = tmp_path / "r"
    for name in ("skin.ply", "skin_low.ply", "skeleton.json", "landmarks.json", "feature_points.json",
                 "weights.npz"):
        assert (r / name).is_file(), name
    assert len(list((r / "bones").glob("*.L.ply"))) == 30
    import json

    sk = json.loads((r / "skeleton.json").read_text())
    assert sk["units"] == "mm" and "proximal2.L" in sk["bones"]
    dof = sk["bones"]["middle2.L"]["dofs"][0]
    assert dof["name"] == "flexion" and dof["min_deg"] == 0 and dof["max_deg"] == 100
    from anatomic_hand.backend import io

    W, names = io.read_weights(r / "weights.npz")
    assert W.shape[1] == len(names) == len(sk["bones"])
    assert not list(r.glob(".*tmp*"))


def test_reference_is_deterministic(ref):
    from anatomic_hand.backend.anatomy.reference import build_skin

    v, f = build_skin()
    assert np.array_equal(f, ref.skin_faces) and np.allclose(v, ref.skin_vertices, atol=1e-12)
