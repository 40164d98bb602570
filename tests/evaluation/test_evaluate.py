"""``gazecorr evaluate``: the split, the JSON keys, figures, the oracle, the method registry."""

from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest

from pupil_gazecorr.cli import main
from pupil_gazecorr.core.dataset import Dataset, read_dataset, read_truth
from pupil_gazecorr.core.errors import GazeCorrError
from pupil_gazecorr.core.geometry import angular_error_deg, to_angular
from pupil_gazecorr.evaluation import (
    METHODS,
    EvalContext,
    calibration_mask,
    discover_methods,
    evaluate,
    format_table,
    register_method,
    registry,
)
from pupil_gazecorr.evaluation.methods.oracle import oracle_targets
from pupil_gazecorr.sim.model import DeviceModel
from pupil_gazecorr.sim.protocols import default_cohort, desk_grid


def test_the_split_is_a_3x3_subset_per_distance_45_per_wearer(paper_dir):
    fx = read_dataset(paper_dir / "desk").fixations
    mask = calibration_mask(fx)
    assert mask.sum() == 20 * 45
    per = fx[mask].groupby(["wearer", "distance_mm"]).size()
    assert per.eq(9).all() and len(per) == 100
    picked = fx[mask][["target_col", "target_row"]].drop_duplicates()
    assert set(picked["target_col"]) == {0, 4, 9} and set(picked["target_row"]) == {0, 4, 7}


def test_the_split_without_grid_columns_still_takes_nine_per_distance(paper_dir):
    fx = read_dataset(paper_dir / "desk").fixations.drop(columns=["target_col", "target_row"])
    mask = calibration_mask(fx)
    per = fx[mask].groupby(["wearer", "distance_mm"]).size()
    assert len(per) == 100 and per.between(9, 12).all()     # ties on the centre line allowed


def test_cli_writes_the_pinned_json_keys_and_figures(paper_dir, tmp_path, artifacts, capsys):
    out = tmp_path / "eval.json"
    rc = main(["evaluate", str(paper_dir), "--json", str(out), "--figures", str(artifacts),
               "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "baseline" in text and "oracle" in text and "7100 test fixations" in text
    res = json.loads(out.read_text())
    assert res["n_fixations"] == 7100 and res["data"] == "simulated"
    assert res["split"]["n_calibration"] == 900 and "columns [0, 4, 9]" in res["split"]["calibration"]
    for name in ("baseline", "corpara", "oracle"):
        m = res["methods"][name]
        assert {"mean_deg", "sd_deg", "per_distance", "per_wearer"} <= set(m)
        assert set(m["per_distance"]) == {"500", "650", "800", "1000", "1300"}
        assert len(m["per_wearer"]) == 20 and m["per_wearer"]["w01"]["n"] == 355
    for png in ("methods.png", "per_wearer.png", "per_distance.png"):
        data = (artifacts / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_the_oracle_is_exact_without_noise_even_with_every_effect_on():
    effects = {"eye_position": [8.0, -4.0, 6.0], "implicit_depth": [1400.0],
               "angular_gain": [0.96], "intrinsics": [15.0, -12.0, 0.02], "drift": [0.1, -0.07]}
    cohort = default_cohort(1, noise_deg=0.0)[:4]
    cohort = [w.replace(noise_deg=0.0) for w in cohort]
    fx, meta, truth = desk_grid(cohort, seed=1, effects=effects, device=DeviceModel.for_device("invisible"))
    ds = Dataset(None, fx, meta)
    err = angular_error_deg(to_angular(oracle_targets(ds, truth)), ds.target_angular())
    assert err.max() < 1e-6
    # …while the nominal model is far off.
    assert angular_error_deg(ds.gaze_angular(), ds.target_angular()).mean() > 1.0


def test_methods_without_what_they_need_are_skipped_with_the_reason(paper_dir):
    desk = read_dataset(paper_dir / "desk")
    res = evaluate(desk, ["baseline", "oracle", "baseline_wearer"], EvalContext())
    assert "training wearer" in res["skipped"]["baseline"]
    assert "truth" in res["skipped"]["oracle"]
    assert list(res["methods"]) == ["baseline_wearer"]
    assert res["data"] == "simulated"      # no truth given, but the provenance says simulated


def test_the_training_wearer_is_found_beside_the_desk_folder_as_the_docs_call_it(paper_dir,
                                                                                tmp_path):
    """``gazecorr evaluate DIR/desk`` (the documented call) finds ``DIR/robot`` as
    ``gazecorr evaluate DIR`` does; a dataset folder with no robot/ beside it has none, and
    the robot data evaluated on their own are not their own training data."""
    import shutil

    from pupil_gazecorr.evaluation import resolve_datasets

    for given in (paper_dir, paper_dir / "desk"):
        test, train, truth = resolve_datasets(given)
        assert test.path == paper_dir / "desk" and truth is not None
        assert train is not None and train.path == paper_dir / "robot"
    assert resolve_datasets(paper_dir / "robot")[1] is None
    alone = shutil.copytree(paper_dir / "desk", tmp_path / "desk")
    assert resolve_datasets(alone)[1] is None
    assert resolve_datasets(alone, train=paper_dir / "robot")[1].path == paper_dir / "robot"
    (tmp_path / "robot").mkdir()              # a robot/ beside it that holds no dataset
    assert resolve_datasets(alone)[1] is None
    # the report says where the training wearer came from
    out = tmp_path / "r.json"
    assert main(["evaluate", str(paper_dir / "desk"), "--methods", "baseline", "--json", str(out),
                 "--no-progress"]) == 0
    assert json.loads(out.read_text())["train"] == str(paper_dir / "robot")


@pytest.mark.parametrize("provenance,label", [
    ({"source": "simulated"}, "simulated"),
    ({"source": "simulated robot"}, "simulated"),   # the collector on the simulated UR5e
    ({"source": "robot"}, "measured"),
    ({"source": "unknown"}, "unknown"),
    (None, "unknown"),                              # no provenance: never guessed "measured"
])
def test_the_data_label_comes_from_the_provenance(paper_dir, provenance, label):
    desk = read_dataset(paper_dir / "desk")
    meta = {k: v for k, v in desk.meta.items() if k != "provenance"}
    if provenance is not None:
        meta["provenance"] = provenance
    ds = Dataset(desk.path, desk.fixations, meta)
    res = evaluate(ds, ["baseline_wearer"], EvalContext())
    assert res["data"] == label
    assert f"({label} data)" in format_table(res)


def test_ground_truth_implies_simulated_data_whatever_the_meta_says(paper_dir):
    desk = read_dataset(paper_dir / "desk")
    ds = Dataset(desk.path, desk.fixations, {k: v for k, v in desk.meta.items()
                                             if k != "provenance"})
    res = evaluate(ds, ["baseline_wearer"], EvalContext(truth=read_truth(paper_dir / "desk")))
    assert res["data"] == "simulated"


class FakeEntryPoint:
    """An entry point of the methods' group whose ``load`` raises ``exc``."""

    def __init__(self, name, exc):
        self.name, self._exc = name, exc

    def load(self):
        raise self._exc


def _with_entry_point(monkeypatch, ep) -> None:
    real = registry.entry_points

    def fake(group):
        return [*real(group=group), ep] if group == registry.ENTRY_POINT_GROUP else real(group=group)
    monkeypatch.setattr(registry, "entry_points", fake)


def test_every_method_comes_through_the_entry_point_group():
    notes = discover_methods(refresh=True)
    assert {"baseline", "corpara", "baseline_wearer", "corpara_wearer", "oracle", "cornn",
            "cornn+calnn"} <= set(METHODS)
    assert list(METHODS)[:5] == ["baseline", "corpara", "baseline_wearer", "corpara_wearer",
                                 "oracle"]   # the paper's references first in every table
    assert notes[0].startswith("methods: baseline, corpara")


def test_a_method_needing_a_package_that_is_not_installed_is_a_skip_note(monkeypatch):
    _with_entry_point(monkeypatch, FakeEntryPoint("needs_torch", ModuleNotFoundError(
        "No module named 'torch'", name="torch")))
    notes = discover_methods(refresh=True)
    assert any("needs_torch: skipped (torch is not installed)" in n for n in notes)
    assert "needs_torch" not in METHODS


@pytest.mark.parametrize("exc", [
    ModuleNotFoundError("No module named 'pupil_gazecorr.gone'", name="pupil_gazecorr.gone"),
    ImportError("cannot import name 'x' from 'pupil_gazecorr.models'"),
    RuntimeError("bug at import time"),
])
def test_a_broken_method_module_is_an_error_not_a_skip(monkeypatch, exc):
    _with_entry_point(monkeypatch, FakeEntryPoint("broken", exc))
    with pytest.raises(type(exc), match=str(exc.args[0])[:12]):
        discover_methods(refresh=True)


def test_other_areas_add_methods_by_module_function(paper_dir, tmp_path, monkeypatch, capsys):
    (tmp_path / "my_methods.py").write_text(textwrap.dedent("""
        import numpy as np

        def perfect(calib, test):
            return test.target_angular()[:, :2]

        def shifted(calib, test, context=None):
            assert context is not None and context.train is not None
            return test.target_angular()[:, :2] + np.radians(1.0)
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "r.json"
    assert main(["evaluate", str(paper_dir), "--methods", "perfect,shift",
                 "--method", "my_methods:perfect", "--method", "shift=my_methods:shifted",
                 "--json", str(out), "--no-progress"]) == 0
    res = json.loads(out.read_text())
    assert res["methods"]["perfect"]["mean_deg"] == pytest.approx(0.0, abs=1e-9)
    assert res["methods"]["shift"]["mean_deg"] == pytest.approx(np.sqrt(2.0), abs=1e-9)
    # for that run only: the next run in this process neither lists nor evaluates them
    assert "perfect" not in METHODS and "shift" not in METHODS
    assert main(["evaluate", str(paper_dir), "--methods", "perfect", "--no-progress"]) == 2
    assert "unknown method" in capsys.readouterr().err


def test_a_method_returning_the_wrong_shape_is_an_error(paper_dir):
    desk = read_dataset(paper_dir / "desk")
    register_method("broken", lambda calib, test: np.zeros((3, 2)))
    try:
        with pytest.raises(GazeCorrError, match=r"shape \(3, 2\), expected \(355, 2\)"):
            evaluate(desk, ["broken"], EvalContext(truth=read_truth(paper_dir / "desk")))
    finally:
        METHODS.pop("broken")


def test_unknown_method_names_are_refused(paper_dir, capsys):
    assert main(["evaluate", str(paper_dir), "--methods", "nope", "--no-progress"]) == 2
    assert "unknown method(s) nope" in capsys.readouterr().err
