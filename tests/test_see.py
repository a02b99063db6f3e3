"""See it: a run watched live in sumo-gui gives the same outputs, its screenshot is a real
image; a recorded run becomes an animation with the vehicles where they were recorded."""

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


def test_gui_options_are_checked():
    r = cli("run", "merging", "--gui-screenshot", "x.png", "--duration", "5")
    assert r.returncode == 2 and "needs --gui" in r.stderr
    for cmd in (["compare", "merging"], ["sweep", "scenarios/sweeps/demand-merging.toml"]):
        r = cli(*cmd, "--gui")
        assert r.returncode == 2 and "run SCENARIO --gui" in r.stderr, r.stderr
        assert "Traceback" not in r.stderr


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


def test_lane_positions_agree_with_sumolib():
    """LaneShapes.place against sumolib's own shape walk (positions along the shape, SUMO's
    lane lengths scaled to it) on every lane of the three networks."""
    import sumolib
    from sumolib.geomhelper import positionAtShapeOffset

    from ocbf_traffic.scenario.networks import net_file as default_net_file
    from ocbf_traffic.sim.geometry import lane_shapes

    rng = np.random.default_rng(1)
    for name in ("merging", "roundabout", "intersection"):
        f = default_net_file(name)
        shapes = lane_shapes(f)
        net = sumolib.net.readNet(str(f), withInternal=True)
        lanes = list(shapes.shapes)
        pick = [lanes[i] for i in rng.integers(0, len(lanes), 200)]
        pos = np.array([rng.uniform(0, net.getLane(ln).getLength()) for ln in pick])
        x, y, _ = shapes.place(pick, pos)
        for ln, p, xi, yi in zip(pick, pos, x, y, strict=True):
            lane = net.getLane(ln)
            shape = lane.getShape()
            length = sum(np.hypot(b[0] - a[0], b[1] - a[1])
                         for a, b in zip(shape, shape[1:], strict=False))
            want = positionAtShapeOffset(shape, p * length / lane.getLength())
            assert np.hypot(xi - want[0], yi - want[1]) < 1e-6, (name, ln, p)
