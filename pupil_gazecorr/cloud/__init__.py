"""Pupil Cloud recordings, offline: the export format (:mod:`.format`), the screen pose in
each video frame (:mod:`.poses`), the correction of every gaze row (:mod:`.correct`) and
its command line (:mod:`.cli`)."""

from .correct import ADDED_COLUMNS, OUTPUT_NAME, correct_export, correct_recording
from .format import CloudExport, CloudGaze, read_export, read_gaze_csv, write_export
from .poses import POSE_JOURNAL, match_poses, video_poses

__all__ = ["ADDED_COLUMNS", "OUTPUT_NAME", "POSE_JOURNAL", "CloudExport", "CloudGaze",
           "correct_export", "correct_recording", "match_poses", "read_export", "read_gaze_csv",
           "video_poses", "write_export"]
