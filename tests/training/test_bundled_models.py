"""The bundled default models: present, small, contract-valid, honest about their data."""

from __future__ import annotations

import pytest

from pupil_gazecorr.models import BUNDLED_DIR, OnnxModel
from pupil_gazecorr.models import contract as mc


@pytest.mark.parametrize("folder", ["", "physics"])
@pytest.mark.parametrize("kind", mc.KINDS)
def test_bundled_model_is_small_valid_and_says_it_is_simulated(kind, folder):
    path = BUNDLED_DIR / folder / f"{kind}.onnx"
    assert path.is_file(), "run `gazecorr-train bundle` to produce the bundled models"
    assert path.stat().st_size < 5_000_000
    m = OnnxModel(path, kind=kind)
    assert m.trained_on["source"] == "simulated"
    assert m.trained_on["protocol"] == "robot-grid"
    assert len(m.trained_on["dataset_sha256"]) == 64
    card = m.card
    assert card["trained_on"]["source"] == "simulated"
    md = (BUNDLED_DIR / folder / f"{kind}.card.md").read_text()
    assert "simulated" in md.lower()


@pytest.mark.parametrize("kind", mc.KINDS)
def test_bundled_net_card_states_its_evaluation(kind):
    m = OnnxModel(BUNDLED_DIR / f"{kind}.onnx", kind=kind)
    ev = m.card["evaluation"]
    assert ev["mean_error_deg"] < ev["baseline_mean_error_deg"]
    assert "test fixations" in ev["what"] and "simulated" in ev["what"]
    assert "SIMULATED DATA ONLY" in m.card["summary"]
