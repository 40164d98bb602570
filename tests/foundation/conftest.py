"""Foundation test fixtures: one simulated paper experiment (seed 0) per session."""

from __future__ import annotations

from pathlib import Path

import pytest

from pupil_gazecorr.core.dataset import read_dataset, read_truth
from pupil_gazecorr.evaluation import EvalContext, evaluate
from pupil_gazecorr.sim.protocols import simulate_paper


@pytest.fixture(scope="session")
def paper_dir(tmp_path_factory) -> Path:
    """``robot/`` and ``desk/`` of the default simulated experiment, seed 0."""
    out = tmp_path_factory.mktemp("paper")
    simulate_paper(out, seed=0, progress=False)
    return out


@pytest.fixture(scope="session")
def paper_result(paper_dir: Path) -> dict:
    """``evaluate`` of the built-in methods on the default cohort (seed 0)."""
    desk, robot = read_dataset(paper_dir / "desk"), read_dataset(paper_dir / "robot")
    ctx = EvalContext(robot, read_truth(paper_dir / "desk"))
    return evaluate(desk, ["baseline", "corpara", "baseline_wearer", "corpara_wearer", "oracle"],
                    ctx)
