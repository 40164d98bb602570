"""``gazecorr bench`` reports every key docs/plugin.md names, as numbers, with its references.

Speed itself is not asserted here (timed tests fail on a busy machine); the targets are
checked by the benchmark and reported in its JSON.
"""

from __future__ import annotations

import json
import math

import pytest

from pupil_gazecorr import models

KEYS = ("correct_us_p50", "correct_us_p99", "onnx_us_p50", "batch_per_s", "onnx_batch_per_s",
        "pose_ms_p50", "correct_over_onnx_p50", "batch_over_onnx")


@pytest.mark.slow
def test_bench_writes_all_keys(tmp_path, capsys):
    # The bundled models ship with the package: their absence is a defect, not a skip.
    assert models.bundled_available("cornn", "invisible"), "no bundled CorNN: run " + models.BUNDLE_COMMAND
    from pupil_gazecorr.cli import main

    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    for k in KEYS:
        assert isinstance(res[k], (int, float)) and math.isfinite(res[k]) and res[k] > 0, k
    assert res["correct_over_onnx_p50"] == pytest.approx(res["correct_us_p50"] / res["onnx_us_p50"])
    assert {"correct_over_onnx_p50", "correct_us_p99", "batch_over_onnx",
            "pose_ms_p50"} <= set(res["meets_target"])
    assert res["per_sample_statuses"] == {"corrected": res["per_sample_n"]}
    # the wizard's kind of profile (error field, error model) and, where there is one, the
    # learned stage: each against bare onnxruntime, with its target
    assert res["field_over_onnx_p50"] == pytest.approx(res["field_us_p50"] / res["onnx_us_p50"])
    assert res["field_order"] >= 1 and "field_over_onnx_p50" in res["meets_target"]
    if res["learned_us_p50"] is not None:
        assert res["learned_over_onnx_p50"] > 0 and res["learned_over_own_onnx_p50"] > 0
        assert res["learned_random_over_own_onnx_p50"] == pytest.approx(
            res["learned_random_us_p50"] / res["learned_random_onnx_us_p50"])
    # timed on a gaze stream (fixations), and on pixels in random order, the worst case
    assert "fixations" in res["per_sample_order"]
    assert res["correct_random_over_onnx_p50"] == pytest.approx(
        res["correct_random_us_p50"] / res["correct_random_onnx_us_p50"])
    text = capsys.readouterr().out
    assert "ratio" in text and "random order" in text


def test_bench_on_a_given_model_without_pose(identity_path):
    from pupil_gazecorr.bench import bench_correct
    from pupil_gazecorr.core.device import device_spec

    res = bench_correct(identity_path, n_samples=200, batch=500, batch_repeats=2,
                        device=device_spec("invisible"))
    assert res["model"]["version"] == "test-1"
    assert res["per_sample_statuses"] == {"corrected": 200}
    assert res["field_us_p50"] > 0 and res["field_order"] >= 1
    assert res["batch_per_s"] > 0 and res["onnx_batch_per_s"] > 0
