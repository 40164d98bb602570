"""End to end: `gazecorr-calibrate --simulate` driven in headless Debian chromium.

The command starts the simulated Companion (its wearer has bias (+1.5°, −0.8°) in eye
angles and looks where the page reports its target), connects the real realtime-API client
to it, detects the markers with OpenCV in the decoded H.264 scene frames and serves the page.
The test does what a wearer would: matches the card with the arrow keys, pauses (space) and
redoes a point (r) during the calibration, accepts the result (Enter). It checks:

* the saved ρ is within 0.2° of the truth. Truth: Eq. 6 applied to the *noise-free* forward
  model — for each calibration fixation, the training wearer's raw gaze (+ the training
  offset ρ₀ that CalNN's output includes) minus this wearer's raw gaze, averaged per
  distance then over distances. With a bias-free training wearer and ρ₀ = 0 this is
  ρ ≈ −bias · (Z0 − e_z)/Z0 ≈ −1.0125 · bias (eye angles map through the implicit depth
  Z0 = 2 m from an eye 25 mm behind the camera); the bundled models are trained on Wearer 0
  (bias (−0.5°, −0.3°) and a smooth field), so there it is ρ₀ + (Wearer 0's raw gaze − this
  wearer's raw gaze) at the recorded targets;
* validation accuracy (simulated data, 9 held-out targets) improved at every distance;
* the wearer's geometry (``--simulate`` gives the simulated wearer an eye off the nominal
  one and a gain ≠ 1, relative to the device's nominal geometry): with the default plan
  (30 fixations at 3 distances) the fit keeps the eye's x and the gain, and every kept
  parameter agrees with the truth within its stated uncertainty (the shown simultaneous
  95 % intervals, tested at α = 10⁻⁴ so that chance does not fail CI); the page
  shows it and the validation before/after with it per distance; the profile (schema v2)
  stores it.
Screenshots of every state go to the test's artifacts folder.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from calibration_wizard import cli
from calibration_wizard.journal import read_journal
from pupil_gazecorr.correction.geometry import nominal_geometry
from pupil_gazecorr.correction.profiles import load_profile
from pupil_gazecorr.sim.model import DeviceModel

pytestmark = [pytest.mark.slow, pytest.mark.browser]

BIAS = (1.5, -0.8)
CARD_PX = 309.5              # the card's width on the simulated screen: 0.2766 mm per CSS px
VIEWPORT = {"width": 1280, "height": 720}




def start_wizard(tmp_path: Path, wizard_model_dir: Path) -> tuple[subprocess.Popen, str]:
    env = {**os.environ, "GAZECORR_CONFIG_DIR": str(tmp_path / "config"), "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "calibration_wizard.cli", "--simulate", "--no-browser",
           "--sim-bias", f"{BIAS[0]},{BIAS[1]}", "--sim-noise", "0.2", "--window-s", "0.4",
           "--distances", "500,650,800",
           "--settle-s", "0.3", "--session-dir", str(tmp_path / "session"),
           "--wearer", "e2e-wearer", "--report", str(tmp_path / "report.json"),
           "--calnn", str(wizard_model_dir / "calnn.onnx"), "--cornn", str(wizard_model_dir / "cornn.onnx")]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if line.startswith("calibration page: "):
            return proc, line.split(": ", 1)[1].strip()
        if not line and proc.poll() is not None:
            break
    proc.kill()
    raise AssertionError(f"the wizard did not start: {proc.stderr.read()[-3000:]}")


def test_wizard_page_calibrates_a_biased_simulated_wearer(tmp_path, artifacts, wizard_model_dir,
                                                          wizard_models, true_rho,
                                                          chromium_launcher):
    sync_playwright, launch = chromium_launcher
    for old in artifacts.glob("*"):
        old.unlink()
    proc, url = start_wizard(tmp_path, wizard_model_dir)
    texts: dict[str, str] = {}
    try:
        with sync_playwright() as pw:
            browser = launch(pw)
            page = browser.new_page(viewport=VIEWPORT)
            try:
                drive(page, url, artifacts, texts)
            except Exception as exc:
                page.screenshot(path=str(artifacts / "failure.png"))
                # say what the wizard was doing: its phase, whether it is still alive, its
                # last words (the page alone cannot tell a slow machine from a dead wizard)
                phase = page.evaluate("document.body.dataset.phase")
                message = page.evaluate("(document.getElementById('message') || {}).textContent")
                if proc.poll() is None:
                    proc.kill()
                _, err_tail = proc.communicate(timeout=30)
                raise AssertionError(f"page phase {phase!r} ({message!r}); wizard exit status "
                                     f"{proc.returncode}; its stderr: {err_tail[-3000:]}") from exc
            finally:
                browser.close()
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err[-3000:]
    report = json.loads((tmp_path / "report.json").read_text())
    (artifacts / "report.json").write_text(json.dumps(report, indent=1))
    assert report["status"] == "saved"
    # The screen was measured with the card, not guessed.
    assert report["screen"]["method"] == "credit-card"
    assert report["screen"]["mm_per_px"] == pytest.approx(85.60 / CARD_PX)
    # The keys reached the session: one redo record, and every point recorded once in the end.
    _, recs = read_journal(tmp_path / "session" / "journal.jsonl")
    assert sum(r["type"] == "redo" for r in recs) == 1
    # Where the page drew each target (measured in the DOM) is where it was planned.
    shown = np.array([r["shown_uv_mm"] for r in recs if r["type"] == "point"])
    planned = np.array([r["planned_uv_mm"] for r in recs if r["type"] == "point"])
    assert np.abs(shown - planned).max() < 0.3      # mm: under one CSS pixel
    # ρ within 0.2° of the simulated wearer's truth.
    sim_args = cli.build_parser().parse_args(["--simulate"])   # the simulated wearer's defaults
    sim_dev, sim_wearer = cli.sim_device(sim_args), cli.sim_wearer(sim_args)
    truth = np.degrees(true_rho(tmp_path / "session" / "journal.jsonl",
                                BIAS, DeviceModel.for_device("invisible"),
                                wizard_models.train_wearer, wizard_models.rho0_rad,
                                wearer_device=sim_dev, gain=sim_wearer.gain))
    profile = load_profile(report["profile_path"])
    assert profile.name == "e2e-wearer"
    err = float(np.hypot(*(np.asarray(profile.rho_deg) - truth)))
    (artifacts / "rho.json").write_text(json.dumps({
        "rho_calnn_deg": list(profile.rho_deg), "truth_deg": truth.tolist(), "error_deg": err,
        "models": wizard_models.name, "bias_deg": BIAS}, indent=1))
    assert err < 0.2, (profile.rho_deg, truth)
    # Validation improved at every distance.
    val = report["validation"]
    assert val["data"] == "simulated" and val["n_fixations"] == 9
    for row in val["per_distance"]:
        assert row["after_calnn_deg"] < row["before_deg"], row
        assert row["after_geometry_deg"] < row["before_deg"], row
    for d in ("50 cm", "65 cm", "80 cm"):
        assert d in texts["review"]
    assert "CalNN" in texts["review"] and "paused" in texts["paused"]
    # The wearer's geometry: fitted, within its interval of the truth, shown, saved.
    geo = report["geometry"]
    eye0 = nominal_geometry("invisible").eye_mm
    true_geo = {"eye_x": sim_dev.eye_mm[0], "eye_y": sim_dev.eye_mm[1], "eye_z": sim_dev.eye_mm[2],
                "gain": sim_wearer.gain}
    assert geo["nominal_eye_mm"] == list(eye0) and geo["fit"]["n_distances"] == 3
    assert {"eye_x", "gain"} <= set(geo["kept"]), geo["fit"]["candidates"]
    inside = {k: geo["intervals"][k][0] <= true_geo[k] <= geo["intervals"][k][1]
              for k in geo["kept"]}
    (artifacts / "geometry.json").write_text(json.dumps({
        "fitted": {k: geo["eye_mm"]["xyz".index(k[-1])] if k.startswith("eye") else geo["gain"]
                   for k in geo["kept"]},
        "intervals": {k: geo["intervals"][k] for k in geo["kept"]},
        "truth": {k: true_geo[k] for k in geo["kept"]}, "inside": inside,
        "validation_per_distance": val["per_distance"], "geometry_used": report["geometry_used"],
        "geometry_note": report["geometry_note"]}, indent=1))
    # The page shows simultaneous 95 % intervals, so by design about one run in twenty puts
    # the truth just outside one (measured: joint coverage 0.95 over 200 simulated
    # calibrations). The check is that the fit agrees with the truth within its stated
    # uncertainty at α = 10⁻⁴ — the same interval widened from the 95 % to the 99.99 %
    # simultaneous quantile — so that CI does not fail by chance; `geometry.json` records
    # whether the truth was inside the shown interval.
    from scipy.stats import norm

    m = 2 + len(geo["kept"])                       # the bias's two and the kept parameters
    widen = norm.ppf(1 - 0.5e-4 / m) / norm.ppf(1 - 0.025 / m)
    agrees = {}
    for k in geo["kept"]:
        lo, hi = geo["intervals"][k]
        mid, half = (lo + hi) / 2, (hi - lo) / 2
        agrees[k] = abs(true_geo[k] - mid) <= widen * half
    assert all(agrees.values()), (inside, agrees, geo["intervals"], true_geo)
    assert "Geometry: eye" in texts["review"] and "gain" in texts["review"]
    if report["geometry_used"]:
        assert profile.method == "geometry" and profile.geometry is not None
        assert profile.geometry.gain == pytest.approx(geo["gain"])
        assert "Saved in the profile" in texts["review"]
    else:   # the bundled nets validated better: ρ alone, and the page says why
        assert profile.method == "calnn" and profile.geometry is None
        assert report["geometry_note"] in texts["review"]


def drive(page, url, artifacts, texts):
    """What a wearer does on the page; generous timeouts: the machine is shared."""
    shot = lambda name: page.screenshot(path=str(artifacts / f"{name}.png"))  # noqa: E731
    page.goto(url)
    page.wait_for_selector("#screen-step:not([hidden])")
    # Match the rectangle to the card with the keys: 323 → 309.5 px (85.60 mm).
    page.keyboard.press("Shift+ArrowLeft")
    for _ in range(7):
        page.keyboard.press("ArrowLeft")
    assert float(page.eval_on_selector("#card-slider", "e => e.value")) == pytest.approx(CARD_PX)
    shot("1-screen-measurement")
    page.keyboard.press("Enter")
    page.wait_for_selector("body[data-phase=calibrate]", timeout=60_000)
    page.wait_for_function("document.getElementById('marker0').naturalWidth > 0")
    shot("2-calibration-target")
    page.keyboard.press(" ")
    page.wait_for_selector("body.paused", timeout=10_000)
    texts["paused"] = page.inner_text("#phase")
    shot("3-paused")
    page.keyboard.press(" ")
    page.wait_for_selector("body:not(.paused)", timeout=10_000)
    page.wait_for_function("/calibration [2-9]\\//.test(document.getElementById('progress')"
                           ".textContent)", timeout=120_000)
    page.keyboard.press("r")                 # redo the last recorded point
    page.keyboard.press("+")                 # a bigger dot, a smaller inner ring
    page.keyboard.press("[")
    assert page.get_attribute("#dot", "r") == "6" and page.get_attribute("#inner-ring", "r") == "22"
    page.wait_for_function(r"/calibration 11\//.test(document.getElementById('progress')"
                           ".textContent)", timeout=150_000)
    shot("4-calibration-at-80cm")
    page.wait_for_selector("body[data-phase=validate]", timeout=150_000)
    shot("5-validation-target")
    page.wait_for_selector("body[data-phase=review]", timeout=150_000)
    shot("6-review")
    texts["review"] = page.inner_text("#review")
    page.keyboard.press("Enter")
    page.wait_for_selector("body[data-phase=saved]", timeout=60_000)
    shot("7-saved")
