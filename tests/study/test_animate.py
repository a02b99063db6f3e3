"""``ocbf-traffic animate``: a recorded run becomes an animation with the vehicles where
they were recorded."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from PIL import Image

import ocbf_traffic as ot
from ocbf_traffic.cosim import appearance
from ocbf_traffic.study.animate import Animator
from tests.conftest import cli


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A short OCBF run of the intersection with traffic (the animation's input)."""
    out = tmp_path_factory.mktemp("rec") / "run"
    sc = ot.load_scenario("intersection", {"demand.scale": 2.0}, controller="ocbf",
                          duration=30.0, seed=4)
    ot.run(sc, out)
    return out


def test_the_animation_has_its_frames_and_the_vehicles_where_recorded(recorded, tmp_path):
    a = Animator(recorded, start=20.0, end=24.0, fps=5, size_in=8.0, dpi=100, zoom_m=150.0)
    assert len(a.frame_times) == 21
    steps = ot.read_run(recorded).steps
    f, seen = a.frames, 0
    for i in (0, 10, 20):  # drawn frames: each vehicle's colour inside its rectangle
        img = a.draw(i).astype(int)
        k = int(np.searchsorted(f.times, a.frame_times[i] + 1e-9, side="right") - 1)
        rows = slice(f.first[k], f.first[k + 1])
        # the frame shows the vehicles recorded at that step, no more, no fewer
        assert np.isclose(f.times[k], a.frame_times[i])
        assert len(steps[np.isclose(steps["time_s"], f.times[k])]) == rows.stop - rows.start
        pix = a.ax.transData.transform(a.rectangles(rows).mean(axis=1))
        h = img.shape[0]
        for (px, py), code in zip(pix, f.code[rows], strict=True):
            col, row = int(round(px)), int(round(h - py))
            if not (2 <= col < img.shape[1] - 2 and 2 <= row < h - 2):
                continue  # outside the zoomed view
            want = np.array(appearance.CATEGORIES[code][1][:3])
            patch = img[row - 1:row + 2, col - 1:col + 2].reshape(-1, 3)
            assert (np.abs(patch - want).sum(axis=1) < 40).any(), (i, code, patch)
            seen += 1
    assert seen >= 10


@pytest.mark.slow
@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_animate_command_writes_the_file(recorded, tmp_path, suffix):
    out = tmp_path / f"a{suffix}"
    r = cli("animate", str(recorded), "--start", "10", "--end", "13", "--fps", "5",
            "--timespace", "--out", str(out))
    assert r.returncode == 0, r.stderr[-2000:]
    assert "16 frames" in r.stdout
    if suffix == ".gif":
        im = Image.open(out)
        assert im.n_frames == 16
    else:
        assert out.read_bytes()[4:8] == b"ftyp"  # an MP4 container
    assert not list(tmp_path.glob(".*partial*"))


@pytest.mark.slow
def test_animate_rejects_bad_input(recorded, tmp_path):
    for args, msg in ((["--out", str(tmp_path / "a.avi")], "must end in"),
                      (["--out", str(tmp_path / "a.gif"), "--start", "50"], "--start 50"),
                      (["--out", str(tmp_path / "a.gif"), "--fps", "0"], "--fps 0"),
                      (["--out", str(tmp_path / "no" / "a.gif")], "does not exist"),
                      (["--out", str(tmp_path / "a.gif"), "--fps", "200"], "write an .mp4")):
        r = cli("animate", str(recorded), *args)
        assert r.returncode == 2 and msg in r.stderr, (args, r.stderr)
        assert "Traceback" not in r.stderr
    r = cli("animate", str(tmp_path / "nope"), "--out", str(tmp_path / "a.gif"))
    assert r.returncode == 2 and "does not exist" in r.stderr
    # a run folder without steps.parquet, and an empty time window
    broken = tmp_path / "broken"
    shutil.copytree(recorded, broken)
    (broken / "steps.parquet").unlink()
    r = cli("animate", str(broken), "--out", str(tmp_path / "a.gif"))
    assert r.returncode == 2 and "steps.parquet is missing" in r.stderr, r.stderr
    r = cli("animate", str(recorded), "--start", "12", "--end", "12", "--out",
            str(tmp_path / "a.gif"))
    assert r.returncode == 2 and "start < end" in r.stderr, r.stderr
    assert not (tmp_path / "a.gif").exists()
