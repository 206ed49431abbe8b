"""The learning-curve artefact: the CSV holds one row per history record with the training and
evaluation win rates, the figure is written, and a directory without history is refused by name."""

import csv
import json

import pytest

from experiments import learning_curve as lc


def _run_dir(tmp_path):
    history = [
        {"update": 1, "step": 1024, "win_rate/passiveAI": 0.25, "losses/loss": 0.1},
        {"update": 2, "step": 2048, "win_rate/passiveAI": 0.5, "eval/passiveAI": 0.4,
         "win_rate/workerRushAI": 0.0},
    ]
    (tmp_path / "history.json").write_text(json.dumps(history))
    (tmp_path / "final_eval.json").write_text(json.dumps(
        {"passiveAI": {"wins": 9, "draws": 1, "losses": 0, "games": 10}}))
    return tmp_path


def test_csv_and_figures(tmp_path):
    run = _run_dir(tmp_path)
    paths = lc.write_curve(run, tmp_path / "out" / "curve")
    assert [p.suffix for p in paths] == [".csv", ".png", ".pdf"]
    assert all(p.stat().st_size > 0 for p in paths)
    rows = list(csv.reader(paths[0].open()))
    assert rows[0] == ["step", "eval/passiveAI", "win_rate/passiveAI", "win_rate/workerRushAI"]
    assert rows[1] == ["1024", "", "0.25", ""]
    assert rows[2] == ["2048", "0.4", "0.5", "0.0"]


def test_missing_or_corrupt_history_is_refused(tmp_path):
    with pytest.raises(lc.RunDirError, match="history.json: no such file"):
        lc.read_run(tmp_path)
    (tmp_path / "history.json").write_text("{not json")
    with pytest.raises(lc.RunDirError, match="not valid JSON"):
        lc.read_run(tmp_path)
    assert lc.main([str(tmp_path)]) == 2
