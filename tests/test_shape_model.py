"""The PCA shape model (paper 1 sec. 2.5): exactness, ordering, files, known factors, the CLI."""
import json
import subprocess
import sys

import numpy as np
import pytest

from anatomic_hand.backend import builtin, io, kinematics, shape_model, skinning, synth
from anatomic_hand.backend.errors import AnatomicHandError
from anatomic_hand.backend.rotations import rotvec_to_matrix


@pytest.fixture(scope="module")
def population(ref):
    return synth.population(ref, 12, 7)


@pytest.fixture(scope="module")
def model(ref, population):
    return shape_model.build(population, ref.skin_faces, ref.skeleton.names, seed=1)


def test_all_modes_reconstruct_every_training_shape_and_its_skeleton(model, population):
    assert model.n_modes == len(population) - 1
    for s in population:
        p = shape_model.project(model, s.vertices, align=False)
        assert np.abs(p.instance - s.vertices).max() < 1e-6
        heads, tails, affine = model.skeleton(p.z)
        assert np.abs(heads - s.heads).max() < 1e-6 and np.abs(tails - s.tails).max() < 1e-6
        assert np.abs(affine - s.affine).max() < 1e-9


def test_zero_modes_give_the_mean(model, population):
    assert np.allclose(model.instance(), np.mean([s.vertices for s in population], axis=0), atol=1e-9)
    heads, _, _ = model.skeleton(np.zeros(3))
    assert np.allclose(heads, np.mean([s.heads for s in population], axis=0), atol=1e-9)


def test_modes_are_orthonormal_and_ordered(model):
    F = model.modes.reshape(model.n_modes, -1)
    assert np.allclose(F @ F.T, np.eye(model.n_modes), atol=1e-9)
    assert np.all(np.diff(model.variances) <= 0) and model.variances[-1] > 0
    assert np.isclose(model.compactness()[-1], 1.0)
    # +1 SD of the first mode grows the hand (the sign convention)
    big = model.instance([1.0])
    assert np.linalg.norm(big, axis=1).mean() > np.linalg.norm(model.mean, axis=1).mean()


def test_scale_dominates_the_first_mode(model, population):
    size = [np.sqrt((s.vertices ** 2).sum(axis=1).mean()) for s in population]
    assert abs(np.corrcoef(model.scores[:, 0], size)[0, 1]) > 0.9
    assert model.compactness()[0] > 0.5


def test_known_number_of_generating_factors_is_recovered(ref):
    shapes = synth.population(ref, 15, 3, factors=("size", "breadth", "finger_length"))
    m = shape_model.build(shapes, ref.skin_faces, ref.skeleton.names, quality=False)
    share = m.variances / m.total_variance
    assert m.n_modes == 3 or share[3] < 1e-8
    assert np.isclose(m.compactness()[2], 1.0, atol=1e-8) and share[2] > 1e-4


def test_file_round_trip(model, tmp_path):
    io.write_model(tmp_path / "m.npz", model)
    back = io.read_model(tmp_path / "m.npz")
    for k in io.MODEL_ARRAYS:
        assert np.array_equal(getattr(back, k), getattr(model, k)), k
    assert back.bone_names == model.bone_names and back.quality == model.quality
    (tmp_path / "bad.npz").write_bytes(b"not a model")
    with pytest.raises(AnatomicHandError):
        io.read_model(tmp_path / "bad.npz")


def test_projection_undoes_a_rigid_placement_and_sampling_stays_in_range(model, population):
    R = rotvec_to_matrix([0.3, -0.2, 0.5])
    moved = population[2].vertices @ R.T + [40.0, -3.0, 12.0]
    p = shape_model.project(model, moved)
    assert p.residual_mm < 1e-4 and np.abs(p.instance - population[2].vertices).max() < 1e-3
    z = shape_model.sample(model, 200, 5)
    assert z.shape == (200, model.n_modes) and np.abs(z).max() <= 3.0
    with pytest.raises(AnatomicHandError):
        shape_model.project(model, moved[:-1])


def test_quality_figures(model):
    q = model.quality
    gen = q["generalisation_mm"]
    assert len(gen) == q["n_training"] - 1 and gen[0] > gen[-1] > 0
    spec = q["specificity_mm"]
    # this 12-hand model: 0.95-1.53 mm (the built-in model's README figure, 0.9-1.6, is tested with it)
    assert spec["modes"][0] == 1 and all(0.6 < s < 2.2 for s in spec["surface_mm"])
    assert all(s <= v + 1e-9 for s, v in zip(spec["surface_mm"], spec["vertex_mm"]))


def test_exact_pose_normalisation_leaks_no_pose(ref, model):
    """One subject in several poses, normalised with its true pose: the pose leaves no trace in the shape."""
    skel, binding = ref.skeleton, ref.binding
    rng = np.random.default_rng(8)
    subject = synth.make_subject(ref, rng, pose="random")
    shapes = []
    for _ in range(3):
        pose = subject.pose.with_(angles=synth.sample_pose(skel, rng))
        st = kinematics.forward(skel, pose)
        posed = skinning.pose_vertices(st, binding, subject.rest_vertices)
        unposed = skinning.unpose_vertices(st, binding, posed)
        shapes.append(skinning.rest_shape(skel, binding, unposed, pose.scales, pose.global_scale).vertices)
    assert shape_model.pose_leakage(model, shapes) < 1e-12


def test_pose_leakage_of_a_part_is_relative_to_that_part(model):
    """A part's leakage ignores where the whole shape sits; one SD of a mode is one mode's share."""
    part = np.arange(0, len(model.mean), 3)
    shifted = [model.mean, model.mean + [5.0, 0.0, 0.0]]
    assert shape_model.pose_leakage(model, shifted) > 0
    assert shape_model.pose_leakage(model, shifted, part) < 1e-20
    a = np.zeros(model.n_modes)
    a[0] = 1.0
    P = model.modes[0, part] - model.modes[0, part].mean(axis=0)
    Q = model.modes[:, part] - model.modes[:, part].mean(axis=1, keepdims=True)
    # +1 and -1 SD of mode 0: the two shapes' variance is 2 * var_0 * |mode 0 on the part|^2
    expected = 2 * model.variances[0] * (P ** 2).sum() / (model.variances * (Q ** 2).sum(axis=(1, 2))).sum()
    assert np.isclose(shape_model.pose_leakage(model, [model.instance(a), model.instance(-a)], part), expected)


def cli(*args):
    return subprocess.run([sys.executable, "-m", "anatomic_hand.cli", *map(str, args)], capture_output=True, text=True)


@pytest.mark.slow
def test_model_commands_on_fit_folders(ref, population, tmp_path):
    fits = tmp_path / "fits"
    for k, s in enumerate(population[:5]):       # fit folders as anatomic-hand fit writes them
        io.write_ply(fits / f"f{k}" / "normalised.ply", s.vertices, ref.skin_faces)
        io.write_rest_skeleton(fits / f"f{k}" / "normalised_skeleton.npz", s, ref.skeleton.names)
    r = cli("model", fits, "--out", tmp_path / "model.npz", "--variance", "0.99")
    assert r.returncode == 0, r.stderr
    m = io.read_model(tmp_path / "model.npz")
    assert len(m.scores) == 5 and m.compactness()[-1] >= 0.99 - 1e-9
    r = cli("model-report", tmp_path / "model.npz", "--out", tmp_path / "report")
    assert r.returncode == 0, r.stderr
    rep = json.loads((tmp_path / "report" / "report.json").read_text())
    assert rep["n_training"] == 5 and "generalisation_mm" in rep["quality"]
    png = (tmp_path / "report" / "modes.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 10000
    curves = (tmp_path / "report" / "curves.svg").read_text()
    assert "Compactness" in curves and "Generalisation" in curves and "Specificity" in curves
    modes = (tmp_path / "report" / "modes.svg").read_text()
    assert "mode 1, \u22123 SD" in modes and "per-vertex variance" in modes and "<image" in modes
    r = cli("model-sample", tmp_path / "model.npz", "--count", 2, "--out", tmp_path / "samples")
    assert r.returncode == 0 and (tmp_path / "samples" / "hand_001.ply").is_file()
    r = cli("model-project", tmp_path / "model.npz", fits / "f3" / "normalised.ply", "--out", tmp_path / "c.json")
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "c.json").read_text())["residual_mm"] < 1.0   # 99% of the variance kept
    # bad input: a folder without fits, a mesh of another topology
    r = cli("model", tmp_path / "samples", "--out", tmp_path / "x.npz")
    assert r.returncode == 2 and "no fits" in r.stderr and not (tmp_path / "x.npz").exists()
    import trimesh

    ball = trimesh.creation.icosphere(3, radius=80.0)
    io.write_ply(tmp_path / "ball.ply", ball.vertices, ball.faces)
    r = cli("model-project", tmp_path / "model.npz", tmp_path / "ball.ply", "--out", tmp_path / "c2.json")
    assert r.returncode == 2 and "reference topology" in r.stderr and not (tmp_path / "c2.json").exists()


def test_modes_picture_shows_the_hands_shaded_coloured_and_labelled(model):
    pytest.importorskip("matplotlib")
    from io import BytesIO

    import matplotlib.image

    from anatomic_hand.backend import model_report

    fig = model_report.modes_figure(model, n_modes=2)
    first = fig.subfigs[0]
    assert [ax.get_title() for ax in first.axes[:3]] == ["mode 1, \u22123 SD", "mode 1, mean", "mode 1, +3 SD"]
    assert first.axes[3].get_xlabel() == "per-vertex variance (mm\u00b2)"          # the colour bar
    buf = BytesIO()
    fig.savefig(buf, format="png", dpi=60)
    px = matplotlib.image.imread(BytesIO(buf.getvalue()))[..., :3]
    hand = px[(px < 0.9).any(axis=2) & (np.ptp(px, axis=2) > 0.05)]     # coloured: not white, not grey text
    assert len(hand) > 0.05 * px.shape[0] * px.shape[1]
    assert np.ptp(hand.sum(axis=1)) > 0.5                                 # shaded and coloured, not flat


def test_model_report_without_matplotlib(model, tmp_path, monkeypatch):
    """The figures need the report extra; the numbers do not, and the command says what to install."""
    from anatomic_hand.backend import model_report

    io.write_model(tmp_path / "m.npz", model)
    code = ("import sys; sys.modules['matplotlib'] = None; from anatomic_hand.cli import main; "
            "sys.exit(main(sys.argv[1:]))")
    r = subprocess.run([sys.executable, "-c", code, "model-report", str(tmp_path / "m.npz"), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "pip install 'anatomic-hand[report]'" in r.stderr
    assert not (tmp_path / "o").exists()
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    with pytest.raises(model_report.NoMatplotlib, match="anatomic-hand\\[report\\]"):
        model_report.write_report(model, tmp_path / "a")
    assert not (tmp_path / "a").exists()
    rep = model_report.write_report(model, tmp_path / "b", figures=False)
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == ["report.json"]
    assert json.loads((tmp_path / "b" / "report.json").read_text())["n_modes"] == rep["n_modes"] == model.n_modes


@pytest.mark.slow
def test_builtin_model_is_the_synthetic_population(ref):
    m = builtin.model("right")
    assert len(m.scores) == builtin.POPULATION and m.n_modes == builtin.POPULATION - 1
    surface = m.quality["specificity_mm"]["surface_mm"]                  # README: 0.9-1.6 mm (0.89-1.56)
    assert 0.85 <= min(surface) and max(surface) <= 1.6, surface
    assert m.compactness()[0] > 0.8 and m.compactness()[3] > 0.95       # paper 1: > 90% and > 97%
    assert {"generalisation_mm", "specificity_mm", "compactness"} <= set(m.quality)
    again = builtin.model("right")                                 # from the disk cache
    assert np.array_equal(again.modes, m.modes)
    left = builtin.model("left")
    assert left.side == "left" and np.allclose(left.variances, m.variances, rtol=1e-6)


def test_mirrored_model_is_the_model_of_the_mirrored_population(ref, ref_left):
    right = shape_model.build(synth.population(ref, 4, 9), ref.skin_faces, ref.skeleton.names, quality=False)
    left = shape_model.build(synth.population(ref_left, 4, 9), ref_left.skin_faces, ref_left.skeleton.names,
                             side="left", quality=False)
    m = shape_model.mirrored(right)
    assert m.bone_names == left.bone_names and np.array_equal(m.faces, left.faces)
    assert np.allclose(m.mean, left.mean, atol=1e-9) and np.allclose(m.modes, left.modes, atol=1e-7)
    assert np.allclose(m.skeleton_mean, left.skeleton_mean, atol=1e-9)
    assert np.allclose(m.skeleton_modes, left.skeleton_modes, atol=1e-6)


def test_generalisation_is_the_leave_one_out_of_direct_svds():
    """The Gram-matrix leave-one-out equals PCA of the others by a direct SVD, shape by shape, mode by mode."""
    rng = np.random.default_rng(4)
    X = rng.normal(size=(9, 60)) * np.linspace(4.0, 0.2, 60) + 100.0
    want = np.zeros((len(X), len(X) - 1))
    for i in range(len(X)):
        others = np.delete(X, i, axis=0)
        mean = others.mean(axis=0)
        Vt = np.linalg.svd(others - mean, full_matrices=False)[2][:len(X) - 2]
        r = X[i] - mean
        for m in range(len(X) - 1):
            resid = r - Vt[:m].T @ (Vt[:m] @ r)
            want[i, m] = np.linalg.norm(resid.reshape(-1, 3), axis=1).mean()
    assert np.allclose(shape_model.generalisation(X), want.mean(axis=0), atol=1e-9)
    assert np.allclose(shape_model.generalisation(X, max_modes=3), want.mean(axis=0)[:4], atol=1e-9)
