"""Issue 18: the named poses and the ends of the finger controls without interpenetration, on the built-in hand
(both sides, and the built-in shape model's +-3 SD shapes of its first two modes), measured by backend/contact.py.

Criteria (the issue's): no skin vertex of one digit deeper than 1 mm inside another digit or the palm, in Fist,
Point, Pinch, Spread, curl 1 and spread -1; in Fist every fingertip within 5 mm of the palm's skin and the thumb
lying over the middle phalanges of the index and the middle finger (its skin within 5 mm of theirs, the fist's own
tolerance for contact); in Pinch the thumb's and index's pads within 3 mm of each other.

Measured with this module's presets (mm; reference right = left, shapes of modes 1 and 2 at +-3 SD):

| preset | deepest | Fist: fingertips to palm (2-5) | Fist: thumb to middle phalanx 2 / 3 | Pinch: pads |
| --- | --- | --- | --- | --- |
| reference | 0.06 | 1.4 1.5 0.9 1.2 | 0.1 / 1.8 | 0.2 |
| mode 1 +3 | 0.00 | 3.6 3.8 2.5 1.8 | 0.4 / 1.7 | 1.2 |
| mode 1 -3 | 0.43 | -0.2 0.1 0.7 1.1 | 0.0 / 1.2 | 0.3 |
| mode 2 +3 | 0.78 | 0.7 1.0 1.2 1.2 | 0.0 / 3.4 | 1.6 |
| mode 2 -3 | 0.73 | 2.7 2.9 1.9 1.7 | 0.9 / 0.1 | 0.6 |

(the deepest over all six presets; a negative fingertip distance lies that deep inside the palm)
"""
from dataclasses import replace

import numpy as np
import pytest

from anatomic_hand.backend import builtin, contact, controls, geometry, kinematics, naming, preset_fit, skinning
from anatomic_hand.backend import control_drivers as CD
from anatomic_hand.backend.rigging import rest_skeleton

MAX_DEPTH_MM = 1.0
TIP_TO_PALM_MM = 5.0
THUMB_OVER_MM = 5.0
PAD_GAP_MM = 3.0
SHAPES = (None, (3.0, 0.0), (-3.0, 0.0), (0.0, 3.0), (0.0, -3.0))
PRESETS = {
    "fist": lambda skel: controls.pose_angles(skel, "fist"),
    "point": lambda skel: controls.pose_angles(skel, "point"),
    "pinch": lambda skel: controls.pose_angles(skel, "pinch"),
    "spread": lambda skel: controls.pose_angles(skel, "spread"),
    "curl 1": lambda skel: controls.finger_angles(skel, {d: 1.0 for d in naming.DIGITS}),
    "spread -1": lambda skel: controls.finger_angles(skel, {}, -1.0),
}
# the same poses as the rig's control values (``control_drivers.control_angles``, where a tuning enters)
CONTROLS = {**{name: CD.PRESET_CONTROLS[name] for name in ("fist", "point", "pinch", "spread")},
            "curl 1": CD.PRESET_CONTROLS["fist"], "spread -1": {CD.SPREAD_PROP: -1.0}}


def posed(skel, rest, weights, angles):
    state = kinematics.forward(skel, kinematics.Pose(angles=np.asarray(angles, float),
                                                     scales=np.ones((skel.n_bones, 2))))
    return skinning.pose_vertices(state, skinning.bind(skel, rest, weights), rest)


@pytest.fixture(scope="module")
def hands(ref, ref_left):
    """(side, shape) -> (skeleton, rest skin, weights, contact parts, presets' tuning): the reference hands
    and the built-in model's shapes (in the model's frame, the reference's bone frames with the shape's joints),
    each with the tuning its presets get in Blender (the model's presets at its coefficients)."""
    out = {}
    for side, r in (("right", ref), ("left", ref_left)):
        model = builtin.model(side)
        presets = preset_fit.ModelPresets.from_record(model.presets)
        for z in SHAPES:
            if z is None:
                skel, rest, tuning = r.skeleton, r.skin_vertices, CD.Tuning()
            else:
                heads, tails, _ = model.skeleton(z)
                skel, rest, tuning = replace(r.skeleton, heads=heads, tails=tails), model.instance(z), presets.at(z)
            out[side, z] = skel, rest, r.weights, contact.parts(skel, rest, r.skin_faces, r.weights), tuning
    return out


def test_two_overlapping_spheres_are_as_deep_in_each_other_as_they_overlap():
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=4, radius=10.0)
    n = len(s.vertices)
    v = np.concatenate([s.vertices, s.vertices + [16.0, 0.0, 0.0]])
    f = np.concatenate([s.faces, s.faces + n])
    labels = np.repeat([0, 2], n)
    depth, into, pair = contact.depths(contact.surfaces(labels, f, v), v)
    # the point of one sphere nearest the other's centre lies 2 R - D = 4 mm inside it (less the facets' sag)
    assert 3.9 < pair[0, 2] <= 4.0 and 3.9 < pair[2, 0] <= 4.0
    assert set(into[depth > 0]) == {0, 2} and (pair[[1, 3, 4, 5]] == 0).all()
    apart = np.concatenate([s.vertices, s.vertices + [20.5, 0.0, 0.0]])
    assert contact.depths(contact.surfaces(labels, f, apart), apart)[0].max() == 0.0


def test_the_fast_winding_number_is_the_exact_one(ref):
    rng = np.random.default_rng(3)
    part = contact.close_part(ref.skin_faces[(contact.labels_of(ref.skeleton, ref.dominant_bones())[ref.skin_faces]
                                              == 0).all(axis=1)], ref.skin_vertices)
    V = np.concatenate([ref.skin_vertices, [ref.skin_vertices[loop].mean(axis=0) for loop in part.loops]])
    points = ref.skin_vertices[rng.choice(len(ref.skin_vertices), 200)] + rng.normal(0.0, 3.0, (200, 3))
    fast = contact.winding_numbers(V, part.faces, points, part.groups)
    tri = V[part.faces][None] - points[:, None, None]
    exact = contact._solid_angles(tri[..., 0, :], tri[..., 1, :], tri[..., 2, :]).sum(axis=1) / (4 * np.pi)
    assert np.abs(fast - exact).max() < 0.05 and ((fast > 0.5) == (exact > 0.5)).all()


def test_the_measure_finds_fingers_pushed_into_each_other_and_nothing_at_rest(ref):
    skel = ref.skeleton
    unbanded = contact.parts(skel, ref.skin_vertices, ref.skin_faces, ref.weights, band_mm=0.0)
    # at rest nothing lies inside anything, not even at the digit bases and the webs with no band at all
    assert contact.measure(unbanded, ref.skin_vertices).deepest == 0.0
    # index and middle turned into each other: the index deep inside the middle finger, confirmed by the exact
    # winding number and the distance to the middle finger's closed surface
    a = np.zeros(skel.n_dofs)
    a[skel.dof(naming.proximal(2), "ulnar_deviation")] = np.radians(20)
    a[skel.dof(naming.proximal(3), "ulnar_deviation")] = np.radians(-20)
    v = posed(skel, ref.skin_vertices, ref.weights, a)
    c = contact.measure(unbanded, v)
    assert c.pair_depth[2, 3] > 3.0 and c.pair_depth[3, 2] > 3.0
    part = unbanded.surfaces.closed[3]
    V = np.concatenate([v, [v[loop].mean(axis=0) for loop in part.loops]])
    worst = np.flatnonzero((c.into == 3) & (unbanded.labels == 2))
    worst = worst[np.argsort(c.depth[worst])[-20:]]
    tri = V[part.faces][None] - v[worst][:, None, None]
    exact = contact._solid_angles(tri[..., 0, :], tri[..., 1, :], tri[..., 2, :]).sum(axis=1) / (4 * np.pi)
    assert (exact > 0.5).all()
    corners = V[part.faces]
    dist = [np.linalg.norm(geometry.closest_on_triangles(np.tile(p, (len(corners), 1)), *corners.transpose(1, 0, 2))[0]
                           - p, axis=1).min() for p in v[worst]]         # every face, no search structure
    assert np.allclose(dist, c.depth[worst], atol=1e-9)


@pytest.mark.parametrize("side", ["right", "left"])
@pytest.mark.parametrize("shape", SHAPES, ids=lambda z: "reference" if z is None else f"modes{z}")
def test_presets_leave_no_digit_inside_another(hands, side, shape):
    skel, rest, weights, pp, tuning = hands[side, shape]
    for name in PRESETS:
        c = contact.measure(pp, posed(skel, rest, weights, CD.control_angles(skel, CONTROLS[name], tuning)))
        assert c.deepest <= MAX_DEPTH_MM, (name, np.round(c.pair_depth, 2))
        if name == "fist":
            assert max(c.tip_palm.values()) <= TIP_TO_PALM_MM, c.tip_palm
            assert max(c.thumb_to.values()) <= THUMB_OVER_MM, c.thumb_to
        if name == "pinch":
            assert c.pad_gap <= PAD_GAP_MM, c.pad_gap


def test_presets_are_poses_the_muscle_model_can_hold(ref):
    from anatomic_hand.backend.anatomy import tables

    skel = ref.skeleton
    dof = skel.dof
    for name, make in PRESETS.items():
        a = make(skel)
        assert (a >= skel.dof_min - 1e-12).all() and (a <= skel.dof_max + 1e-12).all(), name
        for d in naming.FINGERS:
            pip, dip = a[dof(naming.middle(d), "flexion")], a[dof(naming.distal(d), "flexion")]
            assert np.isclose(dip, controls.DIP_PIP_RATIO * pip), (name, d)
            flex, side = a[dof(naming.proximal(d), "flexion")], a[dof(naming.proximal(d), "ulnar_deviation")]
            share = 1 - (1 - tables.MCP_LATERAL_SHARE_AT_FULL_FLEXION) * max(flex, 0.0) / np.radians(90)
            assert abs(side) <= share * np.radians(20) + 1e-12, (name, d)
            assert a[dof(naming.proximal(d), "axial_rotation")] == 0.0, (name, d)
        assert np.allclose(controls.with_conjunct_roll(skel, a), a), name
    thumb = PRESETS["fist"](skel)
    assert thumb[dof(naming.metacarpal(1), "ulnar_deviation")] < 0          # palmar abduction
    assert thumb[dof(naming.proximal(1), "flexion")] > 0 and thumb[dof(naming.distal(1), "flexion")] > 0


def test_a_rig_fitted_in_a_bent_pose_gets_the_same_anatomical_presets(ref):
    """A rig whose rest is an artist's bent mesh (rigging.rest_skeleton) gets the presets' digits in the same
    anatomical pose as the reference (the presets that set every digit; the CMC4/5, which they leave, unbent)."""
    skel = ref.skeleton
    fit = np.zeros(skel.n_dofs)
    rng = np.random.default_rng(7)
    limit = np.radians(6.0)
    for b in skel.base_names:        # the digits bent a little, inside their ranges, as an artist models them
        if naming.digit_of(b) is not None and b not in (naming.HAND_ROOT, naming.metacarpal(4), naming.metacarpal(5)):
            dofs = skel.dofs_of(skel.bone(b))
            fit[dofs] = rng.uniform(np.maximum(skel.dof_min[dofs], -limit), np.minimum(skel.dof_max[dofs], limit))
    rig = rest_skeleton(skel, kinematics.Pose(angles=fit, scales=np.ones((skel.n_bones, 2))))
    assert np.allclose(controls.fitted_angles(rig), fit) and not controls.fitted_angles(skel).any()
    digits = [skel.bone(b) for b in skel.base_names if naming.digit_of(b) is not None and b != naming.HAND_ROOT]
    for name in ("fist", "point", "pinch", "curl 1"):
        want = kinematics.forward(skel, kinematics.Pose(angles=PRESETS[name](skel))).frames
        got = kinematics.forward(rig, kinematics.Pose(angles=PRESETS[name](rig))).frames
        assert np.abs(got[digits] - want[digits]).max() < 1e-9, name


def test_a_preset_s_misses_are_said_in_words():
    """What a rig's report says of a preset short of its limits names the digit and the figure (the warning
    said only "a digit inside another or away from where it should rest")."""
    from anatomic_hand.backend import preset_fit

    fist = {"deepest_mm": 0.4, "tips_to_palm_mm": [1.0, 6.5, 0.5, 0.2], "thumb_over_mm": [0.3, 6.2], "pad_gap_mm": 30}
    said = preset_fit.misses("fist", fist)
    assert said == ("the middle finger's tip 6.5 mm from the palm (limit 5); the thumb 6.2 mm from the middle "
                    "finger's middle phalanx (limit 5)")
    both = preset_fit.misses("fist", {**fist, "tips_to_palm_mm": [1, 1, 1, 1], "thumb_over_mm": [5.5, 7.25]})
    assert both == "the thumb 5.5 and 7.2 mm from the index's and middle finger's middle phalanges (limit 5)"
    assert preset_fit.misses("pinch", {**fist, "pad_gap_mm": 4.1}) == ("the thumb's and index's pads 4.1 mm apart "
                                                                      "(limit 3)")
    assert preset_fit.misses("fist", {**fist, "tips_to_palm_mm": [1, 1, 1, 1], "thumb_over_mm": [1, 1]}) == ""
    # short by less than the rounding of its figures (a depth of 1.004 mm reads 1.0): the figure at its limit
    said = preset_fit.misses("point", {**fist, "deepest_mm": 1.0})
    assert said == "a digit goes 1.0 mm into another or the palm (limit 1)"


def test_the_controls_make_the_presets_as_designed(ref):
    """With no tuning the rig's control values pose exactly the presets of :mod:`.controls`."""
    for name, values in CONTROLS.items():
        assert np.allclose(CD.control_angles(ref.skeleton, values), PRESETS[name](ref.skeleton), atol=1e-12), name


def test_a_model_s_presets_follow_each_mode_s_coefficient():
    mean = CD.Tuning(reach=(1.0, 0.96, 1.0, 1.0, 1.0))
    plus = CD.Tuning(reach=(1.0, 0.9, 1.0, 1.0, 1.04), thumb_lift_deg=9.0, pinch_thumb=1.2)
    minus = CD.Tuning(thumb_across_deg=8.0, pinch_lift_deg=-4.0)
    presets = preset_fit.ModelPresets(mean, ((plus, minus), (CD.Tuning(pinch_index=1.1), mean)), 3.0)
    assert presets.at(None) == presets.at([0.0, 0.0]) == mean
    assert presets.at([3.0]) == plus and presets.at([-3.0]) == minus and presets.at([-7.0]) == minus
    half = presets.at([-1.5, 1.5])               # halfway to minus on mode 1, halfway to its plus on mode 2
    assert half.reach == (1.0, 1.0, 1.0, 1.0, 1.0)     # the index: 0.96 + 0.02 (mode 1) + 0.02 (mode 2)
    assert half.thumb_across_deg == 4.0 and half.pinch_lift_deg == -2.0
    assert half.pinch_index == 1.05
    assert presets.at([0.0, 0.0, 2.0]) == mean   # modes without a fitted tuning leave it
    # two modes that each curl the little finger to its end: the sum stays inside what the search may give
    longer = CD.Tuning(reach=(1.0, 1.0, 1.0, 1.0, 1.04))
    both = preset_fit.ModelPresets(CD.Tuning(), ((longer, CD.Tuning()), (longer, CD.Tuning())), 3.0)
    assert both.at([3.0, 3.0]).reach[4] == preset_fit.REACH_MAX and both.at([1.5, 1.5]).reach[4] == 1.04
    assert preset_fit.ModelPresets.from_record(presets.record()) == presets
    assert preset_fit.ModelPresets.from_record({}) == preset_fit.ModelPresets()
    with pytest.raises(ValueError, match="shape model's presets"):
        preset_fit.ModelPresets.from_record({"mean": mean.record(), "sides": [[1, 2]], "at_sd": 3})


def test_a_model_file_with_damaged_presets_is_refused(ref, tmp_path):
    from anatomic_hand.backend import io, shape_model, synth
    from anatomic_hand.backend.errors import AnatomicHandError

    model = shape_model.build(synth.population(ref, 4, 3), ref.skin_faces, ref.skeleton.names, quality=False)
    io.write_model(tmp_path / "ok.npz", model)
    assert io.read_model(tmp_path / "ok.npz").presets == {}          # a model without: the presets as designed
    io.write_model(tmp_path / "bad.npz", replace(model, presets={"mean": 1, "sides": [], "at_sd": 3}))
    with pytest.raises(AnatomicHandError, match="presets are damaged"):
        io.read_model(tmp_path / "bad.npz")


@pytest.mark.slow
def test_a_model_of_survey_people_gets_presets_that_fit_its_shapes(ref):
    """People of the survey's proportions (another family than synth's: a longer palm, a thinner one) miss the
    designed presets at +-3 SD of their model's first mode; at the fitted shapes the model's presets miss the
    limits by no more than the designed ones (those met stay met), and a shape between them (mode 1 at +1.5 SD)
    gets the tuning halfway and misses no more either."""
    from anatomic_hand.backend import population, shape_model

    shapes = population.population(ref, 10, 11)
    model = shape_model.build(shapes, ref.skin_faces, ref.skeleton.names, quality=False)
    presets, reports = preset_fit.for_model(model, ref, modes=1)
    assert len(presets.sides) == 1 and set(reports) == {"mean", "mode 1 +3 SD", "mode 1 -3 SD"}
    missed = 0
    for label, z in (("mean", None), ("mode 1 +3 SD", [3.0]), ("mode 1 -3 SD", [-3.0]), ("between", [1.5])):
        heads, tails, _ = model.skeleton(z)
        hand = preset_fit.Hand(replace(ref.skeleton, heads=heads, tails=tails), model.instance(z), ref.skin_faces,
                               ref.weights)
        for name, values in preset_fit.MEASURED.items():
            designed = hand.measure(values, CD.Tuning())
            tuned = hand.measure(values, presets.at(z))
            bounds = preset_fit.LIMITS
            assert preset_fit._shortfall(tuned, name, bounds) <= preset_fit._shortfall(designed, name, bounds) + 1e-9
            if label in reports:
                assert reports[label]["presets"][name]["meets_limits"] == preset_fit.meets(name, tuned)
            missed += not preset_fit.meets(name, designed)
    assert missed > 0                             # the designed presets do miss on these hands
