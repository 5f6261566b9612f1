"""Bad input never gives a wrong answer: each class of hostile input is refused with one line
(``redsdf: error: ...``, exit status 2, or 128 + the signal for SIGINT / SIGTERM) and leaves no
file behind, or converted by the documented rule (points of any real dtype)."""

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import redsdf
from redsdf.cli import main
from redsdf.data.dataset import read_dataset
from redsdf.errors import RedsdfError
from redsdf.fields.io import load_field, read_field_file, save_field
from redsdf.training.config import TrainConfig

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")
ENV = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent), "OMP_NUM_THREADS": "1",
       "MKL_NUM_THREADS": "1"}
FAST = ["--hidden", "16", "--layers", "1", "--batch-size", "256", "--threads", "1", "--quiet"]


def refused(capsys, argv: list[str], *fragments: str, folder: Path | None = None) -> str:
    """Run the CLI in this process; assert exit 2, one line ``redsdf: error: ...`` holding ``fragments``,
    and no new file in ``folder``. Returns the line."""
    before = sorted(folder.rglob("*")) if folder else None
    try:
        status = main(argv)
    except SystemExit as stop:  # argparse's usage errors
        status = stop.code
    lines = capsys.readouterr().err.strip().splitlines()
    assert status == 2, lines
    assert len(lines) == 1 and lines[0].startswith("redsdf: error: "), lines
    for fragment in fragments:
        assert fragment in lines[0]
    if folder:
        assert sorted(folder.rglob("*")) == before
    return lines[0]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    """A tiny table dataset and a field trained on it for two epochs (keeping its run folder)."""
    tmp = tmp_path_factory.mktemp("bad")
    assert main(["generate", "builtin:table", "-o", str(tmp / "d.h5"), "--surface", "300", "--near", "1500",
                 "--mid", "600", "--far", "300", "--quiet"]) == 0
    assert main(["train", str(tmp / "d.h5"), "-o", str(tmp / "f.pt"), "--epochs", "2", "--val-every-epochs", "1",
                 *FAST]) == 0
    return tmp


@pytest.fixture
def out(tmp_path):
    return tmp_path


# -- numeric settings: the API and the CLI refuse the same values ----------------------------------
NUMERIC = {"max_minutes": "positive", "epochs": "count", "batch_size": "count", "lr": "positive",
           "val_fraction": "fraction", "val_every_epochs": "count", "patience": "count", "threads": "count",
           "fourier_frequencies": "natural", "grid_levels": "natural", "hidden": "count", "layers": "count",
           "link_hidden": "count", "gate_warmup": "fraction", "input_clip": "positive", "num_nodes": "count"}
INTS = {"epochs", "batch_size", "val_every_epochs", "patience", "threads", "fourier_frequencies", "grid_levels",
        "hidden", "layers", "link_hidden", "num_nodes"}


def bad_values(kind: str, whole: bool) -> st.SearchStrategy:
    """Values a setting of ``kind`` must refuse: non-finite, out of range, fractional for whole numbers."""
    low = {"positive": st.floats(max_value=0), "count": st.integers(max_value=0),
           "natural": st.integers(max_value=-1), "fraction": st.floats(max_value=-1e-9) | st.floats(min_value=1.001)}
    values = st.sampled_from([math.nan, math.inf, -math.inf]) | low[kind]
    if whole:
        values |= st.floats(min_value=0.01, max_value=1e6).filter(lambda v: v != int(v))
    return values


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(sorted(NUMERIC)).flatmap(lambda name: st.tuples(
    st.just(name), bad_values(NUMERIC[name], name in INTS))))
def test_train_config_refuses_non_finite_and_out_of_range_numbers(case):
    name, value = case
    with pytest.raises(RedsdfError, match=name) as err:
        TrainConfig(**{name: value})
    assert name in err.value.params and "\n" not in str(err.value)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(sorted(NUMERIC)).flatmap(lambda name: st.tuples(
    st.just(name), bad_values(NUMERIC[name], False).map(repr))))
def test_train_flags_refuse_the_same_numbers_in_one_line(capsys, tmp_path, case):
    name, text = case
    flag = "--" + name.replace("_", "-")
    refused(capsys, ["train", "missing.h5", "-o", str(tmp_path / "f.pt"), flag, text], folder=tmp_path)


@pytest.mark.parametrize("argv, fragment", [
    (["generate", "builtin:table", "--far-radius", "inf"], "--far-radius"),
    (["generate", "builtin:table", "--near-sigma", "nan"], "--near-sigma"),
    (["generate", "builtin:table", "--near", "-5"], "--near"),
    (["generate", "--robot", "panda", "--configs", "0"], "--configs"),
    (["eval", "builtin:table", "--mesh", "builtin:table", "--points", "0"], "--points"),
    (["eval", "builtin:table", "--mesh", "builtin:table", "--slice-at", "nan"], "--slice-at"),
    (["eval", "builtin:table", "--mesh", "builtin:table", "--seed", "-1"], "--seed"),
    (["train", "d.h5", "--epochs", "2.5"], "--epochs"),
])
def test_cli_only_numbers_are_refused_in_one_line(capsys, out, argv, fragment):
    refused(capsys, [*argv, "-o", str(out / "x")] if argv[0] != "eval" else argv, fragment, folder=out)


# -- points: converted by the documented rule, never truncated --------------------------------------
FIELDS = {"table": lambda: load_field("builtin:table"), "box": lambda: redsdf.Box((0, 0, 0.5), (0.6, 0.4, 0.5))}


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(sorted(FIELDS)),
       st.sampled_from([torch.int64, torch.int32, torch.int16, torch.float16, torch.float64, torch.bfloat16]),
       st.lists(st.tuples(*[st.integers(-4, 4)] * 3), min_size=1, max_size=5))
def test_points_of_any_real_dtype_give_the_float32_answer(name, dtype, coords):
    field = FIELDS[name]()
    x = torch.tensor(coords, dtype=dtype)
    reference = field(x.to(torch.float32))
    d = field(x)
    d_grad, grad = field.distance_and_gradient(x)
    answer = dtype if dtype.is_floating_point else torch.float32
    assert d.dtype == d_grad.dtype == grad.dtype == answer
    tolerance = 0.05 if dtype in (torch.float16, torch.bfloat16) else 1e-5  # the half types' rounding of d
    torch.testing.assert_close(d.float(), reference, atol=tolerance, rtol=0.01)


def test_integer_points_are_not_truncated():
    table = load_field("builtin:table")
    assert abs(float(table(torch.tensor([[0, 0, 1]]))) - float(table(torch.tensor([[0.0, 0.0, 1.0]])))) < 1e-6


@pytest.mark.parametrize("x", [torch.zeros(2, 3, dtype=torch.bool), torch.zeros(2, 3, dtype=torch.complex64),
                               torch.tensor([[0.0, math.nan, 1.0]]), torch.tensor([[math.inf, 0.0, 1.0]]),
                               torch.zeros(2, 2), [0.0, 0.0, 1.0]])
@pytest.mark.parametrize("name", sorted(FIELDS))
def test_unusable_points_are_refused(name, x):
    with pytest.raises(RedsdfError):
        FIELDS[name]()(x)


# -- datasets: every corruption refused before training ---------------------------------------------
def _nan_normal(f):
    f["normal"][0, 0] = np.nan


def _nan_weight(f):
    f["weight"][3] = np.nan


def _negative_weight(f):
    f["weight"][3] = -1.0


def _float_config_index(f):
    del f["config_index"]
    f["config_index"] = np.zeros(len(f["points"]), dtype=np.float32)


def _points_group(f):
    del f["points"]
    f.create_group("points")


def _attribute(key, value):
    def corrupt(f):
        f.attrs[key] = value
    corrupt.__name__ = f"_{key}_{np.asarray(value).shape}"
    return corrupt


@pytest.mark.parametrize("corrupt", [_nan_normal, _nan_weight, _negative_weight, _float_config_index, _points_group,
                                     _attribute("box_rotation", np.ones((3, 3))),
                                     _attribute("box_rotation", np.eye(2)), _attribute("centre", 1.0),
                                     _attribute("bounding_radius", -1.0), _attribute("generator", "{not json"),
                                     _attribute("generator", '{"seed": NaN}')],
                         ids=lambda c: c.__name__.strip("_"))
def test_a_corrupt_dataset_is_refused_before_training(capsys, workdir, out, corrupt):
    data = out / "bad.h5"
    data.write_bytes((workdir / "d.h5").read_bytes())
    with h5py.File(data, "r+") as f:
        corrupt(f)
    refused(capsys, ["train", str(data), "-o", str(out / "f.pt"), *FAST], str(data), folder=out)


# -- field files: refused on load, never evaluated ---------------------------------------------------
def _payload(workdir) -> dict:
    return torch.load(workdir / "f.pt", weights_only=True)


@pytest.mark.parametrize("change, fragment", [
    (lambda p: p.pop("config"), "damaged"), (lambda p: p.pop("state_dict"), "damaged"),
    (lambda p: p.pop("metadata"), "damaged"), (lambda p: p["config"].update(nonsense=1), "config"),
    (lambda p: p["config"].update(bounding_radius=-1.0), "config"),
    (lambda p: p.update(format_version=True), "version"),
    (lambda p: p.update(format_version=3), "version"),
    (lambda p: next(v for v in p["state_dict"].values() if v.is_floating_point()).fill_(math.nan), "NaN"),
], ids=["no-config", "no-state-dict", "no-metadata", "unknown-key", "bad-radius", "version-bool", "version-3",
        "nan-weights"])
def test_a_damaged_field_file_is_refused(capsys, workdir, out, change, fragment):
    payload = _payload(workdir)
    change(payload)
    path = out / "bad.pt"
    torch.save(payload, path)
    with pytest.raises(RedsdfError, match=fragment):
        load_field(path)
    line = refused(capsys, ["eval", str(path), "--mesh", "builtin:table", "--points", "50", "--json"], folder=out)
    assert "nan" not in line.split(":", 2)[1].lower()


def test_load_field_refuses_what_is_not_a_path_and_missing_devices():
    with pytest.raises(RedsdfError, match="path"):
        load_field(123)
    with pytest.raises(RedsdfError, match="not a device"):
        load_field("builtin:table", map_location="warp-drive")
    if not torch.cuda.is_available():
        with pytest.raises(RedsdfError, match="no GPU"):
            load_field("builtin:table", map_location="cuda")


@pytest.mark.parametrize("metadata", [{"when": object()}, {"score": math.nan}, {1: "x"}, {"a": [np.float32(1)]}],
                         ids=["object", "nan", "int-key", "numpy"])
def test_save_field_refuses_metadata_it_cannot_load_back(out, metadata):
    with pytest.raises(RedsdfError, match="metadata"):
        save_field(load_field("builtin:table"), out / "f.pt", metadata)
    assert list(out.iterdir()) == []


def test_save_field_refuses_nan_weights(out):
    field = load_field("builtin:table")
    with torch.no_grad():
        next(field.parameters()).fill_(math.nan)
    with pytest.raises(RedsdfError, match="NaN"):
        save_field(field, out / "f.pt")
    assert list(out.iterdir()) == []


def test_eval_json_holds_no_nan_and_refuses_another_mesh(capsys, workdir):
    assert main(["eval", str(workdir / "f.pt"), "--mesh", "builtin:table", "--points", "200", "--json"]) == 0
    printed = capsys.readouterr().out
    assert "NaN" not in printed and "Infinity" not in printed
    refused(capsys, ["eval", str(workdir / "f.pt"), "--mesh", "builtin:shelf", "--points", "50"], "trained on")
    assert read_field_file(workdir / "f.pt")["metadata"]["source_hash"]


# -- meshes: geometry and scale ----------------------------------------------------------------------
def test_meshes_with_nan_vertices_far_away_or_truncated_are_refused(capsys, out):
    nan_obj = out / "nan.obj"
    nan_obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv nan 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    far = out / "far.stl"
    shift = trimesh.transformations.translation_matrix((1e6, 0, 0))
    trimesh.creation.box(extents=(1, 1, 1), transform=shift).export(far)
    whole = out / "whole.stl"
    trimesh.creation.box(extents=(1, 1, 1)).export(whole)
    cut = out / "cut.stl"
    cut.write_bytes(whole.read_bytes()[:300])
    for mesh, fragment in ((nan_obj, "NaN"), (far, "float32"), (cut, "truncated")):
        refused(capsys, ["generate", str(mesh), "-o", str(out / "d.h5"), "--surface", "100", "--near", "100",
                         "--mid", "100", "--far", "100", "--quiet"], fragment, folder=out)


def test_a_mesh_in_other_units_is_warned_about(out):
    tiny = out / "tiny.stl"
    trimesh.creation.box(extents=(1e-6, 1e-6, 1e-6)).export(tiny)
    from redsdf.data.meshes import load_mesh
    with pytest.warns(UserWarning, match="other units"):
        load_mesh(str(tiny))


# -- outputs and resources ---------------------------------------------------------------------------
@pytest.mark.parametrize("output, fragment", [(".", "folder"), ("", "empty")])
def test_output_paths_that_cannot_be_written_are_refused_before_work(capsys, workdir, out, output, fragment):
    os.chdir(out)
    refused(capsys, ["train", str(workdir / "d.h5"), "-o", output, *FAST], fragment, folder=out)
    refused(capsys, ["generate", "builtin:table", "-o", output], fragment, folder=out)


def test_devices_beyond_the_cores_and_a_missing_gpu_are_refused(capsys, workdir, out):
    refused(capsys, ["train", str(workdir / "d.h5"), "-o", str(out / "f.pt"), "--accelerator", "cpu",
                     "--devices", str(len(os.sched_getaffinity(0)) + 1)], "--devices", "cores", folder=out)
    if not torch.cuda.is_available():
        refused(capsys, ["train", str(workdir / "d.h5"), "-o", str(out / "f.pt"), "--accelerator", "gpu"],
                "--accelerator gpu", folder=out)


def test_damaged_or_mismatched_checkpoints_are_refused_on_resume(capsys, workdir, out):
    run = out / "run"
    (run / "checkpoints").mkdir(parents=True)
    last = run / "checkpoints" / "last.ckpt"
    last.write_bytes((workdir / "f_run" / "checkpoints" / "last.ckpt").read_bytes())
    argv = ["train", str(workdir / "d.h5"), "-o", str(out / "f.pt"), "--resume", "--run-dir", str(run), *FAST]
    refused(capsys, [*argv, "--model", "deepsdf", "--layers", "4"], "cannot be resumed", "--resume", folder=out)
    last.write_bytes(last.read_bytes()[:2000])
    refused(capsys, argv, "cannot be resumed", folder=out)


def test_a_diverging_run_stops_with_one_line_and_writes_no_field(capsys, workdir, out):
    refused(capsys, ["train", str(workdir / "d.h5"), "-o", str(out / "f.pt"), "--lr", "1e30", "--epochs", "3",
                     "--run-dir", str(out / "run"), *FAST], "diverged", "--lr", folder=out)


# -- signals, as subprocesses ------------------------------------------------------------------------
def _wait_for(condition, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)


def _stopped(proc: subprocess.Popen, signum: int) -> str:
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    lines = err.strip().splitlines()
    assert proc.returncode == 128 + signum, err
    assert len(lines) == 1 and lines[0].startswith(f"redsdf: error: interrupted ({signal.Signals(signum).name})"), err
    return lines[0]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupted_training_exits_128_plus_the_signal_and_resumes(workdir, out, signum):
    data, field, run = workdir / "d.h5", out / "f.pt", out / "run"
    argv = [sys.executable, "-m", "redsdf.cli", "train", str(data), "-o", str(field), "--run-dir", str(run),
            "--val-every-epochs", "1", *FAST]
    proc = subprocess.Popen([*argv, "--epochs", "100000", "--max-minutes", "5"], env=ENV, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _wait_for((run / "checkpoints" / "last.ckpt").is_file, proc)
    line = _stopped(proc, signum)
    assert "--resume" in line and str(run / "checkpoints" / "last.ckpt") in line
    assert not field.exists() and not list(out.glob(".*.tmp"))
    resumed = subprocess.run([*argv, "--resume", "--epochs", "100000", "--max-minutes", "0.05"], env=ENV, text=True,
                             capture_output=True, timeout=120)
    assert resumed.returncode == 0, resumed.stderr
    assert field.is_file()


SLOW_WRITE = """
import sys, time, h5py
from redsdf.cli import main
create = h5py.Group.create_dataset
def slow(self, name, *args, **kwargs):
    made = create(self, name, *args, **kwargs)
    time.sleep(30 if name == "normal" else 0)
    return made
h5py.Group.create_dataset = slow
sys.exit(main(sys.argv[1:]))
"""


def test_a_signal_while_the_temporary_file_is_made_leaves_no_file(tmp_path, monkeypatch):
    """SIGTERM arriving between the temporary file's creation and the write (here: from inside its
    chmod) is held until the cleanup is armed, so it raises there and the file goes."""
    from redsdf._atomic import atomic_path
    from redsdf._signals import signals_raise
    from redsdf.errors import Interrupted

    chmod = os.chmod
    monkeypatch.setattr(os, "chmod", lambda *args: (chmod(*args), os.kill(os.getpid(), signal.SIGTERM)))
    with pytest.raises(Interrupted), signals_raise():
        with atomic_path(tmp_path / "x.json") as tmp:
            tmp.write_text("{}")
    assert list(tmp_path.iterdir()) == []


def test_sigterm_during_a_dataset_write_leaves_no_file(out):
    proc = subprocess.Popen([sys.executable, "-c", SLOW_WRITE, "generate", "builtin:table", "-o", str(out / "d.h5"),
                             "--surface", "100", "--near", "100", "--mid", "100", "--far", "100", "--quiet"],
                            env=ENV, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _wait_for(lambda: list(out.glob(".d.h5.*.tmp")), proc)
    assert "no dataset written" in _stopped(proc, signal.SIGTERM)
    assert list(out.iterdir()) == []


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="two CPU processes need two cores")
def test_only_rank_0_of_a_ddp_run_prints(workdir, out):
    done = subprocess.run([sys.executable, "-m", "redsdf.cli", "train", str(workdir / "d.h5"), "-o", str(out / "f.pt"),
                           "--epochs", "1", "--accelerator", "cpu", "--devices", "2", "--strategy", "ddp", *FAST],
                          env=ENV, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("wrote") == 1 and (out / "f.pt").is_file()


def test_dataset_reader_accepts_what_generate_writes(workdir):
    data = read_dataset(workdir / "d.h5")
    assert np.isfinite(data.normal).all() and (data.weight >= 0).all()


CTRL_C_IN_TORCH_IMPORT = """
import builtins, os, signal, sys
real_import = builtins.__import__
def importing(name, *args, **kwargs):
    if name == "torch" and "torch" not in sys.modules:
        os.kill(os.getpid(), signal.SIGINT)
    return real_import(name, *args, **kwargs)
builtins.__import__ = importing
from redsdf.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_ctrl_c_while_torch_imports_is_one_line_and_130():
    done = subprocess.run([sys.executable, "-c", CTRL_C_IN_TORCH_IMPORT, "show", "builtin:table"], env=ENV,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 130, done.stderr
    assert done.stderr.strip() == "redsdf: error: interrupted (SIGINT)"
