"""Certificates: the measured overestimate of a field, stored in its file and used as a margin."""

import json

import numpy as np
import pytest
import torch
import trimesh

from redsdf import RedsdfError, load_field, save_field
from redsdf.cli import main
from redsdf.constraints.field import FieldConstraint
from redsdf.data.meshes import mesh_hash
from redsdf.evaluation.certify import certificate, certify_mesh_field, certify_robot_field, overestimate_stats
from redsdf.fields import Box, FieldUnion, ReDSDF, Sphere
from redsdf.fields.base import DistanceField
from redsdf.fields.precision import NativePrecision

BOX = trimesh.creation.box((0.4, 0.3, 0.2))


class Biased(DistanceField):
    """An exact box read ``bias`` metres too far: it overestimates by exactly ``bias`` everywhere."""

    def __init__(self, bias: float):
        super().__init__()
        self.box, self.bias = Box([0.0, 0.0, 0.0], [0.2, 0.15, 0.1]), bias

    def distance(self, x, q=None):
        return self.box.distance(x) + self.bias


def test_overestimate_stats_count_only_what_reads_too_far():
    true = np.zeros(10_000)
    pred = np.where(np.arange(10_000) < 9_990, -0.001, 0.002)  # 0.1 % read 2 mm too far
    pred[0] = 0.005
    stats = overestimate_stats(pred, true)
    assert stats["max_overestimate_mm"] == pytest.approx(5.0)
    assert stats["p9999_overestimate_mm"] == pytest.approx(2.0, abs=0.01)
    assert stats["over_1cm_frac"] == 0.0 and stats["n"] == 10_000


def test_inside_a_field_may_misread_the_depth_but_not_read_outside():
    """For a margin m >= 0 a point 24 mm deep read as 2 mm deep is as unsafe as it is: no
    overestimate; read as 3 mm outside it is one, by its positive reading."""
    true = np.full(4, -0.024)
    assert overestimate_stats(np.full(4, -0.002), true)["max_overestimate_mm"] == 0.0
    assert overestimate_stats(np.array([-0.002, -0.002, -0.002, 0.003]), true)["max_overestimate_mm"] == \
        pytest.approx(3.0)
    assert overestimate_stats(np.full(4, 0.013), np.full(4, 0.010))["max_overestimate_mm"] == pytest.approx(3.0)


def test_the_certificate_takes_the_larger_of_the_near_and_mid_percentiles():
    zeros = np.zeros(1000)
    pairs = {"near": (zeros + 0.001, zeros), "mid": (zeros + 0.003, zeros), "far": (zeros + 0.05, zeros),
             "beyond": (zeros, zeros)}
    cert = certificate(pairs, {"points_per_shell": 1000})
    assert cert["overestimate_m"] == pytest.approx(0.003)
    assert cert["shells"]["far"]["max_overestimate_mm"] == pytest.approx(50.0)
    json.dumps(cert, allow_nan=False)


def test_an_exact_field_certifies_at_zero_and_a_biased_one_at_its_bias():
    exact = certify_mesh_field(Box([0.0, 0.0, 0.0], [0.2, 0.15, 0.1]), BOX, n_per_shell=3000, progress=False)
    assert exact["overestimate_m"] < 1e-6
    assert all(s["n"] == 3000 for s in exact["shells"].values())
    biased = certify_mesh_field(Biased(0.004), BOX, n_per_shell=3000, progress=False)
    assert biased["overestimate_m"] == pytest.approx(0.004, abs=1e-6)


def test_an_untrained_robot_field_is_its_prior_and_never_overestimates():
    from redsdf.data.articulated import sample_free_configurations
    from redsdf.fields.kinematic import KinematicReDSDF, link_priors
    from redsdf.kinematics import load_robot

    panda = load_robot("panda_arm")
    field = KinematicReDSDF([0.0, 0.0, 0.5], 1.0, 7, {"robot": "panda_arm", **link_priors(panda)}).eval()
    configs = {"random": sample_free_configurations(panda, 2, seed=3)}
    cert = certify_robot_field(field, panda, configs, n_per_shell=400, progress=False)
    assert cert["settings"]["configurations"] == {"random": 2}
    assert all(s["max_overestimate_mm"] < 1e-3 for s in cert["shells"].values())


def test_certify_writes_the_certificate_that_the_constraint_margin_reads(tmp_path, capsys):
    torch.manual_seed(0)  # an untrained field; some initial weights never read too far (margin 0)
    field = ReDSDF([0.0, 0.0, 0.0], 0.3, [0.0, 0.0, 0.0], [0.2, 0.15, 0.1])
    path, mesh_path = tmp_path / "box.pt", tmp_path / "box.stl"
    BOX.export(mesh_path)
    save_field(field, path, {"object": str(mesh_path), "source_hash": mesh_hash(BOX)})
    with pytest.raises(RedsdfError, match="no certificate"):
        FieldConstraint(load_field(path), lambda s: s[:, None, :3], "certified", groups=1, state_dim=3)
    assert main(["eval", str(path), "--mesh", str(mesh_path), "--certify", "--points", "2000", "--quiet"]) == 0
    assert "certified overestimate" in capsys.readouterr().out
    loaded = load_field(path)
    assert loaded.metadata["object"] == str(mesh_path)
    margin = loaded.metadata["certified"]["overestimate_m"]
    assert loaded.certified_overestimate == margin > 0
    constraint = FieldConstraint(loaded, lambda s: s[:, None, :3], "certified", groups=1, state_dim=3)
    assert constraint.margin == margin
    assert main(["show", str(path)]) == 0
    shown = capsys.readouterr()
    assert json.loads(shown.out)["metadata"]["certified"]["overestimate_m"] == margin
    assert "certified overestimate" in shown.err


def test_exact_fields_and_unions_have_certified_overestimates():
    sphere = Sphere([0.0, 0.0, 0.0], 0.1)
    assert sphere.certified_overestimate == 0.0
    assert FieldUnion([sphere, Box([1.0, 0.0, 0.0], [0.1, 0.1, 0.1])]).certified_overestimate == 0.0
    assert FieldUnion([sphere, Biased(0.01)]).certified_overestimate is None
    assert NativePrecision(FieldUnion([sphere, sphere])).certified_overestimate == 0.0


def test_certify_refuses_shipped_files_without_an_output_and_output_without_certify(tmp_path, capsys):
    assert main(["eval", "builtin:table", "--mesh", "builtin:table", "--certify"]) == 2
    assert "shipped field: give -o" in capsys.readouterr().err
    assert main(["eval", "builtin:table", "--mesh", "builtin:table", "-o", str(tmp_path / "x.pt")]) == 2
    assert "use it with --certify" in capsys.readouterr().err
