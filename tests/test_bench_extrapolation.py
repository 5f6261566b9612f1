"""`redsdf bench extrapolation`: end to end with --quick on one mesh and on one robot, and its bad input."""

import json

import pytest

from redsdf.cli import main
from redsdf.evaluation.shells import SHELLS
from redsdf.provenance import FIELDS as PROVENANCE_FIELDS
from redsdf.training.models import MODELS

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


def run_quick(tmp_path, capsys, obj: str, minutes: str) -> tuple[dict, str, str]:
    """Run --quick on ``obj``; check the JSON document's shape and the files; returns (JSON, stderr, Markdown)."""
    code = main(["bench", "extrapolation", "--quick", "--objects", obj, "--minutes", minutes, "--threads", "1",
                 "--json", "--output-dir", str(tmp_path)])
    out = capsys.readouterr()
    assert code == 0, out.err
    results = json.loads(out.out)  # exactly one JSON document on stdout, progress on stderr
    assert json.loads((tmp_path / "extrapolation.json").read_text()) == results
    assert set(results) == {"provenance", obj} and set(results[obj]) == set(MODELS)
    assert set(results["provenance"]) == set(PROVENANCE_FIELDS) and results["provenance"]["torch_threads"] == 1
    for model, r in results[obj].items():
        assert set(r) == {*SHELLS, "train_seconds", "steps", "throughput_pps"}, model
        for shell in SHELLS:
            assert set(r[shell]) == {"n", "mae_mm", "p95_mm", "max_mm", "over_1cm_frac"} and r[shell]["n"] == 2000
        assert r["steps"] > 0 and 0 < r["train_seconds"] < 60 and r["throughput_pps"] > 0
    table = (tmp_path / "extrapolation.md").read_text()
    assert all(f"| {obj} | {model} |" in table for model in MODELS)
    assert (tmp_path / "extrapolation.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return results, out.err, table


def test_quick_benchmark_writes_json_markdown_and_plot(tmp_path, capsys):
    results, err, _ = run_quick(tmp_path, capsys, "table", "0.02")
    assert "[extrapolation] table: training deepsdf" in err
    assert results["table"]["redsdf"]["beyond"]["over_1cm_frac"] == 0.0  # the box prior never overestimates


def test_quick_benchmark_on_a_robot_uses_held_out_configurations(tmp_path, capsys):
    _, err, table = run_quick(tmp_path, capsys, "panda", "0.1")
    assert "panda: sampling 2000 exactly labelled test points per shell on 10 held-out configurations" in err
    assert "Robots: training configurations panda 40; test points on 10 held-out configurations" in table


@pytest.mark.parametrize("argv, message", [
    (["--objects", ","], "--objects is empty"),
    (["--objects", "table,sofa"], "unknown object 'sofa': choose from table, shelf, panda, human"),
    (["--minutes", "0"], "--minutes must be positive"),
])
def test_bad_input_fails_with_one_line_before_any_work(tmp_path, capsys, argv, message):
    code = main(["bench", "extrapolation", "--output-dir", str(tmp_path), *argv])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and message in err
    assert list(tmp_path.iterdir()) == []


def test_a_file_as_output_folder_is_refused_and_a_missing_one_is_made_only_for_results(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    assert main(["bench", "extrapolation", "--quick", "--output-dir", str(tmp_path / "file")]) == 2
    assert "is a file" in capsys.readouterr().err
    assert main(["bench", "extrapolation", "--minutes", "0", "--output-dir", str(tmp_path / "new")]) == 2
    assert not (tmp_path / "new").exists()
