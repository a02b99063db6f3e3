"""``ocbf-traffic animate``: a recorded run as a top-down animation (GIF or MP4).

Every vehicle in the CZ is drawn as a rectangle of its length at its recorded position and
heading on its lane (``steps.parquet`` and the net's lane shapes), coloured by what drives
it (:mod:`ocbf_traffic.cosim.appearance`); the CZ's entry and exit lines and its conflict
points are marked, the clock and the counts sit in a corner, and an optional time-space
panel shows every vehicle's path coordinate over time with the current instant. GIFs are
written with Pillow, MP4s with the ffmpeg that the ``imageio-ffmpeg`` wheel ships; each
frame redraws only the vehicles, the clock and the time cursor over a copy of the rest.
"""

from __future__ import annotations

import argparse
import math
import os
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection, PolyCollection  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from PIL import Image  # noqa: E402

from ocbf_traffic.cosim import appearance  # noqa: E402
from ocbf_traffic.cosim.runner import geometry_of  # noqa: E402
from ocbf_traffic.errors import UserError  # noqa: E402
from ocbf_traffic.sim.geometry import lane_shapes  # noqa: E402
from ocbf_traffic.sim.traffic import PathTable  # noqa: E402
from ocbf_traffic.study.results import read_run  # noqa: E402

#: Width of a drawn vehicle (m); its length is the scenario's ``vehicle.length_m``.
VEHICLE_WIDTH_M = 1.8
FORMATS = (".gif", ".mp4")
#: A GIF keeps every frame in memory until it is written (about 1.4 MB a frame at the
#: default size: a 600 s run at 10 fps took 8 GB and 9 minutes); longer animations are MP4s.
MAX_GIF_FRAMES = 2000


@dataclass
class Frames:
    """The vehicles of every recorded step, placed on the plane."""

    times: np.ndarray          # (n_steps,) recorded step times
    first: np.ndarray          # (n_steps + 1,) row range of each step in the arrays below
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    code: np.ndarray           # appearance category per row
    path_x: np.ndarray         # path coordinate x_m per row (time-space panel)
    veh: np.ndarray            # vehicle code per row


class Animator:
    """Draws one frame of a run at a time; :meth:`save` renders them all to a file."""

    def __init__(self, run_dir: str | Path, *, start: float | None = None,
                 end: float | None = None, fps: float = 10.0, speed: float = 1.0,
                 timespace: bool = False, size_in: float = 6.0, dpi: int = 100,
                 zoom_m: float | None = None):
        res = read_run(run_dir)
        sc = res.scenario()
        if len(res.steps) == 0:
            raise UserError(f"run {str(run_dir)!r} recorded no vehicle in the CZ: nothing to draw")
        for name, value in (("--fps", fps), ("--speed", speed), ("--zoom", zoom_m or 1.0),
                            ("--size", size_in), ("--dpi", dpi)):
            if not (math.isfinite(value) and value > 0):
                raise UserError(f"{name} {value!r}: must be a number > 0")
        t_all = res.steps["time_s"].to_numpy()
        t0, t1 = float(t_all.min()), float(t_all.max())
        start = t0 if start is None else float(start)
        end = t1 if end is None else float(end)
        if not (t0 - 1e-9 <= start < end <= t1 + 1e-9):
            raise UserError(f"--start {start:g} / --end {end:g}: need {t0:g} <= start < end <= "
                            f"{t1:g} (the recorded steps of {str(run_dir)!r})")
        self.sc, self.start, self.end, self.fps, self.speed = sc, start, end, fps, speed
        #: the simulated time of each frame
        self.frame_times = start + np.arange(int(math.floor((end - start) * fps / speed
                                                            + 1e-9)) + 1) * speed / fps
        geom = geometry_of(sc)
        self.shapes = lane_shapes(geom.net_file)
        self.frames = _place(res.steps, geom, self.shapes, sc.dt)
        self.length = sc.vehicle.length_m
        self.zoom_m = zoom_m
        self._build_figure(geom, res, timespace, size_in, dpi)

    # -- figure ----------------------------------------------------------------------------
    def _build_figure(self, geom, res, timespace: bool, size_in: float, dpi: int) -> None:
        polys, points = appearance.cz_marks(geom, self.shapes)
        ncols = 2 if timespace else 1
        self.fig = plt.figure(figsize=(size_in * (1.9 if timespace else 1.0), size_in), dpi=dpi)
        ax = self.fig.add_axes([0.0, 0.0, 1.0 / ncols, 1.0])
        ax.set_aspect("equal")
        ax.axis("off")
        xy = np.array([p for _, shape, _ in polys for p in shape])
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        mid = 0.5 * (lo + hi)
        if points:  # centre on the conflict points: the junction
            mid = np.mean([(p[1], p[2]) for p in points], axis=0)
        half = self.zoom_m if self.zoom_m else 0.5 * max(hi - lo) + 15.0
        ax.set_xlim(mid[0] - half, mid[0] + half)
        ax.set_ylim(mid[1] - half, mid[1] + half)
        # lanes as grey bands of their width (points per metre from the axes' extent)
        pts_per_m = size_in * 72.0 / ncols / (2 * half)
        lanes = list(self.shapes.shapes)
        ax.add_collection(LineCollection([self.shapes.shapes[ln] for ln in lanes],
                                         linewidths=[self.shapes.widths[ln] * pts_per_m
                                                     for ln in lanes],
                                         colors="0.82", capstyle="butt", zorder=1))
        ax.add_collection(PolyCollection(list(self.shapes.junctions), facecolors="0.82",
                                         edgecolors="none", zorder=1))
        ax.add_collection(PolyCollection([shape for _, shape, _ in polys],
                                         facecolors=[np.array(c) / 255 for *_, c in polys],
                                         zorder=2))
        if points:
            ax.scatter([p[1] for p in points], [p[2] for p in points], s=12, marker="x",
                       c=[np.array(p[3]) / 255 for p in points], linewidths=1, zorder=3)
        shown = sorted(set(np.unique(self.frames.code).tolist()))
        ax.legend(handles=[Patch(color=np.array(appearance.CATEGORIES[c][1]) / 255,
                                 label=appearance.CATEGORIES[c][0]) for c in shown],
                  loc="lower right", fontsize=7, framealpha=0.8)
        if timespace:
            ts = self.fig.add_axes([0.6, 0.16, 0.37, 0.74])
            f = self.frames
            ts.scatter(np.repeat(f.times, np.diff(f.first)), f.path_x, s=1.5,
                       c=appearance.rgba(f.code), linewidths=0)
            ts.set_xlim(self.start, self.end)
            ts.set_xlabel("time (s)")
            ts.set_ylabel("x along the path (m)")
            ts.set_title(f"{self.sc.name} [{res.summary.get('controller', '')}]", fontsize=9)
        # What moves is drawn over a copy of the rest, rendered once (blitting): a frame
        # costs the vehicles, not the lanes and the time-space scatter.
        self.vehicles = PolyCollection([], edgecolors="none", antialiased=False, zorder=4,
                                       animated=True)
        ax.add_collection(self.vehicles)
        self.clock = ax.text(0.02, 0.98, "", transform=ax.transAxes, va="top", ha="left",
                             fontsize=9, family="monospace", animated=True,
                             bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none"})
        self.ax = ax
        self.now_line = ts.axvline(self.start, color="k", lw=0.8, animated=True) \
            if timespace else None
        self.fig.canvas.draw()
        self._background = self.fig.canvas.copy_from_bbox(self.fig.bbox)

    def draw(self, i: int) -> np.ndarray:
        """Frame ``i`` (the recorded step at or just before its time) as an RGB array."""
        t = float(self.frame_times[i])
        f = self.frames
        k = int(np.clip(np.searchsorted(f.times, t + 1e-9, side="right") - 1, 0,
                        len(f.times) - 1))
        rows = slice(f.first[k], f.first[k + 1])
        self.vehicles.set_verts(self.rectangles(rows))
        codes = f.code[rows]
        self.vehicles.set_facecolors(appearance.rgba(codes))
        counts = np.bincount(codes, minlength=len(appearance.CATEGORIES))
        ocbf = int(counts[appearance.TRACKING:appearance.INFEASIBLE + 1].sum())
        self.clock.set_text(f"t = {f.times[k]:7.1f} s\nin CZ {len(codes):4d}\n"
                            f"OCBF  {ocbf:4d}\ninfeas{counts[appearance.INFEASIBLE]:4d}")
        canvas = self.fig.canvas
        canvas.restore_region(self._background)
        self.ax.draw_artist(self.vehicles)
        self.ax.draw_artist(self.clock)
        if self.now_line is not None:
            self.now_line.set_xdata([t, t])
            self.now_line.axes.draw_artist(self.now_line)
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    def rectangles(self, rows: slice) -> np.ndarray:
        """(n, 4, 2) corners of the vehicles of ``rows``: the front bumper at the recorded
        position (SUMO's convention), the body behind it along the heading."""
        f = self.frames
        c, s = np.cos(f.heading[rows]), np.sin(f.heading[rows])
        front = np.stack([f.x[rows], f.y[rows]], axis=1)
        along = np.stack([c, s], axis=1)
        across = np.stack([-s, c], axis=1) * (VEHICLE_WIDTH_M / 2)
        back = front - along * self.length
        return np.stack([front - across, front + across, back + across, back - across], axis=1)

    def save(self, out: str | Path, progress: bool = False) -> Path:
        """Render every frame to ``out`` (``.gif`` or ``.mp4``)."""
        out = Path(out)
        if out.suffix.lower() not in FORMATS:
            raise UserError(f"--out {str(out)!r}: the file must end in {' or '.join(FORMATS)}")
        if not out.parent.exists():
            raise UserError(f"--out {str(out)!r}: folder {str(out.parent)!r} does not exist")
        if out.suffix.lower() == ".gif" and len(self.frame_times) > MAX_GIF_FRAMES:
            raise UserError(f"--out {str(out)!r}: {len(self.frame_times)} frames, a GIF holds "
                            f"at most {MAX_GIF_FRAMES} (all in memory); write an .mp4, or "
                            "shorten --start/--end or lower --fps")
        # a hidden partial file, renamed when complete
        part = out.with_name(f".{out.stem}.{os.getpid()}.partial{out.suffix}")
        n = len(self.frame_times)
        try:
            with _bar(progress, n) as tick:
                if out.suffix.lower() == ".gif":
                    # 256 colours a frame: a GIF holds all frames until it is written
                    frames = []
                    for i in range(n):
                        frames.append(Image.fromarray(self.draw(i)).quantize(256))
                        tick()
                    frames[0].save(part, format="GIF", save_all=True, append_images=frames[1:],
                                   duration=round(1000 / self.fps), loop=0)
                else:
                    import imageio_ffmpeg

                    first = _even(self.draw(0))
                    h, w = first.shape[:2]
                    video = imageio_ffmpeg.write_frames(
                        str(part), (w, h), fps=self.fps, codec="libx264",
                        pix_fmt_out="yuv420p", macro_block_size=2, output_params=["-f", "mp4"])
                    video.send(None)
                    for i in range(n):
                        video.send((first if i == 0 else _even(self.draw(i))).tobytes())
                        tick()
                    video.close()
            os.replace(part, out)
        finally:
            part.unlink(missing_ok=True)
            plt.close(self.fig)
        return out


def _even(rgb: np.ndarray) -> np.ndarray:
    """Pad a frame to even width and height (H.264 in yuv420p needs them)."""
    h, w = rgb.shape[:2]
    return np.ascontiguousarray(np.pad(rgb, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge"))


def _place(steps, geom, shapes, dt: float) -> Frames:
    """Positions on the plane of every recorded row, grouped by step."""
    table = PathTable.from_geometry(geom)
    steps = steps.sort_values(["time_s", "veh_id"], kind="stable")
    lanes = steps["lane"].astype(str).tolist()
    path = np.array([table.code[p] for p in steps["path"].astype(str)], dtype=np.int64)
    lane_pos = steps["x_m"].to_numpy() - table.lanes.locate[path, table.lane_codes(lanes)]
    x, y, heading = shapes.place(lanes, lane_pos)
    if "qp_status" in steps:
        code = appearance.categories(steps["qp_status"].to_numpy(),
                                     steps["active_constraints"].to_numpy())
    else:
        code = np.zeros(len(steps), dtype=np.int8)
    t = steps["time_s"].to_numpy()
    idx = np.round(t / dt).astype(np.int64)
    change = np.flatnonzero(np.diff(idx)) + 1
    first = np.concatenate(([0], change, [len(t)]))
    veh = steps["veh_id"].astype("category").cat.codes.to_numpy()
    return Frames(t[first[:-1]], first, x, y, heading, code, steps["x_m"].to_numpy(), veh)


class _bar:
    """A rich progress bar (or nothing) over the rendered frames."""

    def __init__(self, enabled: bool, total: int):
        self.enabled, self.total = enabled, total

    def __enter__(self):
        if not self.enabled:
            return lambda: None
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        self.p = Progress(TextColumn("rendering"), BarColumn(), TextColumn(
            "{task.completed}/{task.total} frames"), TimeRemainingColumn(), transient=True)
        self.p.start()
        task = self.p.add_task("frames", total=self.total)
        return lambda: self.p.advance(task)

    def __exit__(self, *exc) -> None:
        if self.enabled:
            self.p.stop()


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``ocbf-traffic animate``."""
    p.add_argument("run_dir", help="a run folder (ocbf-traffic run --out)")
    p.add_argument("--out", required=True, help="FILE.gif or FILE.mp4")
    p.add_argument("--start", type=float, help="first simulated second (default: the first "
                   "recorded step)")
    p.add_argument("--end", type=float, help="last simulated second (default: the last)")
    p.add_argument("--fps", type=float, default=10.0, help="frames per second (default 10)")
    p.add_argument("--speed", type=float, default=1.0,
                   help="simulated seconds per second of video (default 1: real time)")
    p.add_argument("--timespace", action="store_true", help="a time-space panel beside the map")
    p.add_argument("--zoom", type=float, metavar="M",
                   help="half-width of the map around the junction in metres (default: the "
                   "whole CZ)")
    p.add_argument("--size", type=float, default=6.0, help="map size in inches (default 6)")
    p.add_argument("--dpi", type=int, default=100, help="pixels per inch (default 100)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def cmd_animate(args: argparse.Namespace) -> int:
    """``ocbf-traffic animate``."""
    import sys

    a = Animator(args.run_dir, start=args.start, end=args.end, fps=args.fps, speed=args.speed,
                 timespace=args.timespace, size_in=args.size, dpi=args.dpi, zoom_m=args.zoom)
    out = a.save(args.out, progress=sys.stderr.isatty() and not args.no_progress)
    print(f"wrote {out} ({len(a.frame_times)} frames, {a.start:g}-{a.end:g} s at "
          f"{a.fps:g} fps, x{a.speed:g}; {out.stat().st_size / 1024:.0f} kB)")
    return 0
