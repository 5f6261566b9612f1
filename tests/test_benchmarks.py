"""The benchmarks' shared plumbing: the provenance record, the result writer, one entry point per module."""

import ast
import json
import re
import shlex
from pathlib import Path

import pytest

from benchmarks import _common, collision_coverage
from redsdf import provenance
from redsdf.errors import RedsdfError

BENCHMARKS = Path(_common.__file__).parent


def test_provenance_records_every_field_of_the_running_process():
    record = provenance.provenance(["python", "-m", "benchmarks.kinematics", "--output", "a b.json"])
    assert set(record) == set(provenance.FIELDS)
    assert record["command"] == "python -m benchmarks.kinematics --output 'a b.json'"
    assert shlex.split(record["command"])[-1] == "a b.json"
    assert record["commit"] == "unknown" or re.fullmatch(r"[0-9a-f]{40}", record["commit"])
    assert record["dirty"] in (True, False, "unknown")
    assert {"python", "redsdf", "torch", "numpy"} <= set(record["versions"])
    assert isinstance(record["torch_threads"], int) and record["torch_threads"] >= 1
    assert record["cpu_count"] >= 1 and record["platform"] and record["utc"].endswith("+00:00")


def test_provenance_outside_a_clone_says_unknown(monkeypatch):
    monkeypatch.setattr(provenance, "_git", lambda *args: None)
    monkeypatch.setattr(provenance, "_CODE_STATE", None)
    record = provenance.provenance([])
    assert record["commit"] == "unknown" and record["dirty"] == "unknown"


def test_optional_libraries_are_recorded_once_imported():
    import gymnasium  # noqa: F401

    assert "gymnasium" in provenance.library_versions()


def test_result_writer_puts_provenance_first_and_leaves_no_temporary_file(tmp_path):
    path = tmp_path / "result.json"
    doc = provenance.write_result_json(path, {"value": 1.5, "provenance": "stale"}, argv=["bench"])
    saved = json.loads(path.read_text())
    assert saved == doc and list(saved) == ["provenance", "value"] and saved["provenance"]["command"] == "bench"
    assert [p.name for p in tmp_path.iterdir()] == ["result.json"]


def test_non_finite_numbers_are_written_as_null(tmp_path):
    doc = provenance.write_result_json(tmp_path / "r.json",
                                       {"loss": float("nan"), "curve": [1.0, float("inf")], "n": 3})
    assert doc["loss"] is None and doc["curve"] == [1.0, None] and doc["n"] == 3
    assert "NaN" not in (tmp_path / "r.json").read_text() and json.loads((tmp_path / "r.json").read_text())["n"] == 3


def test_a_benchmark_writes_its_json_with_provenance_and_its_plot_beside_it(tmp_path, capsys):
    output = tmp_path / "coverage.json"
    argv = ["--samples", "300", "--protrusion", "0.03", "--output", str(output)]
    assert collision_coverage.main(argv) == 0
    saved = json.loads(output.read_text())
    assert json.loads(capsys.readouterr().out) == saved
    assert set(saved["provenance"]) == set(provenance.FIELDS) and saved["provenance"]["torch_threads"] == 1
    assert saved["spheres"]["0.03"]["total"] > 0
    assert output.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("call, message", [
    (lambda tmp: _common.output_paths(str(tmp / "missing" / "x.json")), "does not exist"),
    (lambda tmp: _common.output_paths(str(tmp / "x.png")), "--output must name a .json file"),
    (lambda tmp: _common.names("table,sofa", ("table", "shelf"), "--tasks"), "unknown --tasks value(s) sofa"),
    (lambda tmp: _common.names(" , ", ("table", "shelf"), "--tasks"), "--tasks is empty"),
    (lambda tmp: _common.pin_threads(0), "--threads must be at least 1"),
    (lambda tmp: collision_coverage.main(["--protrusion", "x", "--output", str(tmp / "c.json")]), "--protrusion"),
])
def test_bad_input_raises_one_line_naming_the_option(tmp_path, call, message):
    with pytest.raises(RedsdfError, match=re.escape(message)) as err:
        call(tmp_path)
    assert "\n" not in str(err.value)
    assert list(tmp_path.iterdir()) == []


def test_run_prints_one_line_and_exits_2_on_a_library_error(capsys):
    with pytest.raises(SystemExit) as done:
        _common.run(lambda argv: _common.pin_threads(0))
    assert done.value.code == 2
    assert capsys.readouterr().err.strip().endswith("error: --threads must be at least 1, got 0")


@pytest.mark.parametrize("path", sorted(p for p in BENCHMARKS.glob("*.py") if not p.name.startswith("_")),
                         ids=lambda p: p.stem)
def test_every_benchmark_module_has_main_and_no_sys_path_tricks(path):
    source = path.read_text()
    tree = ast.parse(source)
    mains = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "main"]
    assert mains and [a.arg for a in mains[0].args.args] == ["argv"]
    assert "sys.path" not in source
    assert f"python -m benchmarks.{path.stem}" in source  # the docstring shows how it runs


def test_the_code_state_is_the_one_recorded_as_the_run_started(monkeypatch):
    monkeypatch.setattr(provenance, "_CODE_STATE", None)
    states = iter([("a" * 40, False), ("b" * 40, True)])
    monkeypatch.setattr(provenance, "git_state", lambda: next(states))
    provenance.started()
    record = provenance.provenance(["bench"])
    assert (record["commit"], record["dirty"]) == ("a" * 40, False)  # not the later state
