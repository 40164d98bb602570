"""ONNX CorNN / CalNN models: loading, the metadata contract, the bundled defaults.

The contract (:mod:`.contract`) is checked when a file is opened, so a wrong,
corrupt or mismatched file fails once, with a clear :class:`~.errors.ModelError`, and
never in the streaming path. Only onnxruntime is used (the plugin never imports torch or
onnx). Sessions run with one intra-op thread and sequential execution: that is the
lowest-latency setting for one gaze sample and the fair reference that ``gazecorr bench``
compares the whole pipeline against.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import struct
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ..core.atomic import read_bytes_capped, read_json
from ..core.device import DeviceGeometry, DeviceSpec
from ..core.errors import FormatError, ModelError
from ..core.validate import LIMITS, check_number, check_numbers
from . import contract as mc

FloatArray = npt.NDArray[np.float64]
_log = logging.getLogger(__name__)

#: Where the training engineer's exporter puts the bundled models (with their cards).
BUNDLED_DIR = Path(__file__).resolve().parent / "assets"
#: The command (training area, a source checkout) that writes the bundled models.
BUNDLE_COMMAND = "gazecorr-train bundle --preset cpu --seed 0 --install"

#: The largest model file read (the bundled nets are about 1 MB; a GPU preset's tens).
MAX_MODEL_BYTES = 512 * 2 ** 20

_JSON_KEYS = (mc.META_TRAINED_ON, mc.META_EVALUATION, mc.META_TRAINING_OFFSET, mc.META_ARCH,
              mc.META_GEOMETRY, mc.META_PRIOR)


def _binding_runner(session, binding) -> Callable[[], None]:
    """``session.run_with_iobinding(binding)`` as a no-argument call. onnxruntime's Python
    wrapper checks graph-capture settings on every call (~0.5–1 µs of a ~20 µs call); the
    compiled session's own method is called directly where this onnxruntime has it, with the
    public call as the fallback (the same computation; a test holds them equal)."""
    inner, raw = getattr(session, "_sess", None), getattr(binding, "_iobinding", None)
    direct = getattr(inner, "run_with_iobinding", None)
    capture = getattr(inner, "is_webgpu_graph_capture_enabled", None)
    if direct is not None and raw is not None and not (capture is not None and capture()):
        return lambda: direct(raw, None)
    return lambda: session.run_with_iobinding(binding)


def _row_caller(one: Callable[..., tuple[float, ...]]
                ) -> Callable[[tuple[float, ...] | list[float]], tuple[float, ...]]:
    """A :meth:`OnnxModel.one_runner` caller that takes its inputs as one row."""
    def run_one(row: tuple[float, ...] | list[float]) -> tuple[float, ...]:
        return one(*row)
    return run_one


def device_of(trained_on: dict | None) -> str:
    """The kind of glasses (``core.device`` name) a model's ``trained_on`` names; Invisible
    when it names none (every model before the device registry was trained for it)."""
    from ..core.device import device_from_label

    # any default naming no device gives Invisible (None, "", "XXXX" alike)
    return device_from_label((trained_on or {}).get("device",
                                                    ""))  # pragma: no mutate


def v1_geometry(trained_on: dict | None = None) -> tuple[str, DeviceGeometry]:
    """The training geometry assumed for a contract-v1 model: the registry's nominal one of
    the device its ``trained_on`` names (Pupil Invisible when it names none)."""
    from ..core.device import device_spec

    spec = device_spec(device_of(trained_on))
    return spec.name, spec.geometry


def _session_options():
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.log_severity_level = 3  # onnxruntime's own warnings would flood the streaming log
    return so


class OnnxModel:
    """A CorNN, CalNN or learned stage (``cornn_wearer``) that honours the model contract.

    Parameters
    ----------
    path : str or Path
        The ``.onnx`` file.
    kind : {"cornn", "calnn", "cornn_wearer"}, optional
        The kind the caller needs; a file of another kind is refused.

    Attributes
    ----------
    path : Path
    kind : str
    metadata : dict
        The ``gazecorr.*`` metadata, JSON-valued keys decoded.
    sha256 : str
        Of the file's bytes: the model identity profiles refer to.
    version : str
        ``gazecorr.model_version`` (``"unversioned"`` if absent).

    Raises
    ------
    ModelError
        Missing, unreadable or non-ONNX file; missing or mismatched metadata; wrong
        input/output names, element types or shapes; wrong kind.

    Examples
    --------
    >>> m = load_bundled("cornn")          # doctest: +SKIP
    >>> m(np.zeros((1, 6))).shape          # doctest: +SKIP
    (1, 3)
    """

    def __init__(self, path: str | os.PathLike[str], kind: str | None = None) -> None:
        import onnxruntime as ort

        self.path = Path(path)
        if kind is not None and kind not in mc.KINDS:
            raise ModelError(f"unknown model kind {kind!r}; expected one of {mc.KINDS}")
        data = read_bytes_capped(self.path, MAX_MODEL_BYTES, error=ModelError,
                                 missing="cannot read model file (no such file)")
        self.sha256 = hashlib.sha256(data).hexdigest()
        try:
            self._session = ort.InferenceSession(data, _session_options(),
                                                 providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own (InvalidProtobuf, Fail, ...)
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ModelError(f"{self.path}: not a loadable ONNX model ({first})") from exc
        self.metadata = self._read_metadata()
        self.kind = self.metadata[mc.META_KIND]
        if kind is not None and self.kind != kind:
            raise ModelError(f"{self.path}: is a {self.kind!r} model, a {kind!r} model is needed")
        self.version = str(self.metadata.get(mc.META_MODEL_VERSION, "unversioned"))
        self.contract = str(self.metadata[mc.META_CONTRACT])
        #: What reading an older contract assumed (None for a v2 file).
        self.migration_note: str | None = None
        #: The geometry it was trained for (contract v2's ``gazecorr.geometry``), the
        #: registry name of those glasses, and whether the geometry was assumed (v1).
        self.geometry: DeviceGeometry
        self.geometry_device: str
        self.geometry_assumed = self.contract == "1"
        if self.geometry_assumed:
            self.geometry_device, self.geometry = v1_geometry(self.metadata.get(mc.META_TRAINED_ON))
            g = self.geometry
            self.migration_note = (f"{self.path.name}: model contract v1 states no training "
                                   f"geometry; the nominal one of {self.geometry_device} is "
                                   f"assumed (eye {list(g.eye_mm)} mm, Z0 {g.z0_mm:g} mm). "
                                   f"Re-export it for contract v2.")
            _log.info("%s", self.migration_note)
        else:
            raw = self.metadata[mc.META_GEOMETRY]
            self.geometry_device = raw["device"]
            self.geometry = DeviceGeometry(tuple(raw["eye_mm"]), float(raw["z0_mm"]),
                                           float(raw.get("near_mm", 0.0)))
        if self.kind == mc.KIND_WEARER and self.geometry_assumed:
            raise ModelError(f"{self.path}: a {mc.KIND_WEARER} model must state its training "
                             f"geometry ({mc.META_GEOMETRY}, contract v2)")
        #: The input width of this kind (6; the learned stage's 14).
        self.width = mc.INPUT_WIDTHS[self.kind]
        self._check_io()
        self._output_names = [mc.OUTPUT_NAME]
        self._probe()
        #: One sample as ``width`` Python floats → three Python floats (the low-latency
        #: path; float32 inside, as the batch path): :meth:`one_runner` over the whole row.
        #: A row of another length raises ``struct.error``.
        self.run_one: Callable[[tuple[float, ...] | list[float]], tuple[float, ...]] = \
            _row_caller(self.one_runner())
        self._card: dict | None = None

    # --- validation ---------------------------------------------------------------------
    def _read_metadata(self) -> dict[str, Any]:
        props = dict(self._session.get_modelmeta().custom_metadata_map)
        missing = [k for k in mc.REQUIRED_META if k not in props]
        if missing:
            raise ModelError(f"{self.path}: metadata lacks {', '.join(missing)} "
                             f"(see pupil_gazecorr/models/contract.py)")
        if props[mc.META_CONTRACT] not in mc.READABLE_CONTRACTS:
            raise ModelError(f"{self.path}: metadata {mc.META_CONTRACT} is "
                             f"{props[mc.META_CONTRACT]!r}, this plugin reads "
                             f"{' or '.join(repr(v) for v in mc.READABLE_CONTRACTS)}")
        if props[mc.META_CONTRACT] != "1":
            lacking = [k for k in mc.REQUIRED_META_V2 if k not in props]
            if lacking:
                raise ModelError(f"{self.path}: a contract-v{props[mc.META_CONTRACT]} model needs "
                                 f"metadata {', '.join(lacking)} (see pupil_gazecorr/models/contract.py)")
        if props[mc.META_KIND] not in mc.KINDS:
            raise ModelError(f"{self.path}: metadata {mc.META_KIND} is {props[mc.META_KIND]!r}, "
                             f"expected one of {mc.KINDS}")
        expect = {mc.META_INPUT_ORDER: mc.INPUT_ORDERS[props[mc.META_KIND]],
                  mc.META_OUTPUT_ORDER: mc.OUTPUT_ORDER, mc.META_UNITS: mc.UNITS}
        for key, want in expect.items():
            if props[key] != want:
                raise ModelError(f"{self.path}: metadata {key} is {props[key]!r}, "
                                 f"this plugin needs {want!r}")
        meta: dict[str, Any] = {}
        for key, value in props.items():
            if key in _JSON_KEYS:
                try:
                    meta[key] = json.loads(value)
                except json.JSONDecodeError as exc:
                    raise ModelError(f"{self.path}: metadata {key} is not valid JSON ({exc})") from exc
            else:
                meta[key] = value
        if mc.META_GEOMETRY in meta and props[mc.META_CONTRACT] != "1":
            _check_geometry(meta[mc.META_GEOMETRY], self.path)
        trained_on = meta[mc.META_TRAINED_ON]
        if not isinstance(trained_on, dict) or "source" not in trained_on:
            raise ModelError(f"{self.path}: metadata {mc.META_TRAINED_ON} must be a JSON object "
                             f"with at least 'source' (simulated or robot)")
        return meta

    def _check_io(self) -> None:
        ins, outs = self._session.get_inputs(), self._session.get_outputs()
        for role, args, name, width in (("input", ins, mc.INPUT_NAME, self.width),
                                        ("output", outs, mc.OUTPUT_NAME, 3)):
            if len(args) != 1 or args[0].name != name:
                got = [a.name for a in args]
                raise ModelError(f"{self.path}: needs exactly one {role} named {name!r}, got {got}")
            arg = args[0]
            if arg.type != "tensor(float)":
                raise ModelError(f"{self.path}: {role} {name!r} is {arg.type}, needs tensor(float)")
            shape = list(arg.shape)
            if len(shape) != 2 or shape[1] != width:
                raise ModelError(f"{self.path}: {role} {name!r} has shape {shape}, needs (N, {width})")

    def _probe(self) -> None:
        # A file can honour the contract and still be broken (NaN weights from a diverged
        # training): it would then "correct" every sample into NaN. A few plausible inputs
        # now refuse it once, at load, instead.
        probe = _PROBE_WEARER_INPUTS if self.kind == mc.KIND_WEARER else _PROBE_INPUTS
        try:
            out = self(probe)
        except Exception as exc:  # onnxruntime's own errors (a shape inside the graph, ...)
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ModelError(f"{self.path}: fails on plausible inputs ({first})") from exc
        if out.shape != (len(probe), 3) or not np.all(np.isfinite(out)):
            bad = int((~np.all(np.isfinite(out), axis=1)).sum()) if out.ndim == 2 else len(out)
            raise ModelError(f"{self.path}: gives non-finite output (NaN or ±inf) for {bad} of "
                             f"{len(probe)} plausible inputs (a screen 0.3–1.5 m ahead): "
                             "its weights are broken; retrain or re-export it")

    # --- inference ----------------------------------------------------------------------
    def __call__(self, x: npt.ArrayLike) -> FloatArray:
        """Run the model on (N, width) inputs (float64 or float32 in, float32 inside) →
        (N, 3) float64 (width 6; 14 for the learned stage)."""
        a = np.asarray(x)
        if a.ndim != 2 or a.shape[1] != self.width:
            raise ValueError(f"model input must have shape (N, {self.width}), got {a.shape}")
        if a.shape[0] == 0:
            return np.zeros((0, 3))
        a = np.ascontiguousarray(a, dtype=np.float32)  # no copy when already float32
        out = self._session.run(self._output_names, {mc.INPUT_NAME: a})[0]
        return out.astype(np.float64)

    def one_runner(self, tail: tuple[float, ...] | list[float] = ()
                   ) -> Callable[..., tuple[float, ...]]:
        """A low-latency caller for one sample whose last ``len(tail)`` inputs are fixed.

        The caller takes the ``width - len(tail)`` leading inputs as separate floats (all
        ``width`` without a ``tail``; the learned stage's wearer conditioning, constant for a
        profile, is its tail). It owns (1, width) in / (1, 3) out float32 buffers bound
        once to its own IOBinding: binding saves ~2 µs a call over ``session.run``'s argument
        conversion, and the fixed part is packed once, not per sample. A lock keeps two
        threads from sharing its buffers mid-call. Wrong counts raise ``struct.error``.
        """
        import onnxruntime as ort

        tail = tuple(float(v) for v in tail)
        head = self.width - len(tail)
        if head < 1:
            raise ValueError(f"a tail of {len(tail)} leaves no per-sample input of {self.width}")
        buf_in = np.zeros((1, self.width), dtype=np.float32)
        buf_out = np.zeros((1, 3), dtype=np.float32)
        # Python floats in and out through the buffers' bytes: struct packs a row in a
        # third of the time numpy's element assignment takes (0.5 µs against 1.5 µs)
        b_in, b_out = buf_in.data.cast("B"), buf_out.data.cast("B")
        if tail:
            struct.pack_into(f"={len(tail)}f", b_in, 4 * head, *tail)
        pack = struct.Struct(f"={head}f").pack_into
        unpack = struct.Struct("=3f").unpack_from
        binding = self._session.io_binding()
        binding.bind_cpu_input(mc.INPUT_NAME, buf_in)
        binding.bind_ortvalue_output(mc.OUTPUT_NAME, ort.OrtValue.ortvalue_from_numpy(buf_out))
        run = _binding_runner(self._session, binding)
        lock = threading.Lock()

        def one(*values: float) -> tuple[float, ...]:
            with lock:
                pack(b_in, 0, *values)
                run()
                return unpack(b_out)

        # The binding holds raw pointers into the buffers: the memoryviews the caller closes
        # over keep both arrays alive, and ``run`` the binding, as long as the caller lives.
        return one

    @property
    def session(self):
        """The underlying onnxruntime session (for benchmarks: the bare reference)."""
        return self._session

    # --- description --------------------------------------------------------------------
    @property
    def trained_on(self) -> dict:
        return self.metadata[mc.META_TRAINED_ON]

    @property
    def evaluation(self) -> dict | None:
        return self.metadata.get(mc.META_EVALUATION)

    @property
    def card(self) -> dict:
        """The model card: a sidecar ``<name>.card.json`` if there is one, else the metadata.

        Always has ``kind``, ``version``, ``sha256``, ``trained_on`` and ``evaluation``.
        """
        if self._card is None:
            card: dict[str, Any] = {}
            side = self.path.with_suffix(".card.json")
            if side.is_file():
                card = read_json(side, error=ModelError)
            card.setdefault("kind", self.kind)
            card.setdefault("version", self.version)
            card["sha256"] = self.sha256
            card.setdefault("trained_on", self.trained_on)
            card.setdefault("evaluation", self.evaluation)
            self._card = card
        return self._card

    def residual_sd_deg(self) -> float | None:
        """The model's stated RMS angular error (deg) on its evaluation data, if stated.

        ``residual_sd_deg`` if the evaluation gives it; else ``sqrt(mean² + sd²)`` of
        ``mean_error_deg`` and ``sd_deg`` (the RMS of per-fixation errors); else
        ``rmse_deg``; else ``mean_error_deg`` alone. None when the card states none.
        """
        ev = self.card.get("evaluation") or {}
        if not isinstance(ev, dict):
            return None

        def num(key):
            v = ev.get(key)
            return float(v) if isinstance(v, (int, float)) and np.isfinite(v) else None

        if num("residual_sd_deg") is not None:
            return num("residual_sd_deg")
        mean, sd = num("mean_error_deg"), num("sd_deg")
        if mean is not None and sd is not None:
            return float(np.hypot(mean, sd))
        for key in ("rmse_deg", "mean_error_deg", "sd_deg"):
            if num(key) is not None:
                return num(key)
        return None

    def identity(self) -> dict:
        """What a profile records to say which model it was made with."""
        return {"kind": self.kind, "version": self.version, "sha256": self.sha256,
                "file": self.path.name}

    def __repr__(self) -> str:
        return (f"OnnxModel({self.path.name!r}, kind={self.kind!r}, version={self.version!r}, "
                f"trained_on={self.trained_on.get('source')!r})")


def _probe_inputs() -> npt.NDArray[np.float32]:
    """Inputs every honest model answers with finite numbers: a screen facing the camera
    (normal toward it) or tilted 30°, gaze within ±0.3 rad, 300–1500 mm away."""
    rows = []
    for n in ((0.0, 0.0, -1.0), (0.5, 0.0, -0.8660254), (0.0, -0.5, -0.8660254)):
        for th in (-0.3, 0.0, 0.3):
            for ph in (-0.2, 0.1):
                for d in (300.0, 1500.0):
                    rows.append((*n, th, ph, d))
    return np.asarray(rows, dtype=np.float32)


_PROBE_INPUTS = _probe_inputs()
#: The learned stage's (``cornn_wearer``): the same targets, the raw ray equal to the
#: physics stage's, the nominal wearer (no eye offset, gain 1, no bias).
_PROBE_WEARER_INPUTS = np.concatenate(
    [_PROBE_INPUTS, _PROBE_INPUTS[:, 3:5], np.zeros((len(_PROBE_INPUTS), 3), np.float32),
     np.ones((len(_PROBE_INPUTS), 1), np.float32),
     np.zeros((len(_PROBE_INPUTS), 2), np.float32)], axis=1)


def _check_geometry(g: Any, path: Path) -> None:
    def bad(why: str) -> ModelError:
        return ModelError(f"{path}: metadata {mc.META_GEOMETRY} {why}")

    if not isinstance(g, dict):
        raise bad("must be a JSON object {device, eye_mm, z0_mm}")
    eye, z0 = g.get("eye_mm"), g.get("z0_mm")
    lo, hi = LIMITS["eye_mm"]
    # The names given to the checks below go only into the FormatError that each except
    # replaces with the model's own message: they cannot change what a user reads.
    try:   # the boundary's one check, with its physical ranges
        check_numbers(eye,
                      "eye_mm",  # pragma: no mutate
                      3, lo, hi)
    except FormatError:
        raise bad(f"eye_mm must be three finite numbers (mm) within [{lo:g}, {hi:g}], "
                  f"got {eye!r}") from None
    try:
        check_number(z0,
                     "z0_mm",  # pragma: no mutate
                     *LIMITS["distance_mm"])
    except FormatError:
        raise bad(f"z0_mm must be a positive number (mm) up to "
                  f"{LIMITS['distance_mm'][1]:g}, got {z0!r}") from None
    try:
        check_number(g.get("near_mm", 0.0),
                     "near_mm",  # pragma: no mutate
                     0.0, LIMITS["distance_mm"][1])
    except FormatError:
        raise bad(f"near_mm must be a number (mm) from 0 to {LIMITS['distance_mm'][1]:g}, "
                  f"got {g.get('near_mm')!r}") from None
    from ..core.device import DEVICES

    if not isinstance(g.get("device"), str) or g["device"] not in DEVICES:
        raise bad(f"needs 'device', one of {', '.join(DEVICES)} (got {g.get('device')!r})")


def bundled_path(kind: str, device: str | DeviceSpec) -> Path:
    """Path of the bundled model of ``kind`` for a kind of glasses (``core.device``):
    Pupil Invisible's is ``models/assets/<kind>.onnx``, another device's
    ``models/assets/<device>/<kind>.onnx``."""
    from ..core.device import device_spec

    if kind not in mc.KINDS:
        raise ModelError(f"unknown model kind {kind!r}; expected one of {mc.KINDS}")
    try:
        name = device_spec(device).name
    except ValueError as exc:
        raise ModelError(str(exc)) from None
    folder = BUNDLED_DIR if name == "invisible" else BUNDLED_DIR / name
    return folder / f"{kind}.onnx"


def bundled_available(kind: str, device: str | DeviceSpec) -> bool:
    """Whether a bundled model of ``kind`` for ``device`` is installed (the file exists)."""
    return bundled_path(kind, device).is_file()


def load_bundled(kind: str, device: str | DeviceSpec) -> OnnxModel:
    """The bundled default CorNN or CalNN of a kind of glasses.

    Raises
    ------
    ModelError
        When there is none for that device (never another device's instead) or it violates
        the contract.
    """
    path = bundled_path(kind, device)
    if not path.is_file():
        name = getattr(device, "name", device)
        cmd = f"{BUNDLE_COMMAND} --glasses {name}"
        raise ModelError(f"no bundled {kind} model for {name} at {path}: `{cmd}` writes it, "
                         f"or pass a model path")
    return OnnxModel(path, kind=kind)


def load_model(model: str | os.PathLike[str] | OnnxModel | None, kind: str,
               device: str | DeviceSpec) -> OnnxModel:
    """A model from a path, an already loaded model, or the bundled default of ``device``
    (``None``)."""
    if model is None:
        return load_bundled(kind, device)
    if isinstance(model, OnnxModel):
        if model.kind != kind:
            raise ModelError(f"{model.path}: is a {model.kind!r} model, a {kind!r} model is needed")
        return model
    return OnnxModel(model, kind=kind)
