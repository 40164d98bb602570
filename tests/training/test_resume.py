"""Training is deterministic and resumes after an interruption to the same weights."""

from __future__ import annotations

import json

import pytest
import torch

from pupil_gazecorr.core.errors import GazeCorrError
from training.train import build_data, load_trained, train_model


@pytest.fixture(scope="module")
def data(robot_small):
    from training.config import load_config

    cfg = load_config("cpu", layers=2, units=16, augment_count=4, samples_per_epoch=0,
                      batch_size=1024, epochs=4, patience=100, max_minutes=0.0, threads=1,
                      dropout=0.1)
    return cfg, build_data(robot_small[0], cfg)


def _weights(model):
    return torch.cat([p.detach().flatten() for p in model.parameters()])


def test_interrupted_then_resumed_equals_uninterrupted(data, tmp_path):
    cfg, d = data
    full = train_model(cfg, "cornn", d, tmp_path / "a", progress=False)
    part = train_model(cfg, "cornn", d, tmp_path / "b", progress=False, stop_after_epochs=2)
    assert part.metrics["stopped"] == "on request"
    assert json.loads((tmp_path / "b" / "cornn" / "metrics.json").read_text())["history"][-1][
        "epoch"] == 2
    resumed = train_model(cfg, "cornn", d, tmp_path / "b", progress=False, resume=True)
    assert resumed.metrics["epochs_run"] == 4
    assert torch.equal(_weights(full.model), _weights(resumed.model))
    # the run folder holds what a maintainer needs
    for name in ("config.json", "data.json"):
        assert (tmp_path / "b" / name).is_file()
    for name in ("checkpoint.pt", "best.pt", "metrics.json", "train.log", "result.json"):
        assert (tmp_path / "b" / "cornn" / name).is_file()
    assert "resumed at epoch 2" in (tmp_path / "b" / "cornn" / "train.log").read_text()
    assert torch.equal(_weights(load_trained(tmp_path / "b", "cornn")), _weights(full.model))


def test_resume_refuses_a_checkpoint_of_another_configuration(data, tmp_path):
    cfg, d = data
    train_model(cfg, "cornn", d, tmp_path, progress=False, stop_after_epochs=1)
    with pytest.raises(GazeCorrError, match="another configuration"):
        train_model(cfg.replace(units=8), "cornn", d, tmp_path, progress=False, resume=True)


def test_cuda_without_a_gpu_is_a_clear_error(data, tmp_path):
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    cfg, d = data
    with pytest.raises(GazeCorrError, match="no CUDA"):
        train_model(cfg, "cornn", d, tmp_path, device="cuda", progress=False)


def test_resuming_a_finished_run_trains_no_further(data, tmp_path):
    cfg, d = data
    cfg = cfg.replace(patience=1, epochs=50)
    first = train_model(cfg, "cornn", d, tmp_path, progress=False)
    assert first.metrics["stopped"] in ("early stopping", "epochs")
    again = train_model(cfg, "cornn", d, tmp_path, progress=False, resume=True)
    assert again.metrics["epochs_run"] == first.metrics["epochs_run"]
    assert again.metrics["stopped"] == first.metrics["stopped"]
    assert torch.equal(_weights(first.model), _weights(again.model))
