"""``gazecorr-train ablate``: rows retrain CorNN, report % change against the reference."""

from __future__ import annotations

import json

import pytest

from training.ablate import format_ablation, run_ablations
from training.config import load_config


def test_ablation_rows_report_percent_change_beside_the_papers_sign(robot_small, desk_few,
                                                                    tmp_path):
    tiny = load_config("cpu", layers=2, units=16, augment_count=4, samples_per_epoch=0,
                       batch_size=1024, epochs=2, patience=100, max_minutes=0.0, threads=1)
    rep = run_ablations(out=tmp_path, only=["no residual"], progress=False,
                        robot=robot_small[0], desk=desk_few, reference=tiny, log=lambda *_: None)
    rows = rep["rows"]
    assert set(rows) == {"reference", "reference, seed 1", "no residual"}
    assert rows["reference"]["percent_vs_reference"] == 0.0
    # every row names the net it actually trained (here the tiny 2 x 16), and the paper's
    assert {r["net"] for r in rows.values()} == {"2 x 16"}
    assert {r["paper_net"] for r in rows.values()} == {"20 x 500"}
    r = rows["no residual"]
    assert r["residual"] is False
    ref = rows["reference"]["mean_deg"]
    assert abs(r["percent_vs_reference"] - 100 * (r["mean_deg"] / ref - 1)) < 1e-9
    assert json.loads((tmp_path / "ablation.json").read_text())["rows"].keys() == rows.keys()
    text = format_ablation(rep)
    assert "no residual" in text and "worse" in text
    assert "2 x 16" in text and "net used" in text


def test_size_rows_name_the_scaled_net_beside_the_papers():
    from training.ablate import label_nets, reference_config, rows

    table = rows(reference_config("small"), "small")
    assert table["20 x 300"][1].units == 60 and table["reference"][1].units == 100
    old = {"scale": "small", "rows": {   # a report written before rows named their nets
        "reference (20 x 500)": {"layers": 20, "units": 100},
        "20 x 300": {"layers": 20, "units": 60}}}
    rep = label_nets(old)
    assert rep["rows"]["reference"]["net"] == "20 x 100"
    assert rep["rows"]["reference"]["paper_net"] == "20 x 500"
    assert rep["rows"]["20 x 300"] == {"layers": 20, "units": 60, "net": "20 x 60",
                                       "paper_net": "20 x 300"}


def test_wearer_ablation_rows_get_a_seed_se_and_a_killed_run_resumes(tmp_path, monkeypatch):
    import dataclasses
    import math

    import training.wearer_net as wn
    from pupil_gazecorr.correction.prior import default_prior
    from training.ablate import run_wearer_ablations
    from training.cohorts import CohortSpec

    spec = CohortSpec("ablate-test", "invisible", eye_sd_mm=(6.0, 3.0, 3.0))
    tiny = load_config("wearer", layers=2, units=16, augment_count=1, samples_per_epoch=5000,
                       batch_size=1024, epochs=1, patience=100, max_minutes=0.0, threads=1)
    args = dict(grid="desk", n_wearers=4, n_test_wearers=2, only=["no residual"], seeds=2,
                reference=tiny, log=lambda *_: None)
    rep = run_wearer_ablations(spec, default_prior("invisible"), out=tmp_path, **args)
    rows = rep["rows"]
    # with seeds, every row has its own: no separate second-seed row
    assert set(rows) == {"reference", "no residual"}
    for r in rows.values():
        assert r["seeds"] == [tiny.seed, tiny.seed + 1]
        assert r["mean_deg"] == sum(r["mean_deg_per_seed"]) / 2
    spread = rep["seed_spread"]
    assert spread["seeds_per_row"] == 2 and spread["typical_relative_sd"] > 0
    r, ref = rows["no residual"], rows["reference"]
    for row in (r, ref):    # the seeds' own relative SD
        p = row["mean_deg_per_seed"]
        assert row["relative_sd"] == pytest.approx(abs(p[0] - p[1]) / math.sqrt(2) / (sum(p) / 2))
    # each floored at the typical one: of two rows, the root of their mean relative variance
    typical = math.sqrt((r["relative_sd"] ** 2 + ref["relative_sd"] ** 2) / 2)
    assert spread["typical_relative_sd"] == pytest.approx(typical)
    cvs = [max(c, typical) for c in (r["relative_sd"], ref["relative_sd"])]
    ratio = r["mean_deg"] / ref["mean_deg"]
    assert r["percent_se"] == pytest.approx(100 * ratio * math.sqrt((cvs[0] ** 2 + cvs[1] ** 2) / 2))
    assert r["beyond_seed_noise"] == (abs(r["percent_vs_reference"]) > 2 * r["percent_se"])
    assert "percent_se" not in rows["reference"]
    assert "± SE" in format_ablation(rep) and "seeds per row" in format_ablation(rep)
    # a rerun reads every (row, seed) back: nothing is trained again, the report is the same
    done = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.glob("*/seed_*.json"))
    assert done == ["no_residual/seed_0.json", "no_residual/seed_1.json",
                    "reference/seed_0.json", "reference/seed_1.json"]
    trained = []
    real = wn.train_wearer_net

    def counting(*a, **k):
        trained.append(a[2].seed)
        return real(*a, **k)

    monkeypatch.setattr(wn, "train_wearer_net", counting)
    again = run_wearer_ablations(spec, default_prior("invisible"), out=tmp_path, **args)
    assert trained == [] and again["rows"] == rows
    # a run killed mid-write leaves a broken file: that one (row, seed) alone is trained again
    (tmp_path / "no_residual" / "seed_1.json").write_text('{"mean_deg": ')
    third = run_wearer_ablations(spec, default_prior("invisible"), out=tmp_path, **args)
    assert trained == [tiny.seed + 1] and set(third["rows"]) == set(rows)
    # another configuration is not mistaken for a finished one: another net, another
    # cohort under the same name (other spreads), another prior
    other = dict(args, reference=tiny.replace(units=8))
    trained.clear()
    run_wearer_ablations(spec, default_prior("invisible"), out=tmp_path, **other)
    assert len(trained) == 4
    for sp, pr in ((spec.replace(eye_sd_mm=(9.0, 3.0, 3.0)), default_prior("invisible")),
                   (spec, dataclasses.replace(default_prior("invisible"), gain_sd=0.05))):
        trained.clear()
        run_wearer_ablations(sp, pr, out=tmp_path, **args)
        assert len(trained) == 4


def test_a_wearer_ablation_whose_training_diverges_fails_and_keeps_what_finished(tmp_path,
                                                                                monkeypatch):
    import math

    import training.wearer_net as wn
    from pupil_gazecorr.core.errors import ModelError
    from pupil_gazecorr.correction.prior import default_prior
    from training.ablate import run_wearer_ablations
    from training.cohorts import CohortSpec

    spec = CohortSpec("ablate-nan", "invisible", eye_sd_mm=(6.0, 3.0, 3.0))
    tiny = load_config("wearer", layers=2, units=16, augment_count=1, samples_per_epoch=5000,
                       batch_size=1024, epochs=1, patience=100, max_minutes=0.0, threads=1)
    real = wn.train_wearer_net

    def diverging(*a, **k):   # the second seed's net comes out NaN
        s = real(*a, **k)
        if a[2].seed == tiny.seed + 1:
            s["evaluation"]["heldout_wearers"]["learned_mean_deg"] = math.nan
        return s

    monkeypatch.setattr(wn, "train_wearer_net", diverging)
    with pytest.raises(ModelError, match=r"'reference', seed 1: .* nan .* resumes"):
        run_wearer_ablations(spec, default_prior("invisible"), out=tmp_path, grid="desk",
                             n_wearers=4, n_test_wearers=2, only=["no residual"], seeds=2,
                             reference=tiny, log=lambda *_: None)
    # the finished seed is kept for the rerun; nothing stands for the diverged one, no report
    assert (tmp_path / "reference" / "seed_0.json").is_file()
    assert not (tmp_path / "reference" / "seed_1.json").exists()
    assert not (tmp_path / "ablation.json").exists()
