"""End to end through the command line: generate -> train (seconds) -> eval, and bad input."""

import json
import subprocess
import sys

import pytest
import torch

from redsdf.cli import main

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "redsdf.cli", *args], capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny dataset and a field trained for a few seconds on the box mesh."""
    import trimesh
    tmp = tmp_path_factory.mktemp("e2e")
    mesh = tmp / "box.stl"
    trimesh.creation.box(extents=(0.4, 0.3, 0.2)).export(mesh)
    data, field = tmp / "box.h5", tmp / "box.pt"
    gen = run_cli("generate", str(mesh), "-o", str(data), "--surface", "500", "--near", "3000", "--mid", "1500",
                  "--far", "500", "--quiet")
    assert gen.returncode == 0, gen.stderr
    train = run_cli("train", str(data), "-o", str(field), "--epochs", "10", "--hidden", "32", "--layers", "2",
                    "--batch-size", "512", "--quiet", "--threads", "1")
    assert train.returncode == 0, train.stderr
    return tmp, mesh, data, field


def test_generate_train_eval_end_to_end(trained):
    tmp, mesh, data, field = trained
    assert (tmp / "box_run" / "checkpoints" / "last.ckpt").is_file()
    assert (tmp / "box_run" / "logs" / "metrics.csv").is_file()
    plot = tmp / "slice.png"
    out = run_cli("eval", str(field), "--mesh", str(mesh), "--json", "--points", "500", "--plot", str(plot))
    assert out.returncode == 0, out.stderr
    metrics = json.loads(out.stdout)  # exactly one JSON document on stdout
    assert set(metrics) == {"near", "mid", "far", "beyond"}
    for shell in metrics.values():
        assert set(shell) == {"n", "mae_mm", "p95_mm", "max_mm", "over_1cm_frac"} and shell["n"] == 500
    assert metrics["beyond"]["over_1cm_frac"] == 0.0  # the box prior never overestimates far away
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_resume_continues_training(trained):
    tmp, mesh, data, field = trained
    last = tmp / "box_run" / "checkpoints" / "last.ckpt"
    steps_before = torch.load(last, weights_only=True)["global_step"]
    out = run_cli("train", str(data), "-o", str(field), "--epochs", "12", "--hidden", "32", "--layers", "2",
                  "--batch-size", "512", "--quiet", "--threads", "1", "--resume")
    assert out.returncode == 0, out.stderr
    steps_after = torch.load(last, weights_only=True)["global_step"]
    assert steps_before > 0 and steps_after > steps_before  # continued, not restarted


def test_loaded_field_is_a_working_module(trained):
    import redsdf
    _, _, _, field_path = trained
    field = redsdf.load_field(field_path)
    d, grad = field.distance_and_gradient(torch.zeros(4, 3))
    assert (d < 0).all() and grad.shape == (4, 3)
    assert field.metadata["training_data_sha256"] and field.metadata["units"] == "m"


def expect_one_line_error(capsys, argv, pattern):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert pattern in err


def test_bad_inputs_fail_with_one_line(tmp_path, capsys, trained):
    _, mesh, data, field = trained
    expect_one_line_error(capsys, ["generate", str(tmp_path / "nope.stl"), "-o", str(tmp_path / "x.h5")], "not found")
    empty = tmp_path / "empty.obj"
    empty.write_text("")
    expect_one_line_error(capsys, ["generate", str(empty), "-o", str(tmp_path / "x.h5")], "mesh")
    expect_one_line_error(capsys, ["generate", str(mesh), "-o", str(tmp_path / "missing" / "x.h5")], "does not exist")
    expect_one_line_error(capsys, ["train", str(tmp_path / "none.h5"), "-o", str(tmp_path / "f.pt")], "not found")
    corrupt = tmp_path / "corrupt.h5"
    corrupt.write_bytes(data.read_bytes()[:1000])
    expect_one_line_error(capsys, ["train", str(corrupt), "-o", str(tmp_path / "f.pt")], "HDF5")
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(field.read_bytes()[:500])
    expect_one_line_error(capsys, ["eval", str(truncated), "--mesh", str(mesh)], "not a readable field file")
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    expect_one_line_error(capsys, ["eval", str(foreign), "--mesh", str(mesh)], "not a redsdf field")
    expect_one_line_error(capsys, ["train", str(data), "-o", str(tmp_path / "f.pt"), "--resume"], "nothing to resume")
    expect_one_line_error(capsys, ["train", str(data), "-o", str(tmp_path / "f.pt"), "--link-hidden", "0"],
                          "--link-hidden must be a whole number >= 1")
    assert not (tmp_path / "f.pt").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["corrupt.h5", "empty.obj", "foreign.pt", "truncated.pt"]


def test_field_rejects_nan_and_wrong_shapes(trained):
    import redsdf
    field = redsdf.load_field(trained[3])
    with pytest.raises(redsdf.RedsdfError, match="NaN"):
        field(torch.tensor([[0.0, float("nan"), 0.0]]))
    with pytest.raises(redsdf.RedsdfError, match="shape"):
        field(torch.zeros(3, 2))


def test_show_reads_field_files_and_builtin_names(trained, capsys):
    field = trained[3]
    for path in (str(field), "builtin:table"):
        assert main(["show", path]) == 0
        shown = json.loads(capsys.readouterr().out)
        assert shown["class"] == "ReDSDF" and shown["metadata"]["train"]["steps"] > 0


def test_train_options_are_built_from_train_config():
    import dataclasses

    from redsdf.cli import build_parser, config_from_args, option_flag
    from redsdf.training.config import TrainConfig
    from redsdf.training.losses import LossWeights

    parser = build_parser()
    assert config_from_args(TrainConfig, parser.parse_args(["train", "d.h5", "-o", "f.pt"])) == TrainConfig()
    train_help = parser._subparsers._group_actions[0].choices["train"].format_help()
    settings = [f for f in dataclasses.fields(TrainConfig) if f.name != "loss"] + list(dataclasses.fields(LossWeights))
    for field in settings:
        assert option_flag(field) in train_help and field.metadata["help"].split()[0] in train_help, field.name
    argv = ["train", "d.h5", "-o", "f.pt", "--rho-max", "none", "--no-kinematics", "--devices", "2",
            "--alpha-min", "4", "--link-hidden", "16", "--overestimate-band", "0.1", "--epochs", "3"]
    assert config_from_args(TrainConfig, parser.parse_args(argv)) == TrainConfig(
        rho_max=None, kinematics=False, devices=2, alpha_min=4.0, link_hidden=16, epochs=3,
        loss=LossWeights(overestimate_band=0.1))


@pytest.mark.parametrize("argv, message", [
    (["--max-minutes", "0"], "--max-minutes must be a finite number > 0, got 0.0"),
    (["--max-minutes", "none"], "give a budget: --max-minutes and/or --epochs"),
    (["--val-fraction", "1"], "--val-fraction must be a finite number > 0 and < 1, got 1.0"),
    (["--rho-min", "2"], "the gate radius needs 0 <= --rho-min < --rho-init < --rho-max, got 2.0, 1.3, 1.6"),
    (["--hidden", "0"], "--hidden must be a whole number >= 1, got 0"),
])
def test_settings_errors_name_the_flags(tmp_path, capsys, argv, message):
    expect_one_line_error(capsys, ["train", str(tmp_path / "d.h5"), "-o", str(tmp_path / "f.pt"), *argv], message)


def test_the_cli_spells_the_parameters_a_library_error_names_as_its_flags():
    from redsdf.cli import build_parser, in_cli_terms

    parser = build_parser()
    args = parser.parse_args(["train", "d.h5", "-o", "f.pt"])
    err = redsdf_error("a kinematic field's prior is its links' boxes, not far_field='box': use far_field='links' "
                       "or 'auto', or kinematics=False", ("far_field", "kinematics"))
    assert in_cli_terms(err, parser, args) == ("a kinematic field's prior is its links' boxes, not --far-field box: "
                                               "use --far-field links or 'auto', or --no-kinematics")
    err = redsdf_error("nothing to resume: train once without resume=True", ("resume",))
    assert in_cli_terms(err, parser, args) == "nothing to resume: train once without --resume"
    generate = parser.parse_args(["generate", "m.stl", "-o", "d.h5"])
    err = redsdf_error("need 0 < near_sigma < mid_max, and some near points", ("near_sigma", "mid_max", "near"))
    assert in_cli_terms(err, parser, generate) == "need 0 < --near-sigma < --mid-max, and some --near points"


def redsdf_error(message, params):
    import redsdf
    return redsdf.RedsdfError(message, params)


def test_library_errors_name_no_command_line_flags():
    """Errors raised in the library name parameters (max_minutes), never the CLI's flags (--max-minutes)."""
    import re
    from pathlib import Path

    import redsdf
    root = Path(redsdf.__file__).parent
    for package in ("fields", "training", "data", "evaluation"):
        for path in (root / package).glob("*.py"):
            source = path.read_text()
            for call in re.finditer(r"RedsdfError\((.*?)\)\s*(?:from|$)", source, re.S | re.M):
                # a script's command line (how to remake a missing asset) is no CLI flag
                text = call.group(1).replace("benchmarks.pretrained --only", "")
                assert not re.search(r"--[a-z]", text), f"{path.name}: {call.group(1)[:80]}"


def test_a_ctrl_c_a_library_swallows_still_stops_the_command(monkeypatch, capsys):
    """A bare ``except:`` (as around some optional imports) catching Ctrl-C's exception does not make a run succeed."""
    import os
    import signal
    import time

    import redsdf.cli as cli

    def swallowing(args):
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)
        except BaseException:
            pass
        return 0

    monkeypatch.setattr(cli, "cmd_show", swallowing)
    assert cli.main(["show", "anything.pt"]) == 130
    assert capsys.readouterr().err.strip() == "redsdf: error: interrupted (SIGINT)"
