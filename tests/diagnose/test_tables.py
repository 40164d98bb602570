"""Accuracy tables: the pinned form, the walking long form, glassesValidator's dataQuality.tsv.

The walking table is the aggregate of Niehorster, Pettenella, Marano, Carminati, Merigo &
Nyström (submitted), "Parallax Error in Commercial Wearable Eye Trackers: Effects of Viewing
Distance on Gaze Accuracy" (materials: github.com/dcnieho/NiehorsteretalParallaxTest).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pupil_gazecorr.core.errors import FormatError
from pupil_gazecorr.diagnose.tables import read_accuracy_table

HEADER = "device,wearer,distance_mm,target_x_deg,target_y_deg,offset_x_deg,offset_y_deg"


def _write(tmp_path: Path, text: str, name: str = "t.csv") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_pinned_table_reads_required_and_optional_columns(tmp_path):
    p = _write(tmp_path, HEADER + ",n,sd_x_deg,sd_y_deg,relative\n"
               "invisible,w1,500,0,0,-2.5,0.3,40,0.4,0.5,0\n"
               "Neon,w2,1000,5,-3,0.1,-0.2,,,,\n")
    t = read_accuracy_table(p)
    assert len(t) == 2 and t.form == "pinned"
    assert t.device.tolist() == ["invisible", "neon"]
    assert t.n[0] == 40 and math.isnan(t.n[1]) and not t.relative.any()
    np.testing.assert_allclose(t.standard_error_deg()[0], [0.4 / math.sqrt(40), 0.5 / math.sqrt(40)])
    # the target sits on the plane z = distance in its stated direction
    np.testing.assert_allclose(t.targets_mm[1], [1000 * math.tan(math.radians(5)),
                                                  1000 * math.tan(math.radians(-3)), 1000])
    assert read_accuracy_table(p, device="neon").wearer.tolist() == ["w2"]


@pytest.mark.parametrize("row, needle", [
    ("pupil,w1,500,0,0,1,1", "line 2, column 'device': unknown device 'pupil'"),
    ("invisible,w1,abc,0,0,1,1", "line 2, column 'distance_mm': expected a number"),
    ("invisible,w1,-5,0,0,1,1", "line 2, column 'distance_mm': -5 is outside"),
    ("invisible,w1,500,0,0,nan,1", "line 2, column 'offset_x_deg': expected a finite number"),
    ("invisible,,500,0,0,1,1", "line 2, column 'wearer': empty"),
    ("invisible,w1,500,0,0,1", "line 2: 6 fields, the header has 7"),
])
def test_pinned_table_bad_values_are_one_line_errors_naming_line_and_column(tmp_path, row, needle):
    p = _write(tmp_path, HEADER + "\n" + row + "\n")
    with pytest.raises(FormatError) as exc:
        read_accuracy_table(p)
    msg = str(exc.value)
    assert needle in msg and str(p) in msg and "\n" not in msg


def test_relative_flag_and_missing_columns_are_checked(tmp_path):
    p = _write(tmp_path, HEADER + ",relative\ninvisible,w1,500,0,0,1,1,2\n")
    with pytest.raises(FormatError, match="column 'relative': expected 0 or 1"):
        read_accuracy_table(p)
    p = _write(tmp_path, "device,wearer,distance_mm\ninvisible,w1,500\n")
    with pytest.raises(FormatError, match="missing column.*target_x_deg"):
        read_accuracy_table(p)


def test_walking_long_form_becomes_one_relative_row_per_bin(shared_data):
    t = read_accuracy_table(shared_data / "parallax-walking" / "offset_vs_distance.csv")
    assert t.form == "walking" and len(t) == 40 and t.relative.all()
    inv = t.select(t.device == "invisible")
    assert len(inv) == 20 and np.all(np.diff(inv.distance_mm) > 0)
    # bin 1 of Invisible: horizontal −13.148 (IQR −17.232…−11.202), vertical −1.243
    assert inv.offset_x_deg[0] == pytest.approx(-13.148)
    assert inv.offset_y_deg[0] == pytest.approx(-1.243)
    assert inv.sd_x_deg[0] == pytest.approx((17.232 - 11.202) / 1.349)
    assert inv.n[0] == 12 and inv.median
    assert np.all(inv.target_x_deg == 0)


def test_walking_form_needs_both_components_of_every_bin(tmp_path):
    head = "device,component,bin,distance_mm,offset_median_deg,offset_q25_deg,offset_q75_deg,n_wearers\n"
    p = _write(tmp_path, head + "neon,horizontal,1,100,1,0,2,12\n")
    with pytest.raises(FormatError, match="bin 1 has no vertical row"):
        read_accuracy_table(p)
    p = _write(tmp_path, head + "neon,horizontal,1,100,1,2,0,12\n")
    with pytest.raises(FormatError, match="line 2, column 'offset_q75_deg'"):
        read_accuracy_table(p)


GV_HEADER = ("marker_interval\ttype\ttarget\torder\tacc_x\tacc_y\tacc\tstd_x\tstd_y\tstd\t"
             "plane_distance\tvideo_target_direction_x\tvideo_target_direction_y\n")
GV_UNITS = ("validation episode number\tgaze data type\tvalidation target ID\torder\t"
            "accuracy azimuth\taccuracy elevation\taccuracy\tsd x\tsd y\tsd\tdistance\t"
            "target az\ttarget el\n")


def test_glassesvalidator_data_quality_is_mapped_to_our_convention(tmp_path):
    p = _write(tmp_path, GV_HEADER + GV_UNITS +
               "1\tpose_vidpos_ray\t1\t1\t1.5\t0.5\t1.58\t0.2\t0.3\t0.36\t650\t10\t5\n"
               "1\tpose_vidpos_homography\t1\t1\t9\t9\t9\t0.2\t0.3\t0.36\t650\t10\t5\n"
               "1\tpose_vidpos_ray\t2\t2\tnan\tnan\tnan\tnan\tnan\tnan\t650\t0\t0\n",
               "dataQuality.tsv")
    t = read_accuracy_table(p, device="invisible", wearer="p01")
    assert t.form == "glassesvalidator" and len(t) == 1    # the nan target has no gaze
    assert t.offset_x_deg[0] == 1.5 and t.offset_y_deg[0] == -0.5   # elevation is up
    assert t.distance_mm[0] == 650 and t.wearer[0] == "p01" and not t.relative[0]
    # Fick (az 10°, el 5° up) → θ = 10°, φ = atan2(−sin 5°, cos 5° cos 10°) (y down)
    assert t.target_x_deg[0] == pytest.approx(10.0)
    el, az = math.radians(5), math.radians(10)
    assert t.target_y_deg[0] == pytest.approx(math.degrees(math.atan2(-math.sin(el),
                                                                      math.cos(el) * math.cos(az))))
    t2 = read_accuracy_table(p, device="invisible", gv_type="pose_vidpos_homography")
    assert t2.offset_x_deg[0] == 9
    with pytest.raises(FormatError, match="types present: pose_vidpos_homography, pose_vidpos_ray"):
        read_accuracy_table(p, device="invisible", gv_type="pose_left_eye")
    with pytest.raises(FormatError, match="give --device"):
        read_accuracy_table(p)


def test_glassesvalidator_without_plane_distance_needs_the_viewing_distance(tmp_path):
    head = GV_HEADER.replace("\tplane_distance", "")
    p = _write(tmp_path, head + "1\tpose_vidpos_ray\t1\t1\t1\t1\t1.4\t0.1\t0.1\t0.14\t0\t0\n",
               "dataQuality.tsv")
    with pytest.raises(FormatError, match="--distance-mm"):
        read_accuracy_table(p, device="neon")
    t = read_accuracy_table(p, device="neon", distance_mm=700.0)
    assert t.distance_mm[0] == 700.0 and t.wearer[0] == tmp_path.name
