"""Muscle-driven animation (paper 2 sec. 3.1, 4): the table, pseudo-muscle dynamics, keyframes, geometric
muscles, the mass-spring skin, the animate and solve-contractions commands."""
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from anatomic_hand.backend import controls, io, naming
from anatomic_hand.backend.errors import AnatomicHandError
from anatomic_hand.backend.muscles import animate, geometric, keys, pseudo, skin, solve, table


@pytest.fixture(scope="module")
def system(ref):
    return pseudo.build_system(ref.skeleton, ref.masses_kg)


def run(system, contraction, seconds, dt=1 / 240):
    st = pseudo.PseudoState.rest(system.skeleton)
    path = []
    for _ in range(int(round(seconds / dt))):
        st = pseudo.step(system, st, contraction, dt)
        path.append(st.angles)
    return st, np.array(path)


def c_of(system, **values):
    c = np.zeros(system.n_muscles)
    for k, v in values.items():
        c[system.index(k)] = v
    return c


def test_the_table(ref):
    ids = [m.id for m in table.PSEUDO_MUSCLES]
    assert len(ids) == 42 and len(set(ids)) == 42
    assert all(re.fullmatch(r"[a-z]+(_[a-z0-9]+)*", i) for i in ids)
    assert "flexor_digitorum_profundus_index" in ids and "dorsal_interosseus_1" in ids
    for m in table.PSEUDO_MUSCLES:
        assert m.rest_length_mm > 0 and m.relative_tension > 0 and m.actions
        for a in m.actions:
            ref.skeleton.dof(a.bone, a.label)     # every action names a real DOF
            assert a.lever_mm > 0 and a.sign in (-1, 1)
    assert set(geometric.REFERENCE_MUSCLES) <= set(ids)


def test_force_length_curves(system):
    l0 = system.l0
    F, _ = pseudo.muscle_forces(system, np.ones(system.n_muscles), l0)
    assert np.allclose(F, 0.96 * system.fmax)
    F, _ = pseudo.muscle_forces(system, np.ones(system.n_muscles), 0.6 * l0)
    assert np.allclose(F, 0.0)
    F, _ = pseudo.muscle_forces(system, np.zeros(system.n_muscles), 1.2 * l0)
    assert np.allclose(F, 2.77 * 0.04 * system.fmax)


def test_a_flexor_alone_flexes_and_stops_at_the_limit(ref, system):
    skel = ref.skeleton
    st, path = run(system, c_of(system, flexor_digitorum_superficialis_index=1.0), 3.0)
    pip, mcp = skel.dof("middle2", "flexion"), skel.dof("proximal2", "flexion")
    assert np.degrees(st.angles[pip]) > 60 and np.degrees(st.angles[mcp]) > 30
    assert np.all(path >= skel.dof_min - 1e-12) and np.all(path <= skel.dof_max + 1e-12)
    # the thumb's long flexor bends the IP joint; held to its range at full contraction
    st, path = run(system, c_of(system, flexor_pollicis_longus=1.0), 3.0)
    assert np.degrees(st.angles[skel.dof("distal1", "flexion")]) > 20
    assert np.all(path <= skel.dof_max + 1e-12)
    hit = np.isclose(path, skel.dof_max) | np.isclose(path, skel.dof_min)
    assert hit.any()                          # some joint reached a limit ...
    after = np.argmax(hit, axis=0)
    for k in np.flatnonzero(hit.any(axis=0)):  # ... and stayed inside the range from then on
        assert np.all(path[after[k]:, k] <= skel.dof_max[k] + 1e-12)


def test_an_extensor_extends(ref, system):
    st, _ = run(system, c_of(system, extensor_digitorum_index=1.0), 2.0)
    assert np.degrees(st.angles[ref.skeleton.dof("proximal2", "flexion")]) < -20
    st, _ = run(system, c_of(system, extensor_carpi_radialis_brevis=1.0), 2.0)
    assert np.degrees(st.angles[ref.skeleton.dof("metacarpal3", "flexion")]) < -20


def test_rest_stays_at_rest_for_ten_seconds(system):
    st, path = run(system, np.zeros(system.n_muscles), 10.0, dt=1 / 24)
    assert np.all(path == 0.0) and np.all(st.omega == 0.0)


def test_antagonists_balance_and_nothing_drifts(ref, system):
    rng = np.random.default_rng(4)
    c = np.where(rng.random(system.n_muscles) < 0.4, rng.random(system.n_muscles), 0.0)
    st, path = run(system, c, 10.0, dt=1 / 120)
    assert np.isfinite(path).all()
    assert np.degrees(np.abs(path[-1] - path[-120]).max()) < 0.5           # settled: under 0.5 deg in the last s
    # a wrist flexor and a wrist extensor together hold the wrist between where either alone takes it
    k = ref.skeleton.dof("metacarpal3", "flexion")
    flex, _ = run(system, c_of(system, flexor_carpi_radialis=0.5), 3.0)
    ext, _ = run(system, c_of(system, extensor_carpi_radialis_brevis=0.5), 3.0)
    both, _ = run(system, c_of(system, flexor_carpi_radialis=0.5, extensor_carpi_radialis_brevis=0.5), 3.0)
    assert ext.angles[k] < both.angles[k] < flex.angles[k]


def test_keys_interpolate_smoothly_inside_0_1(system):
    doc = keys.keys_document(24, {"lumbrical_1": [(1, 0.0), (10, 1.0), (12, 0.0), (30, 0.9)]})
    k = keys.parse_keys(doc, system.ids)
    f = np.linspace(-5, 40, 901)
    c = k.evaluate(["lumbrical_1", "lumbrical_2"], f)[:, 0]
    assert c.min() >= 0.0 and c.max() <= 1.0
    assert np.allclose(k.evaluate(["lumbrical_1"], [1, 10, 12, 30])[:, 0], [0, 1, 0, 0.9])
    assert np.allclose(c[f < 1], 0.0) and np.allclose(c[f > 30], 0.9)
    assert np.abs(np.diff(c, 2)).max() < 0.05                             # no jumps in value or slope
    for bad in ({"keys": [{"frame": 1, "muscles": {"flexor_digitorum": 0.5}}]},
                {"keys": [{"frame": 1, "muscles": {"lumbrical_1": 1.5}}]}, {"fps": 24}):
        with pytest.raises(AnatomicHandError):
            keys.parse_keys(bad, system.ids)


@pytest.fixture(scope="module")
def mech(ref):
    return animate.mechanical_skin(ref)


def test_geometric_muscles_bulge_the_skin_above_them(ref, mech):
    grids = geometric.reference_grids(ref.skeleton, mech.vertices, mech.faces)
    assert [g.id for g in grids] == list(geometric.REFERENCE_MUSCLES)
    fitted = geometric.fit_muscles(grids, ref.skeleton, mech.vertices, mech.faces, mech.weights, ref.bones)
    k = fitted.ids.index("adductor_pollicis")
    c = np.zeros(len(fitted.ids))
    c[k] = 1.0
    push = fitted.push(c)
    grid = np.asarray(grids[k].grid)
    assert push[grid[2:-2].ravel()].mean() > 1.0                         # mm, mid-belly
    assert np.all(push >= 0) and np.count_nonzero(push) < 0.1 * len(push)  # local
    assert np.allclose(fitted.push(np.zeros(len(fitted.ids))), 0.0)
    # every fitted muscle lies between skin and bone: its depth is positive and leaves room to the bone
    assert all(min(d) > 0 for d in fitted.depth_mm)


def fist_keys(system, frames=24):
    sol = solve.solve(system, controls.pose_angles(system.skeleton, "fist"))
    pairs = {m: [(1, 0.0), (frames, float(c))] for m, c in zip(system.ids, sol.contraction) if c > 1e-3}
    pairs["adductor_pollicis"] = [(1, 0.0), (frames, 1.0)]
    return keys.parse_keys(keys.keys_document(24, pairs), system.ids)


@pytest.mark.parametrize("attach_hz,edge_hz", [(a, e) for a in skin.ATTACH_RANGE_HZ
                                               for e in (skin.EDGE_RANGE_HZ[0], skin.EDGE_RANGE_HZ[1] * a)]
                         + [(skin.ATTACH_HZ, skin.EDGE_HZ)])
def test_the_skin_is_stable_over_the_stiffness_range(ref, system, attach_hz, edge_hz):
    sim = animate.Simulator(ref, fist_keys(system, 12), attach_hz=attach_hz, edge_hz=edge_hz)
    frames = list(sim)
    last = frames[-1]
    assert np.isfinite(last.low).all() and np.isfinite(last.high).all()
    assert sim.max_inverted == 0 and sim.max_violation == 0.0
    # the skin never tears: no edge stretches more than linear blend skinning alone stretches it
    assert sim.max_strain <= sim.max_anchor_strain + 0.02


def test_animate_command(ref, tmp_path, system):
    k = fist_keys(system, 12)
    doc = keys.keys_document(24, {m: list(zip(f.tolist(), v.tolist())) for m, (f, v) in k.muscles.items()})
    (tmp_path / "keys.json").write_text(json.dumps(doc))
    r = subprocess.run([sys.executable, "-m", "anatomic_hand.cli", "animate", str(tmp_path / "keys.json"), "--out",
                        str(tmp_path / "anim")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    rep = json.loads((tmp_path / "anim" / "report.json").read_text())
    assert rep["max_range_violation_deg"] == 0 and rep["frames"] == 12
    assert rep["max_spring_strain"] <= rep["max_strain_of_skinning_alone"] + 0.02
    frames, start, _ = io.read_pc2(tmp_path / "anim" / "skin.pc2")
    assert frames.shape == (12, len(ref.skin_vertices), 3) and start == 1.0
    from anatomic_hand.backend import rig

    # frame 1 is the rest pose: the skin is exactly the reference skin (Blender frame, metres)
    assert np.abs(rig.from_blender(frames[0].astype(float)) - ref.skin_vertices).max() < 1e-3
    bones = json.loads((tmp_path / "anim" / "bones.json").read_text())
    pip = naming.full_name("middle3", "right")
    assert len(bones["bones"][pip]) == 12 and bones["rotation_mode"] == "YXZ"
    assert max(map(abs, bones["bones"][pip][-1])) > 0.5                    # the middle finger's PIP flexed
    # bad input: an unknown muscle id, nothing written
    (tmp_path / "bad.json").write_text(json.dumps({"fps": 24, "keys": [{"frame": 1, "muscles": {"biceps": 1}}]}))
    r = subprocess.run([sys.executable, "-m", "anatomic_hand.cli", "animate", str(tmp_path / "bad.json"), "--out",
                        str(tmp_path / "bad")], capture_output=True, text=True)
    assert r.returncode == 2 and "biceps" in r.stderr and not (tmp_path / "bad").exists()


def test_solved_contractions_reach_a_reachable_pose(system):
    rng = np.random.default_rng(0)
    c_true = np.where(rng.random(system.n_muscles) < 0.3, 0.6 * rng.random(system.n_muscles), 0.0)
    target = solve.equilibrium(system, c_true)
    sol = solve.solve(system, target)
    assert sol.mean_error_deg < 1.0
    assert (sol.contraction ** 2).sum() <= (c_true ** 2).sum() + 1e-9       # no more effort than the truth
    # and a dynamic simulation of the solution settles there too
    st, _ = run(system, sol.contraction, 6.0, dt=1 / 120)
    assert np.degrees(np.abs(st.angles - sol.settled)[system.driven]).mean() < 2.0


def test_presets_solve_to_contractions(ref, system, tmp_path):
    skel = ref.skeleton
    sol = solve.solve(system, controls.pose_angles(skel, "fist"))
    for d in (2, 3, 4, 5):
        assert np.degrees(sol.settled[skel.dof(naming.proximal(d), "flexion")]) > 45
        assert np.degrees(sol.settled[skel.dof(naming.middle(d), "flexion")]) > 45
    r = subprocess.run([sys.executable, "-m", "anatomic_hand.cli", "solve-contractions", "--preset", "spread", "--out",
                        str(tmp_path / "c.json")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "c.json").read_text())
    assert doc["muscles"] and all(0 <= v <= 1 for v in doc["muscles"].values())
