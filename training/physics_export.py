"""The physics corrector (:mod:`training.physics`) in the model contract, as ONNX.

:class:`PhysicsContract` carries the fitted device geometry (E, Z0) and Wearer 0's gain,
bias and field, and the training offset ρ₀ that the CorNN contract's input includes. As
``cornn`` it maps (n, ġ') → ṫ by inverting the geometry; as ``calnn`` it is the exact
forward model (n, ṫ) → ġ'. So the plugin runs it with the same code as the nets: a new
wearer's offset by Eq. 6 with this CalNN, then this CorNN. (The per-wearer gain and field
fit of ``physics_method`` does not fit through the contract's single offset; it is an
evaluation method, see docs/training.md.)
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

from pupil_gazecorr.core.dataset import Dataset

from . import physics
from .export import export_model, write_card
from .nets import angular_to_cartesian, cartesian_to_angular
from .physics import PHYSICS_CAVEAT
from .preprocess import augment, prepare
from .runio import dataset_sha256
from .train import contract_source

ITERATIONS = 25


class PhysicsContract(nn.Module):
    """Contract input (N, 6) → (N, 3) for ``kind`` cornn or calnn, no trainable weights."""

    def __init__(self, kind: str, geom: physics.DeviceGeometry, wearer: physics.WearerFit,
                 offset_rad):
        super().__init__()
        if kind not in ("cornn", "calnn"):
            raise ValueError(f"kind must be cornn or calnn, got {kind!r}")
        self.kind = kind
        f32 = torch.float32
        self.register_buffer("eye", torch.tensor(np.asarray(geom.eye_mm), dtype=f32))
        self.register_buffer("z0", torch.tensor(float(geom.z0_mm), dtype=f32))
        self.register_buffer("gain", torch.tensor(float(wearer.gain), dtype=f32))
        self.register_buffer("bias", torch.tensor(np.asarray(wearer.bias_rad), dtype=f32))
        self.register_buffer("field", torch.tensor(np.radians(wearer.field_deg).T, dtype=f32))
        self.register_buffer("rho0", torch.tensor(np.asarray(offset_rad), dtype=f32))
        self.scale = float(np.radians(physics.FIELD_SCALE_DEG))

    def _wearer(self, a: torch.Tensor) -> torch.Tensor:
        u, v = a[:, 0] / self.scale, a[:, 1] / self.scale
        basis = torch.stack([u, v, u * u, u * v, v * v], 1)
        return self.bias + basis @ self.field

    @staticmethod
    def _angles(p: torch.Tensor) -> torch.Tensor:
        return torch.stack([torch.atan2(p[:, 0], p[:, 2]), torch.atan2(p[:, 1], p[:, 2])], 1)

    @staticmethod
    def _direction(a: torch.Tensor) -> torch.Tensor:
        v = torch.stack([torch.tan(a[:, 0]), torch.tan(a[:, 1]), torch.ones_like(a[:, 0])], 1)
        return v / torch.linalg.vector_norm(v, dim=1, keepdim=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n = x[:, :3]
        if self.kind == "cornn":
            q = angular_to_cartesian(x[:, 3:6])              # a point of the screen plane
            r = self._direction(x[:, 3:5] - self.rho0)       # the device's own gaze ray
            p = r * (self.z0 / r[:, 2:3])
            meas = self._angles(p - self.eye)
            ideal = (meas - self.bias) / self.gain
            for _ in range(ITERATIONS):
                ideal = (meas - self._wearer(ideal)) / self.gain
            u = self._direction(ideal)
            s = ((q - self.eye) * n).sum(1, keepdim=True) / (u * n).sum(1, keepdim=True)
            return cartesian_to_angular(self.eye + s * u)
        t = angular_to_cartesian(x[:, 3:6])
        ideal = self._angles(t - self.eye)
        meas = self.gain * ideal + self._wearer(ideal)
        u = self._direction(meas)
        p = self.eye + u * ((self.z0 - self.eye[2]) / u[:, 2:3])
        ang = self._angles(p) + self.rho0
        r = self._direction(ang)
        s = (t * n).sum(1) / (r * n).sum(1)                  # Eq. 3: onto the screen plane
        return torch.cat([ang, s[:, None]], 1)


def export_physics_pair(dataset: Dataset, out_dir: str | Path, version: str = "1") -> dict:
    """Fit on ``dataset`` (the robot grid), export ``cornn.onnx``/``calnn.onnx`` + cards."""
    out_dir = Path(out_dir)
    geom, w0, info = physics.fit_device(dataset)
    samples, rho, _ = prepare(dataset)
    held = augment(samples.take(np.arange(0, len(samples), 7)), 5, 60.0, seed=3)
    on = {"source": contract_source(dataset),
          "provenance_source": dataset.meta.get("provenance", {}).get("source", "unknown"),
          "device": dataset.meta.get("device", "unknown"),
          "protocol": dataset.meta.get("protocol", "unknown"),
          "dataset_sha256": dataset_sha256(dataset), "n_fixations": int(len(dataset)),
          "wearers": sorted(set(dataset.fixations["wearer"].astype(str)))}
    arch = {"family": "physics", "model": "parallax geometry (eye E, implicit depth Z0) + "
            "wearer gain, bias and 2nd-order field, inverted by fixed point",
            "iterations": ITERATIONS, "parameters": 17,
            "geometry": {"eye_mm": info["eye_mm"], "z0_mm": info["z0_mm"]}}
    recs = {}
    for kind in ("cornn", "calnn"):
        model = PhysicsContract(kind, geom, w0, rho)
        x, _ = held.xy(kind)
        rec = export_model(model, kind, out_dir / f"{kind}.onnx", trained_on=on, offset_rad=rho,
                           architecture=arch, parity_inputs=x, version=f"physics-{version}",
                           evaluation={"fit_rms_residual_deg": info["rms_residual_deg"],
                                       "what": "fit residual on the training data"},
                           doc="pupil-gazecorr physics corrector (grey box)")
        write_card(out_dir / f"{kind}.card", {
            "title": f"physics {kind}", "kind": kind, "version": f"physics-{version}",
            "summary": "Grey-box corrector: no learned weights, 17 physical parameters fitted "
                       "by least squares on the training wearer's data. " + PHYSICS_CAVEAT,
            "trained_on": on, "architecture": arch, "export": rec,
            "evaluation": {"fit": info}, "command": "gazecorr-train physics DATASET --out DIR"})
        recs[kind] = rec
    return {"geometry": {"eye_mm": info["eye_mm"], "z0_mm": info["z0_mm"]}, "fit": info,
            "models": recs, "offset_rad": [float(v) for v in rho],
            "architecture": json.loads(json.dumps(arch))}
