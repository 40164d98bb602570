"""MarkerLayout: where the markers are in the screen frame, and its JSON form and errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pupil_gazecorr.core.errors import FormatError
from pupil_gazecorr.screen import CORNER_ROLES, MarkerLayout


def test_default_layout_is_a_24_inch_monitor_with_60mm_markers_inset_one_cell(layout):
    assert (layout.screen_width_mm, layout.screen_height_mm, layout.marker_mm) == (530, 300, 60)
    assert layout.dictionary == "DICT_4X4_50" and layout.ids == (0, 1, 2, 3)
    assert layout.module_mm == pytest.approx(10.0) and layout.inset_mm == pytest.approx(10.0)


def test_markers_sit_in_the_corners_of_the_screen_frame_u_right_v_down(layout):
    c = layout.marker_corners_mm()
    assert c.shape == (4, 4, 3) and np.all(c[..., 2] == 0)
    # Top-left marker: its own top-left corner is inset from the screen's top-left corner.
    np.testing.assert_allclose(c[0, 0, :2], (-265 + 10, -150 + 10))
    # Bottom-right marker: its own bottom-right corner is inset from the screen's corner.
    np.testing.assert_allclose(c[2, 2, :2], (265 - 10, 150 - 10))
    centres = layout.marker_centers_mm()
    signs = np.sign(centres)
    np.testing.assert_array_equal(signs, [[-1, -1], [1, -1], [1, 1], [-1, 1]])  # TL TR BR BL
    # ArUco corner order, clockwise as the viewer sees it (v down): TL, TR, BR, BL.
    np.testing.assert_allclose(c[1, 1, :2] - c[1, 0, :2], (60, 0))
    np.testing.assert_allclose(c[1, 3, :2] - c[1, 0, :2], (0, 60))


def test_object_points_follow_the_requested_ids(layout):
    pts = layout.object_points([2, 0])
    np.testing.assert_allclose(pts[:4], layout.marker_corners_mm()[2])
    np.testing.assert_allclose(pts[4:], layout.marker_corners_mm()[0])


def test_layout_round_trips_through_dict_and_json(tmp_path):
    lay = MarkerLayout.for_screen(600, 340, dictionary="DICT_5X5_100", ids=(10, 11, 12, 13))
    assert MarkerLayout.from_dict(lay.to_dict()) == lay
    path = tmp_path / "layout.json"
    lay.to_json(path)
    assert MarkerLayout.from_json(path) == lay
    assert json.loads(path.read_text())["corner_roles"] == list(CORNER_ROLES)
    assert not list(tmp_path.glob("*.tmp"))  # atomic write leaves no temp file


def test_for_screen_picks_a_fifth_of_the_short_side_and_one_cell_inset():
    lay = MarkerLayout.for_screen(340, 190)
    assert lay.marker_mm == pytest.approx(38.0) and lay.inset_mm == pytest.approx(38.0 / 6)


@pytest.mark.parametrize(("data", "message"), [
    ({"ids": [0, 1, 2]}, "key 'ids'"),
    ({"ids": [0, 1, 2, "3"]}, "key 'ids'"),
    ({"marker_mm": "sixty"}, "key 'marker_mm'"),
    ({"screen_width_mm": True}, "key 'screen_width_mm'"),
    ({"dictionary": "DICT_9X9_7"}, "unknown ArUco dictionary"),
    ({"dictionary": 5}, "key 'dictionary'"),
    ({"ids": [0, 1, 2, 99]}, "0..49"),
    ({"ids": [0, 1, 1, 2]}, "distinct"),
    ({"marker_mm": 200}, "do not fit"),
    ({"marker_mm": -5}, "positive"),
    ({"schema": "gazecorr.marker_layout/9"}, "key 'schema'"),
    ({"marker_size": 60}, "unknown key"),
    ({"corner_roles": ["bottom_left", "top_left", "top_right", "bottom_right"]}, "corner_roles"),
])
def test_bad_layout_dicts_get_an_error_naming_the_key(data, message):
    with pytest.raises(FormatError, match=message):
        MarkerLayout.from_dict(data, where="layout.json")


def test_layout_json_errors_name_the_file_line_and_column(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text('{"marker_mm": 60,\n "ids": [0, 1, 2, 3],,}')
    with pytest.raises(FormatError, match=r"bad\.json: bad JSON at line 2, column"):
        MarkerLayout.from_json(path)
    with pytest.raises(FormatError, match="missing.json"):
        MarkerLayout.from_json(tmp_path / "missing.json")
    path.write_text("[1, 2]")
    with pytest.raises(FormatError, match="expected a JSON object"):
        MarkerLayout.from_json(path)


def test_marker_cells_match_opencvs_dictionary(layout):
    cells = layout.marker_cells(0)
    assert cells.shape == (6, 6)
    assert cells[0].all() and cells[-1].all() and cells[:, 0].all() and cells[:, -1].all()
