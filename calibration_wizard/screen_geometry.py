"""Physical screen size, measured by the wearer and remembered per screen.

The page shows a rectangle that the wearer resizes until a credit card (ISO/IEC 7810 ID-1,
85.60 × 53.98 mm) held against the screen covers it exactly; its width in CSS pixels gives
millimetres per CSS pixel, and with the screen's size in CSS pixels the physical size of the
active area. The wearer may instead type the size. Saved as atomic JSON in the config dir
(``$GAZECORR_CONFIG_DIR`` or the platform's user config dir), one entry per screen key.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, NamedTuple

from pupil_gazecorr.core.atomic import atomic_write_json, read_json
from pupil_gazecorr.core.errors import FormatError

CARD_W_MM = 85.60
CARD_H_MM = 53.98
FILE_NAME = "screens.json"


class ScreenGeometry(NamedTuple):
    """A screen's active area: pixels (CSS) and millimetres.

    Attributes
    ----------
    key : which screen ("WxH@dpr" of the CSS screen, or a name the user gives).
    width_px, height_px : size of the active area in CSS pixels.
    mm_per_px : millimetres per CSS pixel (same horizontally and vertically).
    method : "credit-card", "entered" or "default".
    """

    key: str
    width_px: int
    height_px: int
    mm_per_px: float
    method: str = "credit-card"

    @property
    def width_mm(self) -> float:
        return self.width_px * self.mm_per_px

    @property
    def height_mm(self) -> float:
        return self.height_px * self.mm_per_px

    def to_dict(self) -> dict[str, Any]:
        return {**self._asdict(), "width_mm": self.width_mm, "height_mm": self.height_mm}

    @classmethod
    def from_card(cls, key: str, width_px: int, height_px: int, card_width_px: float
                  ) -> ScreenGeometry:
        """From the on-screen card rectangle's width (CSS px) that matched a real card."""
        if not card_width_px > 50:
            raise ValueError(f"card rectangle of {card_width_px} px is too small to measure with")
        return cls(key, int(width_px), int(height_px), CARD_W_MM / float(card_width_px),
                   "credit-card")

    @classmethod
    def from_size_mm(cls, key: str, width_px: int, height_px: int, width_mm: float
                     ) -> ScreenGeometry:
        """From an entered active-area width in mm."""
        if not 50 <= width_mm <= 5000:
            raise ValueError(f"screen width {width_mm} mm is outside 50–5000 mm")
        return cls(key, int(width_px), int(height_px), float(width_mm) / int(width_px), "entered")


def config_dir() -> Path:
    """Where the wizard keeps screens and profiles (``$GAZECORR_CONFIG_DIR`` overrides)."""
    env = os.environ.get("GAZECORR_CONFIG_DIR")
    if env:
        return Path(env)
    from platformdirs import user_config_dir

    return Path(user_config_dir("pupil-gazecorr"))


def _load_all(path: Path) -> dict[str, Any]:
    if not path.exists():
        return {}
    data = read_json(path)
    if not isinstance(data.get("screens", {}), dict):
        raise FormatError(f"{path}: expected an object with a 'screens' mapping")
    return data


def load_screen(key: str, directory: str | Path | None = None) -> ScreenGeometry | None:
    """The saved geometry of screen ``key``, or None when it was never measured."""
    path = Path(directory or config_dir()) / FILE_NAME
    entry = _load_all(path).get("screens", {}).get(key)
    if entry is None:
        return None
    try:
        return ScreenGeometry(key, int(entry["width_px"]), int(entry["height_px"]),
                              float(entry["mm_per_px"]), str(entry.get("method", "entered")))
    except (KeyError, TypeError, ValueError) as exc:
        raise FormatError(f"{path}: screens.{key}: {exc!r}") from exc


def save_screen(geom: ScreenGeometry, directory: str | Path | None = None) -> Path:
    """Store ``geom`` under its key (atomic; other screens are kept)."""
    path = Path(directory or config_dir()) / FILE_NAME
    data = _load_all(path)
    data.setdefault("screens", {})[geom.key] = geom.to_dict()
    atomic_write_json(path, data)
    return path
