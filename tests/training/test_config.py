"""Presets are JSON files a maintainer can copy and edit; mistakes are named."""

from __future__ import annotations

import json

import pytest

from pupil_gazecorr.core.errors import FormatError
from training.config import load_config, preset_names


def test_the_paper_preset_is_the_papers_configuration():
    cfg = load_config("paper")
    assert (cfg.layers, cfg.units, cfg.activation, cfg.dropout) == (20, 500, "leaky_relu", 0.3)
    assert (cfg.residual, cfg.loss, cfg.batch_size, cfg.epochs) == (True, "mse", 100_000, 3000)
    assert (cfg.augment_count, cfg.augment_max_deg) == (201, 60.0)


def test_presets_include_paper_and_cpu():
    assert {"paper", "cpu"} <= set(preset_names())


def test_a_copied_preset_can_inherit_and_override(tmp_path):
    p = tmp_path / "mine.json"
    p.write_text(json.dumps({"base": "cpu", "units": 64, "name": "mine"}))
    cfg = load_config(p)
    assert cfg.units == 64 and cfg.layers == load_config("cpu").layers


def test_a_typo_in_a_preset_is_an_error_naming_the_file_and_key(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text(json.dumps({"base": "cpu", "layres": 3}))
    with pytest.raises(FormatError, match=r"bad\.json.*'layres'"):
        load_config(p)


def test_a_wrong_value_is_an_error(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text(json.dumps({"loss": "huber"}))
    with pytest.raises(FormatError, match="loss must be one of"):
        load_config(p)
