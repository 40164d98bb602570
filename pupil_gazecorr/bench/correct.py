"""The correction's speed against bare onnxruntime on the same model, in the same run.

Per sample, :meth:`GazeCorrector.correct` (cached pose, bundled CorNN) and a bare
``session.run`` on one prepared (1, 6) float32 row are timed interleaved (sample by
sample) so that machine load hits both alike, on a gaze stream as a wearer makes it
(fixations of :data:`FIXATION_SAMPLES` samples at random places on the screen) and, for
the plain and the learned correction, on pixels in random order too (``*_random_*``: the
worst case, every sample reading its tables from far memory); the batch path against bare onnxruntime
on the same (N, 6) inputs, in thread CPU time, best of repeats. The same for a wearer with
a fitted geometry (profile schema v2): stage ``physics`` (no net call) and
``physics+cornn`` (the geometry stage, then CorNN), interleaved in the same loop; and for a
wearer fitted as the wizard fits one (schema v3: eye, gain, bias, an error field and the
error model behind the stated uncertainty, on simulated calibration fixations): stage
``physics`` with the field (``field_us_p50``) and, when the glasses have a learned stage,
``physics+net`` (``learned_us_p50``, against bare onnxruntime of the bundled CorNN and of
the learned net itself).
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..core.device import DeviceSpec
from ..core.geometry import rotation_from_rvec
from ..correction.assembly import WITHOUT_PROFILE, assemble_correction
from ..correction.corrector import ModelSource
from ..correction.geometry import WearerGeometry
from ..correction.planes import plane_context
from ..correction.profiles import Profile
from ..models import contract as mc
from ..models.loading import OnnxModel, bundled_available, load_bundled
from ..screen.pose import KnownPose
from ..sim.model import DeviceModel, Wearer, simulate_gaze_pixels
from ..sim.render import pose_looking_at

#: Samples per fixation of the per-sample timing's gaze stream (250 ms at 200 Hz).
FIXATION_SAMPLES = 50


def bench_correct(model: ModelSource = None, n_samples: int = 5000, batch: int = 10000,
                  batch_repeats: int = 7, seed: int = 0,
                  rho_deg: tuple[float, float] = (1.0, -0.5), *,
                  device: DeviceSpec) -> dict:
    """Per-sample and batch correction against bare onnxruntime on the same model.

    ``rho_deg``: the wearer offset in use (a calibrated wearer's, the usual case; ρ = 0
    skips two tangents per sample). ``device``: the glasses (their default camera and
    bundled CorNN unless ``model`` is given). The corrector is the one
    :func:`~pupil_gazecorr.correction.assembly.assemble_correction` builds (no profile; the
    environment is not read, so the run measures what it says).
    """
    asm = assemble_correction(device, cornn=model, profile=WITHOUT_PROFILE, env={})
    cornn = asm.corrector.cornn
    if not isinstance(cornn, OnnxModel):
        raise TypeError("the bench needs an ONNX CorNN (its bare session is the reference)")
    cam = asm.camera
    rvec, tvec = pose_looking_at(600.0, (15.0, 10.0))

    pose = KnownPose(rvec, tvec)  # a trusted pose: the pose step is measured on its own
    corr = asm.corrector.with_rho(tuple(math.radians(v) for v in rho_deg))
    rng = np.random.default_rng(seed)
    n_all = max(n_samples, batch)
    sim_dev = DeviceModel.for_device(device, camera=cam)

    def gaze_at(uv: np.ndarray) -> np.ndarray:
        t = np.concatenate([uv, np.zeros((len(uv), 1))], 1) @ rotation_from_rvec(rvec).T + tvec
        return simulate_gaze_pixels(t, 0.0, sim_dev, Wearer(noise_deg=0.2), rng)

    uv = rng.uniform([-250, -140], [250, 140], size=(n_all, 2))
    px = gaze_at(uv)          # every sample somewhere else: the batch, and the worst case
    # The per-sample paths are timed on gaze as a wearer makes it: fixations of
    # FIXATION_SAMPLES samples (250 ms at 200 Hz) at random places on the screen, 0.2° of
    # noise each. On pixels in random order every sample reads its tables from far memory
    # (the ``*_random_*`` keys: the worst case).
    n_fix = -(-n_samples // FIXATION_SAMPLES)
    stream = gaze_at(np.repeat(rng.uniform([-250, -140], [250, 140], size=(n_fix, 2)),
                               FIXATION_SAMPLES, 0)[:n_samples])
    now = time.time_ns()
    corr.update_pose(pose, now)
    eye0 = device.eye_mm
    geo = {stage: corr.with_profile(Profile("bench", rho_rad=corr.rho_rad,
                                            geometry=WearerGeometry.relative_to(
        device, eye_mm=(eye0[0] - 12.0, eye0[1] + 5.0, eye0[2] + 3.0), gain=0.96,
        bias_rad=tuple(math.radians(v) for v in rho_deg), stage=stage,
        kept=("eye_x", "eye_y", "eye_z", "gain")))) for stage in ("physics", "physics+cornn")}
    g_phys, g_net = geo["physics"], geo["physics+cornn"]
    fitted = _fitted_profile(device, cam, rng)
    g_field = corr.with_profile(fitted)
    learned = load_bundled(mc.KIND_WEARER, device) if bundled_available(mc.KIND_WEARER, device) \
        else None
    g_learn = None
    if learned is not None:
        import dataclasses
        assert fitted.geometry is not None
        g_learn = corr.with_learned(learned).with_profile(dataclasses.replace(
            fitted, geometry=dataclasses.replace(fitted.geometry, stage="physics+net")))
    lsess = learned.session if learned is not None else None
    l_one = np.zeros((1, mc.INPUT_WIDTHS[mc.KIND_WEARER]), np.float32)
    l_one[0, :6] = [0.0, 0.0, -1.0, 0.1, 0.05, 600.0]
    l_one[0, 11] = 1.0

    sess = cornn.session
    in_name, out_names = sess.get_inputs()[0].name, [sess.get_outputs()[0].name]
    xs, ys = stream[:, 0].tolist(), stream[:, 1].tolist()
    xr, yr = px[:n_samples, 0].tolist(), px[:n_samples, 1].tolist()
    plane_n = plane_context(pose, float(cam.camera_matrix[0, 0]), device.geometry.baseline_mm)
    one = np.array([[plane_n.nx, plane_n.ny, plane_n.nz, 0.1, 0.05, 600.0]], np.float32)
    perf = time.perf_counter
    for k in range(300):  # warm-up every path
        corr.correct(xs[k % n_samples], ys[k % n_samples], timestamp_ns=now)
        g_phys.correct(xs[k % n_samples], ys[k % n_samples], timestamp_ns=now)
        g_net.correct(xs[k % n_samples], ys[k % n_samples], timestamp_ns=now)
        g_field.correct(xs[k % n_samples], ys[k % n_samples], timestamp_ns=now)
        if g_learn is not None and lsess is not None:
            g_learn.correct(xs[k % n_samples], ys[k % n_samples], timestamp_ns=now)
            lsess.run(out_names, {in_name: l_one})
        sess.run(out_names, {in_name: one})
    t_corr = np.empty(n_samples)
    t_onnx = np.empty(n_samples)
    c_corr = np.empty(n_samples)
    t_gp = np.empty(n_samples)
    t_gn = np.empty(n_samples)
    t_gf = np.empty(n_samples)
    t_gl = np.full(n_samples, np.nan)
    t_lo = np.full(n_samples, np.nan)
    statuses: dict[str, int] = {}
    cpu = time.thread_time
    # Each path interleaved with its own bare reference, one loop per pair: a script runs
    # one path, and a loop through every path at once makes each slower than it is (their
    # code and models evict each other from the caches: correct() read 41 µs there, 28 µs
    # on its own, on the same quiet machine).
    for k in range(n_samples):
        c0 = cpu()
        t0 = perf()
        rec = corr.correct(xs[k], ys[k], timestamp_ns=now)
        t1 = perf()
        c1 = cpu()
        sess.run(out_names, {in_name: one})
        t_corr[k], t_onnx[k], c_corr[k] = t1 - t0, perf() - t1, c1 - c0
        statuses[rec.status] = statuses.get(rec.status, 0) + 1
    for paths, times in (((g_phys, g_net), (t_gp, t_gn)), ((g_field,), (t_gf,))):
        for k in range(n_samples):
            for g, t in zip(paths, times):
                t0 = perf()
                g.correct(xs[k], ys[k], timestamp_ns=now)
                t[k] = perf() - t0
            sess.run(out_names, {in_name: one})   # as in the reference's loop
    def interleaved(g, s_, row, px_x, px_y) -> tuple[np.ndarray, np.ndarray]:
        """µs of ``g.correct`` per sample and of its bare reference run right after it."""
        tc, tr = np.empty(n_samples), np.empty(n_samples)
        for k in range(n_samples):
            t0 = perf()
            g.correct(px_x[k], px_y[k], timestamp_ns=now)
            t1 = perf()
            s_.run(out_names, {in_name: row})
            tc[k], tr[k] = t1 - t0, perf() - t1
        return tc * 1e6, tr * 1e6

    if g_learn is not None and lsess is not None:
        t_gl, t_lo = interleaved(g_learn, lsess, l_one, xs, ys)
    # the worst case: the plain and the learned correction on pixels in random order
    rand: dict[str, np.ndarray] = {}
    for key, g, s_, row in (("correct", corr, sess, one), ("learned", g_learn, lsess, l_one)):
        if g is not None and s_ is not None:
            rand[key], rand[key + "_ref"] = interleaved(g, s_, row, xr, yr)
    t_corr *= 1e6
    t_onnx *= 1e6
    c_corr *= 1e6
    t_gp *= 1e6
    t_gn *= 1e6
    t_gf *= 1e6

    pb = px[:batch]
    # The bare reference runs on exactly the inputs the pipeline gives the model
    # (onnxruntime's time depends a little on the values).
    captured: dict[str, np.ndarray] = {}

    def capture(x):
        captured["x"] = np.array(x, dtype=np.float32)
        return cornn(x)

    corr.cornn = capture
    corr.correct_batch(pb, pose)
    corr.cornn = cornn
    x6 = captured["x"]
    corr.correct_batch(pb[:100], pose)
    sess.run(out_names, {in_name: x6[:100]})
    # Batch calls last tens of ms: on a shared machine the scheduler preempts them, so
    # they are timed in this thread's CPU time (onnxruntime with one intra-op thread runs
    # in the calling thread), best of the repeats, interleaved.
    tb, to, tg, tgn = [], [], [], []
    for _ in range(batch_repeats):
        t0 = cpu()
        corr.correct_batch(pb, pose)
        t1 = cpu()
        sess.run(out_names, {in_name: x6})
        t2 = cpu()
        g_phys.correct_batch(pb, pose)
        t3 = cpu()
        g_net.correct_batch(pb, pose)
        t4 = cpu()
        tb.append(t1 - t0)
        to.append(t2 - t1)
        tg.append(t3 - t2)
        tgn.append(t4 - t3)
    res = {
        "correct_us_p50": float(np.percentile(t_corr, 50)),
        "correct_us_p99": float(np.percentile(t_corr, 99)),
        "correct_us_p99_cpu": float(np.percentile(c_corr, 99)),
        "onnx_us_p50": float(np.percentile(t_onnx, 50)),
        "onnx_us_p99": float(np.percentile(t_onnx, 99)),
        "geometry_us_p50": float(np.percentile(t_gp, 50)),
        "geometry_cornn_us_p50": float(np.percentile(t_gn, 50)),
        "field_us_p50": float(np.percentile(t_gf, 50)),
        "field_order": int(fitted.geometry.fit.get("order", 0)) if fitted.geometry else 0,
        "learned_us_p50": float(np.nanpercentile(t_gl, 50)) if g_learn is not None else None,
        "learned_onnx_us_p50": float(np.nanpercentile(t_lo, 50)) if g_learn is not None else None,
        "geometry_batch_per_s": batch / min(tg),
        "geometry_cornn_batch_per_s": batch / min(tgn),
        "batch_per_s": batch / min(tb),
        "onnx_batch_per_s": batch / min(to),
        "correct_random_us_p50": float(np.percentile(rand["correct"], 50)),
        "correct_random_onnx_us_p50": float(np.percentile(rand["correct_ref"], 50)),
        "learned_random_us_p50": (float(np.percentile(rand["learned"], 50))
                                  if "learned" in rand else None),
        "learned_random_onnx_us_p50": (float(np.percentile(rand["learned_ref"], 50))
                                       if "learned" in rand else None),
        "per_sample_n": n_samples, "batch_n": batch, "batch_repeats": batch_repeats,
        "per_sample_order": f"a gaze stream: fixations of {FIXATION_SAMPLES} samples at "
                            "random places on the screen, 0.2° noise per sample (*_random_*: "
                            "every sample at a random place)",
        "rho_deg": list(rho_deg),
        "timing": "per sample: wall clock (perf_counter), correct() and a bare session.run on "
                  "one prepared row interleaved (each other path in a loop of its own with "
                  "its reference); *_cpu: this thread's CPU time; batch: thread CPU time, "
                  "best of repeats, interleaved, same inputs to the model",
        "per_sample_statuses": statuses,
        "model": cornn.identity(),
    }
    res["correct_over_onnx_p50"] = res["correct_us_p50"] / res["onnx_us_p50"]
    res["overhead_us_p50"] = res["correct_us_p50"] - res["onnx_us_p50"]
    res["batch_over_onnx"] = res["batch_per_s"] / res["onnx_batch_per_s"]
    # the wearer's geometry: physics alone (no net: below 1 is expected) and before CorNN
    res["geometry_over_onnx_p50"] = res["geometry_us_p50"] / res["onnx_us_p50"]
    res["geometry_cornn_over_onnx_p50"] = res["geometry_cornn_us_p50"] / res["onnx_us_p50"]
    res["geometry_cornn_over_correct_p50"] = res["geometry_cornn_us_p50"] / res["correct_us_p50"]
    res["geometry_cornn_batch_over_onnx"] = (res["geometry_cornn_batch_per_s"]
                                             / res["onnx_batch_per_s"])
    # the wizard's kind of profile: eye, gain, bias, error field, error model (no net) …
    res["field_over_onnx_p50"] = res["field_us_p50"] / res["onnx_us_p50"]
    # … and with the learned stage: against the bundled CorNN's bare call (what the
    # correction costs beside the paper's model) and against its own net's bare call
    if res["learned_us_p50"] is not None:
        res["learned_over_onnx_p50"] = res["learned_us_p50"] / res["onnx_us_p50"]
        res["learned_over_own_onnx_p50"] = res["learned_us_p50"] / res["learned_onnx_us_p50"]
    res["correct_random_over_onnx_p50"] = (res["correct_random_us_p50"]
                                           / res["correct_random_onnx_us_p50"])
    if res["learned_random_us_p50"] is not None:
        res["learned_random_over_own_onnx_p50"] = (res["learned_random_us_p50"]
                                                   / res["learned_random_onnx_us_p50"])
    return res


def _fitted_profile(device: DeviceSpec, camera, rng: np.random.Generator) -> Profile:
    """A wearer fitted as the wizard fits one: 45 simulated calibration fixations (3 × 3 at
    five distances) of a wearer with an eye offset, spectacles, a bias and an error field,
    under the glasses' prior; its profile carries the field and the error model."""
    from ..correction.prior import bundled_prior
    from ..correction.wearer_fit import fit_wearer
    from ..sim.model import DeviceModel as DM

    g = device.geometry
    dev = DM.for_device(device, camera=camera, eye_mm=(g.eye_mm[0] - 8.0, g.eye_mm[1] + 3.0,
                                                        g.eye_mm[2]))
    fld = tuple(tuple(map(float, r)) for r in rng.normal(0.0, 0.45, (2, 5)))
    w = Wearer("bench", (1.0, -0.5), 0.96, noise_deg=0.35, field_deg=fld)  # type: ignore[arg-type]
    u, v = np.meshgrid([-225.0, 0.0, 225.0], [-133.0, 0.0, 133.0])
    tg = np.concatenate([np.c_[u.ravel() + g.eye_mm[0], v.ravel() + g.eye_mm[1], np.full(9, d)]
                         for d in (500.0, 650.0, 800.0, 1000.0, 1300.0)])
    px = simulate_gaze_pixels(tg, 0.0, dev, w, rng)
    rays = camera.pixels_to_rays(px)
    fit = fit_wearer(tg, rays[:, :2] / rays[:, 2:3], np.tile([0.0, 0.0, -1.0], (len(tg), 1)),
                     tg[:, 2], device, bundled_prior(device), source="bench: 45 simulated")
    return Profile("bench-field", method="geometry", geometry=fit.geometry,
                   uncertainty=fit.error_model)
