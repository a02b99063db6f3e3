"""See it: a run watched live in sumo-gui gives the same outputs, its screenshot is a real
image (the animation of a recorded run: tests/study/test_animate.py)."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

import ocbf_traffic as ot
from ocbf_traffic.cosim import appearance
from tests.conftest import cli


@pytest.mark.parametrize("scenario", ["merging", "roundabout", "intersection"])
def test_the_gui_run_gives_the_same_outputs_and_a_screenshot(scenario, display, tmp_path):
    args = ["--duration", "25", "--set", "demand.scale=2", "--seed", "3", "--no-progress"]
    shot = tmp_path / "shot.png"
    gui = cli("run", scenario, *args, "--gui", "--gui-screenshot", str(shot),
              "--out", str(tmp_path / "gui"))
    assert gui.returncode == 0, gui.stderr[-2000:]
    plain = cli("run", scenario, *args, "--out", str(tmp_path / "plain"))
    assert plain.returncode == 0, plain.stderr[-2000:]
    assert ot.diff_runs(tmp_path / "gui", tmp_path / "plain").empty
    img = Image.open(shot)
    assert img.size == (1280, 960)
    px = np.asarray(img.convert("RGB")).reshape(-1, 3)
    assert len(np.unique(px, axis=0)) > 5  # a drawing, not a blank frame
    # the CZ entry lines are drawn in their colour
    assert (np.abs(px.astype(int) - appearance.CZ_ENTRY[:3]).sum(axis=1) < 30).any()
