"""Models: the metadata contract is enforced on open, with a clear ModelError."""

from __future__ import annotations

import gc
import re
import struct

import numpy as np
import pytest

from pupil_gazecorr import models
from pupil_gazecorr.core.device import device_spec
from pupil_gazecorr.core.errors import ModelError
from pupil_gazecorr.models import OnnxModel, load_bundled, load_model
from pupil_gazecorr.models import contract as mc


def test_a_contract_honouring_model_loads_and_runs(identity_path):
    m = OnnxModel(identity_path, kind="cornn")
    x = np.array([[0.0, 0.0, -1.0, 0.1, -0.2, 500.0], [0.1, 0.2, -0.97, 0.3, 0.0, 1234.5]])
    y = m(x)
    assert y.dtype == np.float64 and y.shape == (2, 3)
    np.testing.assert_allclose(y, x[:, 3:], rtol=1e-6)
    assert m.run_one(tuple(x[1])) == pytest.approx(list(x[1, 3:]), rel=1e-6)
    # one sample, as the per-sample path calls it: Python floats in, the batch path's out
    one = m.run_one([float(v) for v in x[0]])
    assert all(type(v) is float for v in one) and list(one) == m(x[:1])[0].tolist()
    with pytest.raises(struct.error):     # a row of another width never reaches the model
        m.run_one((0.0,) * 5)
    assert m.card["sha256"] == m.sha256 and m.card["trained_on"]["source"] == "analytic"
    assert m.identity()["version"] == "test-1"
    assert m(np.zeros((0, 6))).shape == (0, 3)
    with pytest.raises(ValueError, match=r"\(N, 6\)"):
        m(np.zeros((3, 5)))


def test_a_runner_with_a_fixed_tail_takes_the_leading_inputs_and_keeps_its_own_buffers(
        identity_path):
    # the identity model returns inputs 3–5, so the packed-once tail (the distance here)
    # comes back out: it is in the buffer without being passed again
    m = OnnxModel(identity_path, kind="cornn")
    near, far = m.one_runner((500.0,)), m.one_runner((1234.5,))
    for _ in range(3):     # interleaved: neither overwrites the other's fixed input
        assert near(0.0, 0.0, -1.0, 0.1, -0.2) == pytest.approx((0.1, -0.2, 500.0), rel=1e-6)
        assert far(0.0, 0.0, -1.0, 0.3, 0.0) == pytest.approx((0.3, 0.0, 1234.5), rel=1e-6)
        assert m.run_one((0.0, 0.0, -1.0, 0.2, 0.1, 800.0)) == pytest.approx((0.2, 0.1, 800.0),
                                                                             rel=1e-6)
    with pytest.raises(struct.error):      # the tail's inputs are not passed twice
        near(0.0, 0.0, -1.0, 0.1, -0.2, 500.0)
    with pytest.raises(ValueError, match="no per-sample input"):
        m.one_runner((1.0,) * 6)
    del m, far     # the runner keeps its buffers and session alive on its own
    gc.collect()
    assert near(0.0, 0.0, -1.0, 0.1, -0.2) == pytest.approx((0.1, -0.2, 500.0), rel=1e-6)


def test_the_direct_binding_call_computes_what_onnxruntimes_public_call_does(identity_path):
    from pupil_gazecorr.models import loading

    class PublicOnly:      # an onnxruntime without the compiled session's attribute
        def __init__(self, session):
            self.inner = session

        def run_with_iobinding(self, binding):
            self.calls = getattr(self, "calls", 0) + 1
            return self.inner.run_with_iobinding(binding)

    m = OnnxModel(identity_path, kind="cornn")
    x = np.array([0.1, 0.2, -0.97, 0.3, -0.1, 700.0], np.float32).reshape(1, 6)
    out = np.zeros((1, 3), np.float32)
    import onnxruntime as ort
    binding = m.session.io_binding()
    binding.bind_cpu_input(mc.INPUT_NAME, x)
    binding.bind_ortvalue_output(mc.OUTPUT_NAME, ort.OrtValue.ortvalue_from_numpy(out))
    loading._binding_runner(m.session, binding)()
    direct = out.copy()
    out[:] = 0.0
    public = PublicOnly(m.session)
    loading._binding_runner(public, binding)()
    assert public.calls == 1     # the fallback went through the public method
    np.testing.assert_array_equal(out, direct)
    np.testing.assert_allclose(direct[0], x[0, 3:], rtol=1e-6)


def test_threads_sharing_a_model_each_get_their_own_samples_answer(identity_path):
    import threading

    m = OnnxModel(identity_path, kind="cornn")
    wrong: list[tuple] = []

    def worker(k: int) -> None:
        for i in range(300):
            th = 0.001 * (k * 1000 + i)
            got = m.run_one((0.0, 0.0, -1.0, th, -th, 600.0 + k))
            if got != pytest.approx((th, -th, 600.0 + k), rel=1e-5):
                wrong.append((k, i, got))

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not wrong


def test_sessions_are_single_threaded_and_sequential(identity_path):
    opts = OnnxModel(identity_path).session.get_session_options()
    assert opts.intra_op_num_threads == 1 and opts.inter_op_num_threads == 1
    assert str(opts.execution_mode).endswith("ORT_SEQUENTIAL")


def test_a_sidecar_card_is_read(tmp_path, graphs):
    path = graphs.save(graphs.identity_model(), tmp_path / "m.onnx")
    (tmp_path / "m.card.json").write_text('{"evaluation": {"residual_sd_deg": 0.61}, "notes": "x"}')
    m = OnnxModel(path)
    assert m.residual_sd_deg() == pytest.approx(0.61) and m.card["notes"] == "x"
    (tmp_path / "m.card.json").write_text("{broken")
    with pytest.raises(ModelError, match="m.card.json"):
        _ = OnnxModel(path).card


@pytest.fixture
def g(graphs):
    return graphs


@pytest.mark.parametrize("overrides, message", [
    ({mc.META_KIND: None}, "lacks gazecorr.kind"),
    ({mc.META_TRAINED_ON: None}, "lacks gazecorr.trained_on"),
    ({mc.META_CONTRACT: "3"}, "gazecorr.contract is '3'"),
    ({mc.META_GEOMETRY: None}, "needs metadata gazecorr.geometry"),
    ({mc.META_GEOMETRY: '{"device": "invisible", "eye_mm": [1, 2], "z0_mm": 2000}'},
     "eye_mm must be three finite numbers"),
    ({mc.META_GEOMETRY: '{"device": "invisible", "eye_mm": [1, 2, 3], "z0_mm": -1}'},
     "z0_mm must be a positive number"),
    ({mc.META_GEOMETRY: '{"device": "invisible", "eye_mm": [1e30, 2, 3], "z0_mm": 2000}'},
     "eye_mm must be three finite numbers"),
    ({mc.META_GEOMETRY: '{"device": "invisible", "eye_mm": [1, 2, 3], "z0_mm": 1e30}'},
     "z0_mm must be a positive number"),
    ({mc.META_INPUT_ORDER: "theta,phi,d,n_x,n_y,n_z"}, "input_order"),
    ({mc.META_OUTPUT_ORDER: "d,theta,phi"}, "output_order"),
    ({mc.META_UNITS: "deg,deg,m"}, "units"),
    ({mc.META_KIND: "bignet"}, "expected one of"),
    ({mc.META_TRAINED_ON: "robot data"}, "not valid JSON"),
    ({mc.META_TRAINED_ON: '{"device": "x"}'}, "'source'"),
])
def test_metadata_violations_are_refused(tmp_path, g, overrides, message):
    path = g.save(g.identity_model(g.contract_meta(**overrides)), tmp_path / "bad.onnx")
    with pytest.raises(ModelError, match=message) as info:
        OnnxModel(path)
    assert "bad.onnx" in str(info.value)


@pytest.mark.parametrize("kwargs, message", [
    ({"in_name": "x"}, "one input named 'input'"),
    ({"out_name": "y"}, "one output named 'output'"),
    ({"in_w": 5}, r"input 'input' has shape \['N', 5\], needs \(N, 6\)"),
    ({"out_w": 4}, r"output 'output' has shape \['N', 4\], needs \(N, 3\)"),
    ({"out_w": 2}, r"output 'output' has shape \['N', 2\], needs \(N, 3\)"),
    ({"in_type": 11}, r"input 'input' is tensor\(double\), needs tensor\(float\)"),  # 11: DOUBLE
    ({"out_name": "y"}, r"needs exactly one output named 'output', got \['y'\]"),
])
def test_wrong_inputs_and_outputs_are_refused(tmp_path, g, kwargs, message):
    path = g.save(g.identity_model(**kwargs), tmp_path / "io.onnx")
    with pytest.raises(ModelError, match=message):
        OnnxModel(path)


def test_wrong_kind_corrupt_and_missing_files_are_refused(tmp_path, identity_path):
    with pytest.raises(ModelError, match="is a 'cornn' model, a 'calnn' model is needed"):
        OnnxModel(identity_path, kind="calnn")
    with pytest.raises(ModelError, match="is a 'cornn' model"):
        load_model(OnnxModel(identity_path), "calnn", "invisible")
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"\x00\x01 this is not a protobuf" * 10)
    with pytest.raises(ModelError, match="junk.onnx: not a loadable ONNX model"):
        OnnxModel(junk)
    with pytest.raises(ModelError, match="cannot read model file"):
        OnnxModel(tmp_path / "absent.onnx")
    with pytest.raises(ModelError, match="unknown model kind"):
        OnnxModel(identity_path, kind="foo")


def test_a_missing_bundled_model_says_how_to_get_one(tmp_path, monkeypatch, g):
    monkeypatch.setattr(models.loading, "BUNDLED_DIR", tmp_path)
    with pytest.raises(ModelError,
                       match=re.escape("`gazecorr-train bundle --preset cpu --seed 0 --install "
                                       "--glasses invisible` writes it")):
        load_bundled("cornn", "invisible")
    g.save(g.oracle_model(meta=g.contract_meta("calnn")), tmp_path / "calnn.onnx")
    assert load_bundled("calnn", "invisible").kind == "calnn"
    g.save(g.oracle_model(), tmp_path / "cornn.onnx")
    assert load_model(None, "cornn", "invisible").kind == "cornn"


def test_the_command_named_for_a_missing_model_is_the_training_clis_bundle_command():
    from training import cli as training_cli
    assert models.BUNDLE_COMMAND == training_cli.BUNDLE_COMMAND
    words = models.BUNDLE_COMMAND.split()[1:]
    args = training_cli.build_parser().parse_args(words)
    assert args.preset == "cpu" and args.seed == 0 and args.install


def test_bundled_models_honour_the_contract_and_say_what_they_were_trained_on():
    for kind, dev in ((k, d) for k in ("cornn", "calnn") for d in ("invisible", "neon")):
        if not models.bundled_available(kind, dev):
            pytest.fail(f"no bundled {kind} for {dev} in {models.BUNDLED_DIR}: the package "
                        f"ships it (`{models.BUNDLE_COMMAND} --glasses {dev}` writes it)")
        m = load_bundled(kind, dev)
        assert m.trained_on["source"] in ("simulated", "robot")
        assert m(np.array([[0.0, 0.0, -1.0, 0.0, 0.0, 600.0]])).shape == (1, 3)
        # contract v2: the package's own models need no migration note
        assert m.contract == "2" and m.migration_note is None
        assert m.geometry_device == dev and m.geometry == device_spec(dev).geometry


def test_a_contract_v1_model_still_loads_with_the_nominal_geometry_and_says_so(tmp_path, g):
    from pupil_gazecorr.core.device import NOMINAL_EYE_MM, NOMINAL_Z0_MM

    path = g.save(g.identity_model(g.contract_meta(**{mc.META_CONTRACT: "1",
                                                      mc.META_GEOMETRY: None})), tmp_path / "v1.onnx")
    m = OnnxModel(path)
    assert m.contract == "1"
    assert m.geometry.eye_mm == NOMINAL_EYE_MM and m.geometry.z0_mm == NOMINAL_Z0_MM
    assert m.geometry_device == "invisible" and m.geometry_assumed is True
    assert "contract v1" in m.migration_note and "v1.onnx" in m.migration_note
    # a v2 file states its geometry and needs no note
    v2 = OnnxModel(g.save(g.identity_model(g.contract_meta()), tmp_path / "v2.onnx"))
    assert v2.contract == "2" and v2.migration_note is None and not v2.geometry_assumed
