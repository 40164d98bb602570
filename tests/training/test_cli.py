"""``gazecorr-train``: one command from a dataset folder to carded models; clear errors."""

from __future__ import annotations

import json

import pytest

from pupil_gazecorr.core.dataset import write_dataset
from pupil_gazecorr.models import OnnxModel
from training.cli import main


def test_presets_are_listed_with_their_files(capsys):
    assert main(["presets"]) == 0
    out = capsys.readouterr().out
    assert "paper" in out and "20 x 500" in out and "cpu.json" in out


def test_a_missing_dataset_is_one_line_and_exit_2(tmp_path, capsys):
    assert main(["train", str(tmp_path / "nope"), "--out", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err
    assert "error:" in err and "nope" in err and len(err.strip().splitlines()) == 1


def test_a_bad_preset_is_one_line_and_exit_2(tmp_path, capsys, robot_small):
    ds, _ = robot_small
    write_dataset(tmp_path / "robot", ds.fixations, ds.meta)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"base": "cpu", "unitz": 3}))
    assert main(["train", str(tmp_path / "robot"), "--out", str(tmp_path / "m"),
                 "--preset", str(bad)]) == 2
    assert "'unitz'" in capsys.readouterr().err


@pytest.mark.slow
def test_train_goes_from_a_dataset_folder_to_parity_checked_carded_models(tmp_path, robot_small,
                                                                         desk_few):
    ds, _ = robot_small
    write_dataset(tmp_path / "robot", ds.fixations, ds.meta)
    desk, truth = desk_few
    write_dataset(tmp_path / "desk", desk.fixations, desk.meta, truth=truth)
    preset = tmp_path / "tiny.json"
    preset.write_text(json.dumps({"base": "cpu", "name": "tiny", "layers": 2, "units": 16,
                                  "augment_count": 4, "samples_per_epoch": 0, "epochs": 2,
                                  "max_minutes": 0.0}))
    rc = main(["train", str(tmp_path / "robot"), "--out", str(tmp_path / "models"),
               "--test", str(tmp_path / "desk"), "--preset", str(preset),
               "--run", str(tmp_path / "run"), "--no-progress"])
    assert rc == 0
    for kind in ("cornn", "calnn"):
        m = OnnxModel(tmp_path / "models" / f"{kind}.onnx", kind=kind)
        card = m.card
        assert card["export"]["parity_max_abs_rad"] <= 1e-5
        assert card["trained_on"]["dataset_path"].endswith("robot")
        assert card["evaluation"]["n_fixations"] > 0
    assert (tmp_path / "run" / "evaluation.json").is_file()
    assert (tmp_path / "run" / "summary.json").is_file()
