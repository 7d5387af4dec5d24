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


def test_a_compressed_edge_pushes_back_with_its_share():
    """A skin shrunk by a tenth is pushed back with ``COMPRESSION`` of the force an edge as stiff in compression
    as in tension would give; stretched, with the whole force. A share outside 0-1 is refused."""
    v, f = np.array([[0.0, 0, 0], [10.0, 0, 0], [0, 10.0, 0]]), np.array([[0, 1, 2]])
    soft, even = skin.build(v, f), skin.build(v, f, compression=1.0)
    x0, still = v * 0.001, np.zeros((3, 3))
    centre = x0.mean(axis=0)
    for scale, share in ((0.9, skin.COMPRESSION), (1.1, 1.0)):
        x = centre + scale * (x0 - centre)
        got, full = (skin.forces(s, x, still, x) for s in (soft, even))
        assert np.abs(full).max() > 0 and np.allclose(got, share * full, rtol=1e-12, atol=0)
    with pytest.raises(AnatomicHandError):
        skin.build(v, f, compression=1.5)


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


def test_fibres_stay_in_the_working_part_of_their_curve_with_shares_like_the_measured_ones(ref, system):
    # over the whole box of every joint's range at once, each fibre keeps at least WORKING_FORCE of its
    # peak active force (paper 2's own shares of 1 leave the deep flexor silent in a fist)
    lo, hi = pseudo.working_ratios()
    short, long_ = pseudo.excursions(ref.skeleton, system.excursion)
    assert np.all(1 - short / system.l0 >= lo - 1e-9) and np.all(1 + long_ / system.l0 <= hi + 1e-9)
    paper = pseudo.build_system(ref.skeleton, ref.masses_kg, shares=False)
    k = paper.index("flexor_digitorum_profundus_index")
    assert 1 - pseudo.excursions(ref.skeleton, paper.excursion)[0][k] / paper.l0[k] < table.FIBRE_MIN
    # the rule's shares beside those measured (sarcomere range / optimal length, against lever x range / l0)
    for muscle, (a, b, range_deg, lever_mm, _) in table.MEASURED_SARCOMERES.items():
        i = system.index(muscle)
        fibre = abs(b - a) / table.OPTIMAL_SARCOMERE_UM * 1.1                       # in l0 (optimum 1.1 l0)
        measured = fibre / (lever_mm * np.radians(range_deg) / (system.l0[i] * 1000))
        assert abs(system.share[i] - measured) < 0.1, (muscle, system.share[i], measured)


def test_every_preset_is_held_and_the_fist_closes(ref, system):
    skel = ref.skeleton
    for name in controls.POSES:
        target = controls.pose_angles(skel, name)
        sol = solve.solve(system, target)
        assert sol.mean_error_deg <= 3.0 and sol.settled_error_deg <= 8.0, (name, sol.out_of_reach)
        lo, hi = pseudo.joint_limits(system, sol.settled)
        assert np.all(sol.settled >= lo - 1e-9) and np.all(sol.settled <= hi + 1e-9)
        if name == "fist":   # DIPs bent (paper 2's shares keep them straight) and the wrist neutral
            for d in naming.FINGERS:
                assert np.degrees(sol.settled[skel.dof(naming.distal(d), "flexion")]) > 45
            for label in ("flexion", "ulnar_deviation"):
                assert abs(np.degrees(sol.settled[skel.dof(naming.metacarpal(3), label)])) < 3.0


def test_random_poses_of_the_rig_controls_are_held(ref, system):
    report = solve.reach_report(system, solve.random_targets(ref, system, 6, seed=3, kind="controls"))
    assert report["mean_of_means_deg"] <= 3.0
    assert report["within_3_and_8"] == report["count"]
    for pose in report["poses"]:                        # what stays out of reach says why
        assert all(o["why"] and o["error_deg"] > solve.REACH_TOLERANCE_DEG for o in pose["out_of_reach"])


def test_a_spread_finger_that_bends_is_held(ref, system):
    """The insertions corrected after anatomy (table.py "Insertions"): the first dorsal interosseous does not
    reach the PIP, the extensor digiti minimi abducts the little finger, the middle finger's long muscles pull
    it neither way; with them a spread hand with slightly bent fingers and a flexed wrist is held."""
    skel = ref.skeleton
    levers = {(m.id, a.bone, a.label) for m in table.PSEUDO_MUSCLES for a in m.actions}
    assert ("dorsal_interosseus_1", naming.middle(2), "flexion") not in levers
    assert ("extensor_digiti_minimi", naming.proximal(5), "ulnar_deviation") in levers
    assert not any(b == naming.proximal(3) and lab == "ulnar_deviation" and i.startswith(("flexor", "extensor"))
                   for i, b, lab in levers)
    target = controls.finger_angles(skel, {2: 0.15, 3: 0.25, 4: 0.4, 5: 0.35}, spread=0.9)
    target[skel.dof(naming.metacarpal(3), "flexion")] = np.radians(35)
    target = pseudo.follow(system, np.clip(target, *pseudo.joint_limits(system, target)))
    sol = solve.solve(system, target)
    assert sol.mean_error_deg <= 3.0 and sol.settled_error_deg <= 8.0, sol.out_of_reach


def test_what_no_muscle_can_hold_is_reported_with_the_reason(ref, system):
    skel = ref.skeleton
    target = controls.pose_angles(skel, "rest")
    target[skel.dof(naming.distal(2), "flexion")] = np.radians(60)     # a DIP bent with its PIP straight
    sol = solve.solve(system, target)
    far = {n: why for n, _, why in sol.out_of_reach}
    assert "follows" in far[naming.full_name(naming.distal(2), "right") + ":flexion"]
    # a bent finger cannot swing sideways: its MCP's sideways range narrows with flexion
    k_side, k_flex = skel.dof(naming.proximal(3), "ulnar_deviation"), skel.dof(naming.proximal(3), "flexion")
    bent = np.zeros(skel.n_dofs)
    bent[k_flex] = skel.dof_max[k_flex]
    lo, hi = pseudo.joint_limits(system, bent)
    assert np.isclose(hi[k_side], 0.1 * skel.dof_max[k_side]) and np.isclose(lo[k_side], 0.1 * skel.dof_min[k_side])
    # the muscle model's ranges are the kinematic poses' (controls), to the bit
    for angles in np.random.default_rng(4).uniform(skel.dof_min, skel.dof_max, (5, skel.n_dofs)):
        for ours, theirs in zip(pseudo.joint_limits(system, angles), controls.mcp_lateral_limits(skel, angles)):
            assert np.array_equal(ours, theirs)


def test_the_frame_measures_are_the_geometry_functions_to_the_bit(mech):
    """The simulator's face normals, vertex normals and strains (index arrays and buffers kept) equal those of
    geometry and skin.max_strain, which take any mesh."""
    from anatomic_hand.backend import geometry

    springs = skin.build(mech.vertices, mech.faces)
    measures = animate._SurfaceMeasures(mech.faces, springs)
    x = mech.vertices * 0.001 + np.random.default_rng(5).normal(0, 1e-4, mech.vertices.shape)
    rows = np.ascontiguousarray(x.T)
    assert np.array_equal(measures.face_normals(rows, np.empty((3, len(mech.faces)))),
                          geometry.face_normal_rows(x, mech.faces))
    assert np.array_equal(measures.vertex_normals(rows).T, geometry.vertex_normals(x, mech.faces))
    assert measures.max_strain(rows) == skin.max_strain(springs, x)
    crumpled = x + np.random.default_rng(6).normal(0, 3e-3, x.shape)          # some triangles turned over
    turned = int((np.einsum("ij,ij->j", geometry.face_normal_rows(crumpled, mech.faces),
                            geometry.face_normal_rows(x, mech.faces)) < 0).sum())
    assert turned > 0 and measures.inverted(rows, np.ascontiguousarray(crumpled.T)) == turned


def test_the_muscle_driven_fist_closes_on_every_hand(ref):
    """Solved fist contractions, settled: every fingertip within 5 mm of the palm's skin and no digit more than
    1 mm inside another, on the reference, the +-3 SD shapes of modes 1-2 and a personal hand from a photo
    (their masses and lengths differ); Pinch held as closely."""
    import dataclasses

    from anatomic_hand.backend import builtin, cli, contact, kinematics, skinning, warp

    m = builtin.model("right")
    hands = [(ref.skeleton, ref.skin_vertices, ref.weights)]
    for k in (0, 1):
        for sd in (-3.0, 3.0):
            z = np.zeros(m.n_modes)
            z[k] = sd
            heads, tails, _ = m.skeleton(z)
            hands.append((dataclasses.replace(ref.skeleton, heads=heads, tails=tails), m.instance(z), ref.weights))
    personal = warp.from_photo(warp.parse_points(cli.demo_photo_points(ref))).reference
    hands.append((personal.skeleton, personal.skin_vertices, personal.weights))
    for skel, rest, weights in hands:
        system = pseudo.build_system(skel, ref.masses_kg)
        settled = {}
        for name in ("fist", "pinch"):
            sol = solve.solve(system, controls.pose_angles(skel, name))
            assert sol.mean_error_deg <= 3.0 and sol.settled_error_deg <= 8.0, (name, sol.out_of_reach)
            settled[name] = sol.settled
        state = kinematics.forward(skel, kinematics.Pose.rest(skel).with_(angles=settled["fist"]))
        c = contact.measure(contact.parts(skel, rest, ref.skin_faces, weights),
                            skinning.pose_vertices(state, skinning.bind(skel, rest, weights), rest))
        assert max(c.tip_palm.values()) <= 5.0 and c.deepest <= 1.0, (c.tip_palm, c.deepest)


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
    r = subprocess.run([sys.executable, "-m", "anatomic_hand.cli", "solve-contractions", "--random", "2", "--out",
                        str(tmp_path / "reach.json")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "reach.json").read_text())
    assert doc["random"]["count"] == 2 and set(doc["presets"]) == set(controls.POSES)
    r = subprocess.run([sys.executable, "-m", "anatomic_hand.cli", "solve-contractions", "--preset", "fist",
                        "--random", "2", "--out", str(tmp_path / "both.json")], capture_output=True, text=True)
    assert r.returncode == 2 and "not --preset and --random" in r.stderr and not (tmp_path / "both.json").exists()


@pytest.mark.parametrize("damping", [skin.MIN_DAMPING, 0.7, 1.0, 1.6])
def test_attachment_flow_is_the_exact_motion(mech, damping):
    """Every node's motion on its damped attachment spring over a substep is exp(h A) of the 2x2 system, for
    under-, critically and over-damped springs."""
    from scipy.linalg import expm

    springs = skin.build(mech.vertices, mech.faces, damping=damping)
    h = 1 / 24 / 7
    flow = skin.attachment_flow(springs, h)
    for i in (0, 100, len(springs.mass) - 1):
        k, c, m = springs.k_attach[i], springs.c[i], springs.mass[i]
        E = expm(h * np.array([[0.0, 1.0], [-k / m, -c / m]]))
        assert np.allclose([f[i] for f in flow], E.ravel(), rtol=1e-9, atol=1e-12)


def test_the_skin_integrator_converges_to_the_plain_one(mech):
    """The skin's integrator (exact attachment motion, edge forces held over a substep) and the plain explicit
    one (``forces``, with a hundred times the substeps) agree on a skin pulled through three frames."""
    springs = skin.build(mech.vertices, mech.faces)
    dt = 1 / 24
    rest = mech.vertices * 0.001
    rng = np.random.default_rng(3)
    anchors = [rest]
    for _ in range(3):                        # anchors jerked by up to 3 mm a frame, bones twisting the skin
        anchors.append(anchors[-1] + rng.normal(0, 0.001, 3) + 0.002 * np.sin(rest * 40 + rng.normal(size=3)))
    fast = plain = skin.SkinState(rest.copy(), np.zeros_like(rest))
    n_plain = 100 * springs.substeps(dt)
    for a0, a1 in zip(anchors[:-1], anchors[1:]):
        fast = skin.advance(springs, fast, a0, a1, dt)
        x, v = plain.x.copy(), plain.v.copy()
        h = dt / n_plain
        for s in range(n_plain):
            a = (s + 0.5) / n_plain
            v += h * skin.forces(springs, x, v, (1 - a) * a0 + a * a1) / springs.mass[:, None]
            x += h * v
        plain = skin.SkinState(x, v)
    moved = np.abs(anchors[-1] - rest).max()
    assert np.abs(fast.x - plain.x).max() < 0.02 * moved


@pytest.mark.parametrize("attach_hz,edge_hz", [(a, e) for a in skin.ATTACH_RANGE_HZ
                                               for e in (skin.EDGE_RANGE_HZ[0], skin.EDGE_RANGE_HZ[1] * a)])
@pytest.mark.parametrize("damping", [skin.MIN_DAMPING, skin.DAMPING])
def test_the_skin_substep_contracts_every_mode(attach_hz, edge_hz, damping):
    """Linearised about the rest (every edge at its full stiffness in every direction, which bounds every
    pose), one substep of the skin's integrator at the step it takes shrinks every mode, over the tested
    stiffness range and down to the smallest damping allowed; below that damping the skin is refused."""
    import scipy.sparse as sparse

    from shapes import torus

    v, f = torus([0, 0, 0], [0, 0, 1], 40.0, 12.0, 20, 10)
    springs = skin.build(v, f, attach_hz, edge_hz, damping=damping)
    plan = skin.frame_plan(springs, 1 / 24)
    n, e = len(v), springs.edges
    K = sparse.csr_matrix((np.r_[springs.k_edge, springs.k_edge], (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                          shape=(n, n)).toarray()
    K = np.diag(K.sum(axis=1)) - K                             # the edges' stiffness matrix (per coordinate)
    G = K / springs.k_attach[:, None]                          # f / k = -G u: the shift of the equilibrium
    a11, a12, a21, a22 = (c[:, None] for c in plan.flow)
    eye = np.eye(n)
    step = np.block([[a11 * eye - (1 - a11) * G, a12 * eye], [a21 * (eye + G), a22 * eye]])
    assert np.abs(np.linalg.eigvals(step)).max() < 0.9
    with pytest.raises(AnatomicHandError):
        skin.build(v, f, attach_hz, edge_hz, damping=0.5 * skin.MIN_DAMPING)


def test_simulator_keys_and_inertias(ref, system):
    """The animation's contractions, evaluated once for every substep, are the keys' values there; the
    composite inertias equal the tensor form of the parallel-axis theorem."""
    k = fist_keys(system, 12)
    sim = animate.Simulator(ref, k, frames=5, mech=animate.MechanicalSkin(*_small_mech(ref)))
    for j in range(1, 5):
        f = sim.frame_numbers[j]
        sub = f - 1 + np.arange(1, sim.n_pseudo + 1) / sim.n_pseudo
        assert np.array_equal(sim.substep_contractions[j - 1], k.evaluate(system.ids, sub))
    from anatomic_hand.backend import kinematics

    skel = ref.skeleton
    rng = np.random.default_rng(0)
    pose = kinematics.Pose.rest(skel).with_(angles=rng.uniform(skel.dof_min, skel.dof_max))
    st = kinematics.forward(skel, pose)
    m, r = system.mass, system.radius
    heads, tails = st.heads * 0.001, kinematics.tails(skel, st) * 0.001
    centre, length = 0.5 * (heads + tails), np.linalg.norm(tails - heads, axis=1)
    axes = kinematics.dof_world_axes(skel, pose, st)
    J = np.zeros(skel.n_dofs)
    for d in range(skel.n_dofs):
        tensor = np.zeros((3, 3))
        for b in np.flatnonzero(system.subtree[d]):
            y = st.frames[b][:, 1]
            own = m[b] * (3 * r[b] ** 2 + length[b] ** 2) / 12 * np.eye(3) + (
                0.5 * m[b] * r[b] ** 2 - m[b] * (3 * r[b] ** 2 + length[b] ** 2) / 12) * np.outer(y, y)
            q = centre[b] - heads[skel.dof_bone[d]]
            tensor += own + m[b] * (q @ q * np.eye(3) - np.outer(q, q))
        J[d] = max(axes[d] @ tensor @ axes[d], 1e-9)
    assert np.allclose(pseudo.inertias(system, pose, st), J, rtol=1e-10, atol=0)


def _small_mech(ref):
    return ref.low_vertices, ref.low_faces, animate.transfer_weights(ref, ref.low_vertices)


def test_the_embedding_matrix_carries_the_high_res_skin(ref, rng):
    """The animation's sparse embedding puts the high-res skin where Reference.high_from_low does."""
    from anatomic_hand.backend import geometry

    e = geometry.Embedding.of(len(ref.low_vertices), ref.low_faces, ref.embedding_faces, ref.embedding_coords)
    low = ref.low_vertices + rng.normal(0, 2.0, ref.low_vertices.shape)
    assert np.abs(e.positions(low) - ref.high_from_low(low)).max() < 1e-9


def test_a_muscle_bake_of_the_presets_leaves_no_digit_inside_another(ref, system):
    """Issue 18: the Fist's, Point's and Pinch's solved contractions, keyed from rest, baked: no digit's skin
    lies more than 1 mm inside another digit or the palm (backend/contact.py, the presets' measure) on any
    frame of the Fist and on every third frame of the others, because the digits meet (muscles/collide.py);
    without the contacts the thumb passes 4.9 mm through the index on its way into the Fist. Two seconds on,
    the Fist is closed; four seconds on, the Pinch's pads meet (the thumb settles slowest: at its IP the
    paper's friction over the joint's stiffness is a time constant of 1.3 s, and two seconds on the pads are
    still 2.7 mm apart, 0.6 at four)."""
    from anatomic_hand.backend import contact

    skel = ref.skeleton
    parts = contact.parts(skel, ref.skin_vertices, ref.skin_faces, ref.weights)
    for name, last in (("fist", 52), ("point", 52), ("pinch", 100)):
        sol = solve.solve(system, controls.pose_angles(skel, name))
        k = keys.parse_keys(keys.held_from_rest(system.ids, sol.contraction, 13, last), system.ids)
        anim = animate.simulate(ref, k)
        most = len(anim.frames) if name == "fist" else len(anim.frames) // 3
        inside = animate.interpenetration(ref, anim.frames, anim.skin, most=most)
        assert inside["frames_measured"] >= most and inside["deepest_mm"] <= 1.0, (name, inside)
        end = contact.measure(parts, anim.skin[-1])
        if name == "fist":
            # closed: every fingertip at the palm, the thumb over the index (still settling onto the middle finger)
            assert max(end.tip_palm.values()) <= 5.0 and end.thumb_to[naming.middle(2)] <= 5.0, (end.tip_palm,
                                                                                                end.thumb_to)
            bare = animate.simulate(ref, k, frames=20, collisions=False)
            assert animate.interpenetration(ref, bare.frames, bare.skin, most=20)["deepest_mm"] > 3.0
        if name == "pinch":
            assert end.pad_gap <= 3.0, end.pad_gap


def test_the_digits_contacts_follow_the_pose_within_a_frame(ref):
    """The contacts' linear model (muscles/collide.py) has the overlaps' derivatives of finite differences, and
    a finger flexed hard into the adducted thumb holds still and stays out of it: with the contacts taken once
    a frame for the pairs already touching, the index PIP went 73 <-> 100 degrees from frame to frame under the
    full deep flexor and adductor pollicis. The skin's crease at the index MCP stays the right way out (with the
    edges as stiff in compression as in tension, one triangle there turned 100 degrees over)."""
    from anatomic_hand.backend.muscles import collide, table

    skel = ref.skeleton
    caps, moves = collide.capsules(ref), collide.moving_dofs(skel)
    angles = controls.pose_angles(skel, "fist")
    model = collide.contacts(skel, caps, angles, moves)
    assert model.deepest > 0.0
    step = np.random.default_rng(0).normal(0.0, 1e-4, skel.n_dofs)
    numeric = collide.contacts(skel, caps, angles + step, moves).overlap0 - model.overlap0
    assert np.abs(model.G @ step - numeric).max() < 2e-3 * np.abs(numeric).max()
    torque, stiffness = model.at(angles)
    assert (stiffness <= 0.0).all() and np.abs(torque).max() > 0.0
    rest = collide.contacts(skel, caps, np.zeros(skel.n_dofs), moves)
    assert rest.deepest == 0.0 and rest.at(rest.phi0) is None          # the rest pose is free
    doc = {"fps": 24, "keys": [{"frame": 1, "muscles": {"flexor_digitorum_profundus_index": 0.0,
                                                        "adductor_pollicis": 0.0}},
                               {"frame": 8, "muscles": {"flexor_digitorum_profundus_index": 1.0,
                                                        "adductor_pollicis": 1.0}}]}
    k = keys.parse_keys(doc, tuple(m.id for m in table.PSEUDO_MUSCLES))
    pip = skel.dof(naming.middle(2), "flexion")
    sim = animate.Simulator(ref, k, frames=24)
    held = np.degrees([fr.angles[pip] for fr in sim])[-10:]
    assert held.min() > 60.0 and np.abs(np.diff(held)).max() < 0.5, np.round(held, 1)
    assert sim.report(1.0)["max_inverted_triangles"] == 0
    # the pairs that can meet within a frame are followed (collide.NEAR_MM): with a 10 mm margin the thumb went
    # 10.6 mm into the curled index's capsule on the way, the index closing over 20 mm a frame (2.2 mm now)
    assert sim.max_capsule_overlap < 3.0
