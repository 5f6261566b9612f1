"""Shared control templates: mappings, projections, the FSM, the eq. 5-7 rewards, TOML and bad input."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from redsdf.errors import RedsdfError
from redsdf.fields.base import DistanceField
from redsdf.fields.primitives import Box, Plane, Sphere
from redsdf.sct import (
    Cone,
    Cuboid,
    FixedOrientation,
    KeepOut,
    Linear,
    Phase,
    SharedControlTemplate,
    TiltBound,
    TiltFromDistance,
    TiltProjection,
    Transition,
    Translation,
    builtin_template,
    dumps_template,
    load_template,
    loads_template,
    save_template,
)
from redsdf.sct.se3 import displace, displacement, make_pose, rotation_of, tilt_angle, z_cross


def random_poses(n: int, seed: int, spread: float = 0.3) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    rots = Rotation.random(n, random_state=seed).as_matrix()
    poses = []
    for r, p in zip(rots, rng.uniform(-spread, spread, (n, 3))):
        h = np.eye(4)
        h[:3, :3], h[:3, 3] = r, p
        poses.append(h)
    return poses


def far_fields() -> dict:
    """Obstacles that no test pose reaches: the pour template's keep-outs stay inactive."""
    return {"mug": Sphere(center=(5.0, 5.0, 5.0), radius=0.1), "table": Plane((0.0, 0.0, 1.0), -5.0)}


# --- SE(3) helpers and input mappings ---------------------------------------------------------------------

def test_displacement_inverts_displace():
    for h in random_poses(10, 0):
        xi = np.random.default_rng(1).uniform(-0.5, 0.5, 6)
        np.testing.assert_allclose(displacement(h, displace(h, xi)), xi, atol=1e-12)


def test_rotation_of_and_z_cross_agree_with_scipy_and_numpy():
    for h in random_poses(10, 12):
        np.testing.assert_allclose(rotation_of(h[:3, :3]).as_matrix(), h[:3, :3], atol=1e-12)
        np.testing.assert_allclose(z_cross(h[:3, 2]), np.cross((0.0, 0.0, 1.0), h[:3, 2]), atol=1e-15)


def test_translation_maps_three_inputs_to_the_three_translations():
    m = Translation(speed=0.2)
    assert m.dim == 3
    np.testing.assert_allclose(m.displacement(np.array([1.0, -0.5, 0.25]), dt=0.1), [0.02, -0.01, 0.005, 0, 0, 0])


def test_tilt_projection_maps_a3_to_z_and_the_projection_of_a1_a2_to_the_tilt():
    m = TiltProjection(speed=0.05, angular_speed=0.5, direction=(0.0, -1.0, 0.0), dt=0.1)
    np.testing.assert_allclose(m.axis, [1.0, 0.0, 0.0], atol=1e-15)
    xi = m.displacement(np.array([0.7, -1.0, 0.5]))  # projection of [0.7, -1, 0] on (0, -1, 0) is 1
    np.testing.assert_allclose(xi, [0.0, 0.0, 0.0025, 0.05, 0.0, 0.0], atol=1e-15)
    tilted = displace(make_pose(), xi)
    assert tilt_angle(tilted) == pytest.approx(0.05)
    assert tilted[1, 2] < 0  # the opening leans towards the pour direction
    diagonal = TiltProjection(direction=(1.0, 1.0, 0.0), dt=1.0).displacement(np.array([1.0, 1.0, 0.0]))
    np.testing.assert_allclose(np.linalg.norm(diagonal[3:]), 0.5 * math.sqrt(2))


def test_linear_mapping_is_its_matrix_times_the_input():
    matrix = np.zeros((6, 2))
    matrix[2, 0], matrix[5, 1] = 0.1, 0.8
    m = Linear(matrix=matrix, dt=0.5)
    assert m.dim == 2
    np.testing.assert_allclose(m.displacement(np.array([1.0, -1.0])), [0, 0, 0.05, 0, 0, -0.4])


def test_mapping_rejects_a_wrong_input_length_and_a_missing_period():
    with pytest.raises(RedsdfError, match="takes 3 finite inputs"):
        Translation().displacement(np.zeros(2), dt=0.1)
    with pytest.raises(RedsdfError, match="no period"):
        Translation().displacement(np.zeros(3))
    with pytest.raises(RedsdfError, match="6 x n"):
        Linear(matrix=np.zeros((6, 7)))


# --- active constraints ----------------------------------------------------------------------------------

def assert_idempotent(constraint, poses):
    for h in poses:
        once = constraint.project(h)
        np.testing.assert_allclose(constraint.project(once), once, atol=1e-12)


def test_cuboid_projection_clips_the_position_and_keeps_orientation():
    c = Cuboid(size=(0.008, 0.008, 0.1), center=(0.0, 0.0, 0.0))
    poses = random_poses(50, 2)
    for h in poses:
        out = c.project(h)
        assert np.all(np.abs(out[:3, 3]) <= np.array([0.004, 0.004, 0.05]) + 1e-15)
        np.testing.assert_array_equal(out[:3, :3], h[:3, :3])
    inside = make_pose((0.001, -0.002, 0.03))
    np.testing.assert_array_equal(c.project(inside), inside)
    assert_idempotent(c, poses)


def test_cone_projection_is_the_closest_point_of_the_cone():
    cone = Cone(half_angle=0.3, apex=(0.0, 0.0, -0.1), axis=(0.0, 0.0, 1.0))
    rng = np.random.default_rng(3)
    samples = rng.uniform(-0.5, 0.5, (4000, 3))
    rel = samples - cone.apex
    members = samples[np.hypot(rel[:, 0], rel[:, 1]) <= rel[:, 2] * math.tan(0.3)]
    poses = random_poses(60, 4)
    for h in poses:
        out = cone.project(h)[:3, 3]
        v = out - cone.apex
        assert np.hypot(v[0], v[1]) <= v[2] * math.tan(0.3) + 1e-12
        gap = np.linalg.norm(h[:3, 3] - out)
        assert gap <= np.linalg.norm(members - h[:3, 3], axis=1).min() + 1e-12
    assert_idempotent(cone, poses)


def test_tilt_bound_turns_the_tool_to_the_nearest_bound_about_its_origin():
    bound = TiltBound(1.0, 2.2)
    poses = random_poses(60, 5)
    for h in poses:
        out = bound.project(h)
        alpha, clipped = tilt_angle(h), min(max(tilt_angle(h), 1.0), 2.2)
        assert tilt_angle(out) == pytest.approx(clipped, abs=1e-9)
        np.testing.assert_array_equal(out[:3, 3], h[:3, 3])
        turn = Rotation.from_matrix(out[:3, :3] @ h[:3, :3].T).magnitude()
        assert turn == pytest.approx(abs(clipped - alpha), abs=1e-9)  # the shortest turn
    upright = bound.project(make_pose())
    assert tilt_angle(upright) == pytest.approx(1.0)
    assert_idempotent(bound, poses)


def test_tilt_from_distance_sets_the_tilt_the_distance_prescribes():
    c = TiltFromDistance(near_distance=0.04, far_distance=0.15, near_tilt=1.0, far_tilt=0.0)
    for d, expected in ((0.3, 0.0), (0.15, 0.0), (0.095, 0.5), (0.04, 1.0), (0.01, 1.0)):
        out = c.project(make_pose((0.0, d, 0.0), rotvec=(0.3, 0.2, 0.1)))
        assert tilt_angle(out) == pytest.approx(expected, abs=1e-12)
        assert out[1, 2] <= 1e-15  # leaning towards -y, the default pour direction
    assert_idempotent(c, random_poses(30, 6))


def test_fixed_orientation_sets_the_rotation_and_keeps_the_position():
    c = FixedOrientation(rotvec=(0.0, 0.0, 0.5))
    for h in random_poses(10, 7):
        out = c.project(h)
        np.testing.assert_allclose(Rotation.from_matrix(out[:3, :3]).as_rotvec(), [0, 0, 0.5], atol=1e-12)
        np.testing.assert_array_equal(out[:3, 3], h[:3, 3])
    assert_idempotent(c, random_poses(10, 8))


@pytest.mark.parametrize("field", [Box(center=(0.05, 0.0, -0.02), half_extents=(0.15, 0.1, 0.05)),
                                   Sphere(center=(0.0, 0.05, 0.0), radius=0.12)], ids=["box", "sphere"])
def test_keep_out_projection_leaves_every_tool_point_margin_away(field):
    points = ((0.0, 0.0, 0.0), (0.0, 0.0, -0.1), (0.05, 0.0, -0.2))
    keep_out = KeepOut(field, margin=0.03, points=points, iterations=20)
    poses = random_poses(80, 9, spread=0.25)
    inside = 0
    for h in poses:
        d_before, _ = keep_out.clearance(h)
        out = keep_out.project(h)
        d_after, _ = keep_out.clearance(out)
        inside += bool((d_before < 0.03).any())
        assert d_after.min() >= 0.03 - 1e-6
        np.testing.assert_array_equal(out[:3, :3], h[:3, :3])
        if (d_before >= 0.03).all():
            np.testing.assert_array_equal(out, h)
    assert inside > 10  # the test poses do start inside the margin
    for h in poses:
        once = keep_out.project(h)
        np.testing.assert_allclose(keep_out.project(once), once, atol=1e-6)


class TorchOnly(DistanceField):
    """An analytic field seen as any other field (no NumPy closed form): the keep-out's torch path."""

    def __init__(self, field):
        super().__init__()
        self.field = field

    def distance(self, x, q=None):
        return self.field.distance(x)


@pytest.mark.parametrize("field", [Box(center=(0.05, 0.0, -0.02), half_extents=(0.15, 0.1, 0.05)),
                                   Sphere(center=(0.0, 0.05, 0.0), radius=0.12)], ids=["box", "sphere"])
def test_keep_out_on_an_analytic_field_projects_in_numpy_as_through_torch(field):
    points = ((0.0, 0.0, 0.0), (0.0, 0.0, -0.1), (0.05, 0.0, -0.2))
    screened, torch_only = (KeepOut(f, margin=0.03, points=points, iterations=20) for f in (field, TorchOnly(field)))
    for h in random_poses(80, 11, spread=0.25):
        np.testing.assert_allclose(screened.project(h), torch_only.project(h), atol=1e-9)


class ScaledSphere(DistanceField):
    """Not a true SDF: d = (|x - c|² - r²) / (2 r), zero on the sphere, gradient by autograd (as a learned field)."""

    def distance(self, x, q=None):
        return ((x - 0.1).pow(2).sum(-1) - 0.15 ** 2) / 0.3


def test_keep_out_converges_on_a_field_that_is_not_a_true_distance():
    keep_out = KeepOut(ScaledSphere(), margin=0.02, points=((0.0, 0.0, 0.0), (0.0, 0.05, 0.0)))
    for h in random_poses(40, 10, spread=0.2):
        assert keep_out.clearance(keep_out.project(h))[0].min() >= 0.02 - 1e-6


def test_keep_out_by_name_resolves_in_the_task_fields_and_refuses_unresolved_use():
    named = KeepOut("table", margin=0.02)
    with pytest.raises(RedsdfError, match="call template.resolve"):
        named.project(make_pose())
    with pytest.raises(RedsdfError, match="not among the task's sct_fields"):
        named.resolved({"mug": Sphere()})
    table = Plane((0.0, 0.0, 1.0), 0.0)
    out = named.resolved({"table": table}).project(make_pose((0.1, 0.2, -0.3)))
    np.testing.assert_allclose(out[:3, 3], [0.1, 0.2, 0.02], atol=1e-12)


# --- the FSM --------------------------------------------------------------------------------------------

def test_transitions_fire_only_below_the_threshold():
    pour = builtin_template("pour")
    assert pour.initial == "translational" and pour.names == ("translational", "tilt", "pour")
    assert pour.next_phase("translational", make_pose((0.0, 0.0, 0.25))) == "translational"
    assert pour.next_phase("translational", make_pose((0.0, 0.0, 0.249))) == "tilt"
    assert pour.next_phase("tilt", make_pose((0.0, 0.0, 0.05))) == "tilt"
    assert pour.next_phase("tilt", make_pose((0.0, 0.03, 0.0))) == "pour"
    assert pour.next_phase("pour", make_pose(rotvec=(1.99, 0.0, 0.0))) == "pour"  # the final phase stays
    assert pour.complete("pour", make_pose(rotvec=(1.99, 0.0, 0.0)))
    assert not pour.complete("pour", make_pose(rotvec=(1.5, 0.0, 0.0)))


def drive_pour(template: SharedControlTemplate, dt: float = 0.05):
    """Run the pour template on an ideal controller (pose = desired pose): towards the mug, then tilt."""
    pose, phase = make_pose((0.25, 0.1, 0.15)), template.initial
    steps = []
    for _ in range(400):
        p = pose[:3, 3]
        a = -p / max(np.linalg.norm(p), 1e-9) * min(1.0, np.linalg.norm(p) / 0.005)
        if phase == "pour":
            a = np.array([0.0, -1.0, 0.0])
        new = template.step(phase, pose, a, dt)
        steps.append((phase, pose, new, a))
        pose, phase = new, template.next_phase(phase, new)
        if template.complete(phase, pose):
            break
    return steps, pose, phase


def test_pour_template_runs_through_its_phases_to_completion():
    template = builtin_template("pour").resolve(far_fields())
    steps, pose, phase = drive_pour(template)
    phases = [s[0] for s in steps]
    assert phases[0] == "translational" and phase == "pour"
    assert phases == sorted(phases, key=template.names.index)  # the phases come in order, each once
    assert {"tilt", "pour"} <= set(phases)
    for name, before, after, _ in steps:
        if name == "translational":
            assert tilt_angle(after) == pytest.approx(0.0, abs=1e-12)  # upright while transporting
        if name == "pour":
            assert 1.0 - 1e-9 <= tilt_angle(after) <= 2.2 + 1e-9
    assert template.complete(phase, pose)
    assert abs(tilt_angle(pose) - 2.0) < 0.05


# --- rewards --------------------------------------------------------------------------------------------

def test_rewards_equal_eq_5_to_7_by_hand():
    insert = builtin_template("insert")
    before, after = make_pose((0.001, 0.0, 0.03)), make_pose((0.001, 0.0, 0.025))
    a, f = np.array([0.5, -0.2, -1.0]), np.array([1.0, -2.0, 6.0])
    d0, d1 = 0.03 + 0.01, 0.025 + 0.01
    expected = 50.0 + 300.0 * (d0 - d1) - a @ a - f @ f / 12.0
    assert insert.shaped_reward(50.0, "insert", before, after, a, f) == pytest.approx(expected, rel=1e-12)
    assert insert.sparse_reward(50.0, a) == pytest.approx(50.0 - a @ a)
    weighted = SharedControlTemplate(insert.phases, k=2.0, action_cost=(1.0, 2.0, 3.0), force_cost=(0.0, 0.0, 0.5))
    expected = 2.0 * (d0 - d1) - (0.25 + 2 * 0.04 + 3 * 1.0) - 0.5 * 36.0
    assert weighted.shaped_reward(0.0, "insert", before, after, a, f) == pytest.approx(expected, rel=1e-12)


def test_the_shaping_term_is_continuous_across_a_phase_change():
    template = builtin_template("pour").resolve(far_fields())
    steps, _, _ = drive_pour(template)
    zero = np.zeros(3)
    terms = [template.shaped_reward(0.0, phase, before, after, zero) for phase, before, after, _ in steps]
    # each term is k times one distance's change over one step: at most 0.005 m or 0.025 rad per step
    assert max(abs(t) for t in terms) <= 200.0 * 0.025 + 1e-9
    changes = [i for i in range(1, len(steps)) if steps[i][0] != steps[i - 1][0]]
    assert len(changes) == 2
    i = changes[1]  # tilt -> pour: the naive d_{t-1} of the old phase against d_t of the new would jump
    naive = 200.0 * (template.distance("tilt", steps[i][1]) - template.distance("pour", steps[i][2]))
    assert naive < -50.0
    assert abs(terms[i]) <= 200.0 * 0.025 + 1e-9


# --- TOML -----------------------------------------------------------------------------------------------

INSERT_TOML = """
k = 300.0
action_cost = 1.0
force_cost = 0.08333333333333333

[[phases]]
name = "insert"
mapping = { type = "translation", speed = 0.02 }
transition = { distance = "z", threshold = 0.002, target = -0.01 }

[[phases.constraints]]
type = "fixed_orientation"

[[phases.constraints]]
type = "cuboid"
size = [0.008, 0.008, 0.1]
center = [0.0, 0.0, 0.0]
"""


@pytest.mark.parametrize("name", ["pour", "insert"])
def test_builtins_round_trip_through_toml(name, tmp_path):
    template = builtin_template(name)
    assert loads_template(dumps_template(template)) == template
    save_template(template, tmp_path / "t.toml")
    assert load_template(tmp_path / "t.toml") == template


def test_a_hand_written_toml_equals_the_python_builtin():
    assert loads_template(INSERT_TOML) == builtin_template("insert")


def test_the_docstring_example_builds():
    approach = Phase("approach", Translation(speed=0.1), (FixedOrientation(),),
                     Transition("xy", threshold=0.005, to="descend"))
    descend = Phase("descend", Translation(speed=0.02), (FixedOrientation(), Cuboid((0.01, 0.01, 0.2))),
                    Transition("z", threshold=0.002, target=-0.05))
    template = SharedControlTemplate((approach, descend), k=100.0)
    assert template.dim == 3 and template.next_phase("approach", make_pose((0.001, 0.0, 0.1))) == "descend"


# --- bad input: one line naming the template field ------------------------------------------------------

def phase(name, to=None, mapping=None, threshold=0.01):
    return Phase(name, mapping or Translation(), (), Transition("tip", threshold=threshold, to=to))


@pytest.mark.parametrize("build, field", [
    (lambda: SharedControlTemplate((phase("a", to="b"),)), "phases[0].transition.to"),
    (lambda: SharedControlTemplate((phase("a"), phase("b"))), "phases[1]"),
    (lambda: SharedControlTemplate((phase("a", to="b"), phase("b", mapping=Linear()))), "phases[1].mapping"),
    (lambda: SharedControlTemplate((phase("a"), phase("a"))), "phases[1].name"),
    (lambda: SharedControlTemplate((phase("a"),), initial="z"), "initial"),
    (lambda: SharedControlTemplate(()), "phases"),
    (lambda: Transition("tip"), "transition.threshold"),
    (lambda: Transition("speed", threshold=0.1), "transition.distance"),
    (lambda: builtin_template("stir"), "unknown built-in"),
    (lambda: loads_template(INSERT_TOML.replace("threshold = 0.002, ", "")), "transition.threshold"),
    (lambda: loads_template(INSERT_TOML.replace('"translation"', '"warp"')), "phases[0].mapping.type"),
    (lambda: loads_template(INSERT_TOML.replace("speed = 0.02", "sped = 0.02")), "phases[0].mapping: unknown key"),
    (lambda: loads_template(INSERT_TOML.replace("speed = 0.02", "speed = -1.0")), "phases[0].mapping: speed"),
    (lambda: loads_template(INSERT_TOML.replace('"cuboid"', '"sphere"')), "phases[0].constraints[1].type"),
    (lambda: loads_template("k = [1"), "not valid TOML"),
], ids=["unknown-to", "unreachable", "dimension", "duplicate", "initial", "empty", "no-threshold", "distance",
        "builtin", "toml-no-threshold", "toml-mapping", "toml-key", "toml-value", "toml-constraint", "toml-syntax"])
def test_bad_templates_raise_one_line_naming_the_field(build, field):
    with pytest.raises(RedsdfError) as err:
        build()
    message = str(err.value)
    assert field in message and "\n" not in message


def test_unreachable_and_dimension_messages_say_what_to_do():
    with pytest.raises(RedsdfError, match=r"phases\[1\] \('b'\) is unreachable from initial 'a'"):
        SharedControlTemplate((phase("a"), phase("b")))
    with pytest.raises(RedsdfError, match="takes 1 inputs but phases\\[0\\].mapping takes 3"):
        SharedControlTemplate((phase("a", to="b"), phase("b", mapping=Linear())))


def test_the_template_package_does_not_import_gymnasium():
    import subprocess
    import sys
    code = "import sys, redsdf.sct; assert 'gymnasium' not in sys.modules, 'gymnasium imported'"
    subprocess.run([sys.executable, "-c", code], check=True)
