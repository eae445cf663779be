"""Canopy peers: sflm against OpenCV StereoSGBM and StereoBM on the same pairs, one run.

Run it through ``bench/run_canopy_peers.sh``, which sets up the virtualenv, builds sflm in
release mode, fetches the optional Aloe pair and forwards its arguments here. See the section
"Canopy peers" of ``bench/README.md`` for what is measured and how to read the tables.

Pairs
-----
* Middlebury *motorcycle* (scikit-image's ``data.stereo_motorcycle()``: left, right and the
  left view's disparity, shipped in the wheel, no download); full size and half size.
* Middlebury *Aloe* (OpenCV's sample data ``aloeL.jpg``, ``aloeR.jpg``, ``aloeGT.png``, from
  Debian's ``opencv-doc`` package; skipped with a note when ``--aloe-dir`` lacks them); full
  size and half size. A plant in front of a far background.
* Frame pairs of sflm's own simulator (``sflm simulate --preset april|june``) at 1 and 3 m/s,
  with per-pixel truth from the recording's ``gt/`` leaf masks and ``depth/`` maps.

For a real pair frame A is the left image and frame B the right one: content moves leftward,
``A(x) = B(x - d)``, with ``d`` the left view's disparity. The simulator's static scene moves
rightward, ``A(x) = B(x + d)``; OpenCV, which only knows ``left(x) = right(x - d)``, gets both
frames mirrored and its disparity is mirrored back.

Metrics
-------
1. Shift accuracy: the share of estimates within 3 px of the truth, over the estimates whose
   truth is valid, an invalid estimate counting as wrong; and the valid share of the same
   estimates. sflm is scored per cell (the truth sampled at the pixel holding the cell centre
   of its CSV), OpenCV per pixel (disparity / 16, negative = invalid) over the pixels every sflm
   profile analyses.
2. Near ("canopy") masks: per pixel, TPR, FPR and accuracy of "near" against the truth, over
   the pixels every sflm profile analyses (its mask is not 128) with a valid truth. sflm's mask
   is ``sflm pair --canopy-shifts LO..HI --mask``; OpenCV's is ``LO <= disparity <= HI``, an
   invalid disparity being "not near", as an invalid sflm cell is.
3. Per-pixel disparity, real pairs: ``sflm pair --disparity`` (a shift per pixel, written as a
   KITTI 16-bit PNG) against the same OpenCV matchers, every pixel with a valid truth scored as
   in 1, and timed in rounds (each method in turn, so that a busy machine weighs on all alike):
   sflm's own ``disparity_time_us`` (the computation alone), OpenCV's ``compute`` call.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import skimage
import skimage.data

from frame_size import FrameSize

REPO_ROOT = Path(__file__).resolve().parent.parent
TIMING_RE = re.compile(r"pair_time_us median=(\S+) min=(\S+)")
DISPARITY_TIMING_RE = re.compile(r"disparity_time_us median=(\S+) min=(\S+)")

# Metric 1: an estimate within this many pixels of the truth is right.
TOLERANCE_PX = 3.0
# The sflm profiles compared: the default (frame B aligned, the background's shifts, the canopy
# decided pixel by pixel, depth and colour), the same on depth alone (`--no-colour`), the cells
# with every refinement (`--full`), the paper's (§3.5), the prototype's 2-D block matcher (§4.1).
SFLM_PROFILES = [
    ("sflm default", []),
    ("sflm default --no-colour", ["--no-colour"]),
    ("sflm full", ["--full"]),
    ("sflm paper", ["--paper"]),
    ("sflm block", ["--mode", "block"]),
]
# Simulated passes: (preset, speed m/s); three pairs from each, spread over the pass.
SIM_CASES = [("april", 1.0), ("april", 3.0), ("june", 1.0), ("june", 3.0)]
SIM_PAIRS = 3
# The simulator's depth maps thresholded into the band: the ceiling of a distance-only mask.
ORACLE = "true depth in band"
SIM_LENGTH_M = 4.0
# The controller's pairing (sflm_core::SearchPlanner defaults): the smallest frame gap up to 8
# at which the canopy's far edge shifts at least 8 px.
MIN_FAR_SHIFT_PX = 8.0
MAX_GAP = 8
# Metric 3: rounds of each method in turn, each round DISPARITY_REPEAT timed calls (sflm's
# `--repeat`, after its own warm-up; OpenCV's after one untimed call).
DISPARITY_ROUNDS = 3
DISPARITY_REPEAT = 10
DISPARITY_METHODS = ["sflm --disparity", "OpenCV SGBM", "OpenCV BM"]


class BenchError(Exception):
    """sflm failed or wrote nothing usable: the run must fail."""


@dataclass
class Frames(FrameSize):
    """One pair of grey frames and its truth, in frame A's pixels."""

    a: np.ndarray  # uint8, H x W
    b: np.ndarray
    # Shift of each pixel of A, px; NaN where unknown.
    truth_px: np.ndarray
    # Truth of "near" per pixel (True near, False not near); None where the truth is unknown.
    near: np.ndarray
    near_known: np.ndarray
    direction: str  # "leftward" or "rightward"
    max_shift_px: int  # sflm's --search 0..MAX, OpenCV's disparity range
    band_px: tuple[float, float]  # shifts that are "near", both ends included
    # Score the truth's own shifts too (the simulator, where "near" is not defined by them).
    oracle: bool = False
    # Frame A in colour (BGR, H x W x 3), given to sflm (its vegetation index reads it); OpenCV
    # matches the grey frames.
    a_colour: np.ndarray | None = None


@dataclass
class Case:
    """A group of pairs scored together (one row of each table per method)."""

    name: str
    pairs: list[Frames]
    threshold_note: str


@dataclass
class Tally:
    """Counts summed over the pairs of a case, for one method."""

    scored: int = 0  # estimates with a valid truth
    right: int = 0  # of those, valid and within TOLERANCE_PX
    valid: int = 0  # of those, valid
    tp: int = 0
    fp: int = 0
    tn: int = 0
    fn: int = 0
    times_ms: list[float] = field(default_factory=list)

    def add_shifts(self, est: np.ndarray, ok: np.ndarray, truth: np.ndarray) -> None:
        known = np.isfinite(truth)
        est, ok, truth = est[known], ok[known], truth[known]
        self.scored += int(known.sum())
        self.valid += int(ok.sum())
        self.right += int((ok & (np.abs(est - truth) <= TOLERANCE_PX)).sum())

    def add_near(self, pred: np.ndarray, truth: np.ndarray) -> None:
        self.tp += int((pred & truth).sum())
        self.fp += int((pred & ~truth).sum())
        self.tn += int((~pred & ~truth).sum())
        self.fn += int((~pred & truth).sum())


@dataclass
class DisparityTally:
    """Metric 3 for one method on one pair: counts over the pixels with a valid truth, and
    each round's median and min time."""

    scored: int = 0
    right: int = 0
    valid: int = 0
    medians_ms: list[float] = field(default_factory=list)
    mins_ms: list[float] = field(default_factory=list)

    def add(self, disp: np.ndarray, truth: np.ndarray) -> None:
        known = np.isfinite(truth)
        est, ok = disp[known], np.isfinite(disp[known])
        self.scored += int(known.sum())
        self.valid += int(ok.sum())
        self.right += int((ok & (np.abs(np.nan_to_num(est) - truth[known]) <= TOLERANCE_PX)).sum())


def pct(num: int, den: int) -> str:
    return "n/a" if den == 0 else f"{100.0 * num / den:.1f}"


# ---------------------------------------------------------------------------------------------
# Pairs


def grey(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY) if rgb.ndim == 3 else rgb


def otsu(values: np.ndarray, bins: int = 256) -> float:
    """The threshold that maximises the between-class variance of ``values`` (Otsu 1979)."""
    hist, edges = np.histogram(values, bins=bins)
    centres = 0.5 * (edges[:-1] + edges[1:])
    w0 = np.cumsum(hist)
    w1 = w0[-1] - w0
    m0 = np.cumsum(hist * centres)
    mu0 = m0 / np.maximum(w0, 1)
    mu1 = (m0[-1] - m0) / np.maximum(w1, 1)
    between = w0 * w1 * (mu0 - mu1) ** 2
    return float(edges[int(np.argmax(between[:-1])) + 1])


def half(img: np.ndarray) -> np.ndarray:
    h, w = img.shape[:2]
    return cv2.resize(img, (w // 2, h // 2), interpolation=cv2.INTER_AREA)


def half_disparity(disp: np.ndarray) -> np.ndarray:
    """2 x 2 blocks: the mean disparity / 2 where all four are known, else NaN."""
    h, w = disp.shape[0] // 2 * 2, disp.shape[1] // 2 * 2
    blocks = disp[:h, :w].reshape(h // 2, 2, w // 2, 2)
    return blocks.mean(axis=(1, 3)) / 2.0  # NaN propagates


def stereo_frames(
    left: np.ndarray, right: np.ndarray, disp: np.ndarray, t_px: float, colour: np.ndarray | None
) -> Frames:
    """A real rectified pair: A = left, B = right, truth = left disparity (NaN unknown)."""
    known = np.isfinite(disp)
    max_shift = int(np.ceil(np.nanmax(disp)))
    return Frames(
        a_colour=colour,
        a=left,
        b=right,
        truth_px=disp,
        near=known & (np.nan_to_num(disp, nan=-1.0) >= t_px),
        near_known=known,
        direction="leftward",
        max_shift_px=max_shift,
        band_px=(t_px, float(max_shift)),
    )


def real_cases(aloe_dir: Path, notes: list[str]) -> list[Case]:
    sources = []
    left, right, disp = skimage.data.stereo_motorcycle()
    disp = np.where(np.isfinite(disp) & (disp > 0), disp, np.nan).astype(np.float64)
    sources.append(("motorcycle", grey(left), grey(right), disp, cv2.cvtColor(left, cv2.COLOR_RGB2BGR)))
    names = [aloe_dir / n for n in ("aloeL.jpg", "aloeR.jpg", "aloeGT.png")]
    if all(p.is_file() for p in names):
        left = cv2.imread(str(names[0]), cv2.IMREAD_GRAYSCALE)
        right = cv2.imread(str(names[1]), cv2.IMREAD_GRAYSCALE)
        gt = cv2.imread(str(names[2]), cv2.IMREAD_UNCHANGED).astype(np.float64)
        # Middlebury 2006 at full size: the grey level is the disparity, 0 unknown.
        colour = cv2.imread(str(names[0]), cv2.IMREAD_COLOR)
        sources.append(("aloe", left, right, np.where(gt > 0, gt, np.nan), colour))
    else:
        notes.append(
            f"Aloe skipped: {aloe_dir} lacks aloeL.jpg/aloeR.jpg/aloeGT.png "
            "(run_canopy_peers.sh extracts them from Debian's opencv-doc)."
        )
    cases = []
    for name, left, right, disp, colour in sources:
        t_px = otsu(disp[np.isfinite(disp)])
        for size, (l_img, r_img, d, t, how, c_img) in (
            ("", (left, right, disp, t_px, "Otsu split of the GT", colour)),
            (
                "half ",
                (half(left), half(right), half_disparity(disp), t_px / 2.0, "the full-size split / 2", half(colour)),
            ),
        ):
            fr = stereo_frames(l_img, r_img, d, t, c_img)
            m = fr.max_shift_px
            note = (
                f"GT disparity >= {t:.1f} px ({how}); `--search 0..{m} --canopy-shifts {t:.1f}..{m}`, "
                f"columns {m}..{fr.width}"
            )
            cases.append(Case(f"{name} {size}{fr.width}x{fr.height}", [fr], note))
    return cases


def sim_cases(sflm: Path, workdir: Path) -> list[Case]:
    cases = []
    for preset, speed in SIM_CASES:
        rec = workdir / f"sim-{preset}-{speed:g}"
        cmd = [
            str(sflm), "simulate", "--preset", preset, "--speed", str(speed),
            "--length", str(SIM_LENGTH_M), "--no-sensors", "--out", str(rec),
        ]  # fmt: skip
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise BenchError(f"{' '.join(cmd)}\nexited with {proc.returncode}:\n{proc.stderr}")
        meta = json.loads((rec / "meta.json").read_text())
        focal = float(meta["camera"]["focal_px"])
        zmin, zmax = float(meta["scene"]["canopy_min_m"]), float(meta["scene"]["canopy_max_m"])
        direction = meta["scene"]["direction"]
        with open(rec / "trajectory.csv", newline="") as f:
            xs = [float(r["x_m"]) for r in csv.DictReader(f)]
        step_m = xs[1] - xs[0]
        gap = next(
            (g for g in range(1, MAX_GAP + 1) if focal * step_m * g / zmax >= MIN_FAR_SHIFT_PX),
            MAX_GAP,
        )
        n = int(meta["frames"])
        starts = [(n - gap) * (i + 1) // (SIM_PAIRS + 1) for i in range(SIM_PAIRS)]
        pairs = []
        for k in starts:
            name_a, name_b = f"{k:05}.png", f"{k + gap:05}.png"
            a = cv2.imread(str(rec / "frames" / name_a), cv2.IMREAD_GRAYSCALE)
            a_colour = cv2.imread(str(rec / "frames" / name_a), cv2.IMREAD_COLOR)
            b = cv2.imread(str(rec / "frames" / name_b), cv2.IMREAD_GRAYSCALE)
            leaf = cv2.imread(str(rec / "gt" / name_a), cv2.IMREAD_GRAYSCALE) == 255
            z_m = cv2.imread(str(rec / "depth" / name_a), cv2.IMREAD_UNCHANGED).astype(np.float64) / 1000.0
            baseline = xs[k + gap] - xs[k]
            truth = np.where(z_m > 0, focal * baseline / np.maximum(z_m, 1e-9), np.nan)
            band = (focal * baseline / zmax, focal * baseline / zmin)
            # Near: a leaf of the near row, at canopy depth (mm rounding: half a mm of slack).
            near = leaf & (z_m >= zmin - 5e-4) & (z_m <= zmax + 5e-4)
            # The whole canopy band is searched, as the controller would, even where the
            # frame's nearest leaf is farther than the scene's.
            max_shift = int(np.ceil(max(np.nanmax(truth), band[1])))
            pairs.append(
                Frames(
                    a=a, a_colour=a_colour, b=b, truth_px=truth, near=near, near_known=np.ones_like(near),
                    direction=direction, max_shift_px=max_shift, band_px=band, oracle=True,
                )  # fmt: skip
            )
        lo, hi = pairs[0].band_px
        m = max(p.max_shift_px for p in pairs)
        note = (
            f"a `gt/` leaf pixel at depth {zmin:.2f}..{zmax:.2f} m (the canopy band of `meta.json`); "
            f"frames {starts} each with the frame {gap} later, `--canopy-shifts {lo:.1f}..{hi:.1f}` "
            f"(f = {focal:.0f} px, b = {pairs[0].band_px[0] * zmax / focal * 100:.1f} cm), "
            f"`--search 0..{m}` at most, columns 0..{pairs[0].width - m} or more"
        )
        size = f"{pairs[0].width}x{pairs[0].height}"
        cases.append(Case(f"sim {preset} {speed:g} m/s {size}", pairs, note))
    return cases


# ---------------------------------------------------------------------------------------------
# Methods


def sflm_band(fr: Frames) -> tuple[int, int]:
    """``--band-x`` and ``--band-width``: every column with room for all ``0..MAX`` shifts."""
    width = fr.width - fr.max_shift_px
    return (fr.max_shift_px, width) if fr.direction == "leftward" else (0, width)


def run_sflm(
    sflm: Path, fr: Frames, frames: tuple[Path, Path], options: list[str], stem: Path
) -> tuple[dict, np.ndarray, float]:
    """Runs ``sflm pair`` on ``frames``; returns the cells (x, y, shift, valid), the mask, ms."""
    path_a, path_b = frames
    csv_path, mask_path = stem.with_suffix(".csv"), stem.with_suffix(".mask.png")
    for p in (csv_path, mask_path):
        p.unlink(missing_ok=True)
    x0, width = sflm_band(fr)
    lo, hi = fr.band_px
    cmd = [
        str(sflm), "pair", str(path_a), str(path_b), *options,
        "--search", f"0..{fr.max_shift_px}", "--direction", fr.direction,
        "--band-x", str(x0), "--band-width", str(width),
        "--canopy-shifts", f"{lo:.6f}..{hi:.6f}", "--mask", str(mask_path),
        "--csv", str(csv_path), "--repeat", "3",
    ]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise BenchError(f"{' '.join(cmd)}\nexited with {proc.returncode}:\n{proc.stderr}")
    timing = TIMING_RE.findall(proc.stderr)
    if len(timing) != 1:
        raise BenchError(f"{' '.join(cmd)}\nprinted no pair_time_us line:\n{proc.stderr}")
    rows = []
    if csv_path.is_file():
        with open(csv_path, newline="") as f:
            rows = list(csv.DictReader(f))
    if not rows:
        raise BenchError(f"{' '.join(cmd)}\nwrote no cells to {csv_path}")
    cells = {k: np.array([float(r[k]) for r in rows]) for k in ("x", "y", "shift", "valid")}
    mask = cv2.imread(str(mask_path), cv2.IMREAD_UNCHANGED) if mask_path.is_file() else None
    if mask is None or mask.shape != fr.a.shape or mask.dtype != np.uint8:
        raise BenchError(f"{' '.join(cmd)}\nwrote no {fr.width}x{fr.height} 8-bit mask at {mask_path}")
    if not set(np.unique(mask)) <= {0, 128, 255}:
        raise BenchError(f"{mask_path}: values other than 0, 128, 255")
    return cells, mask, float(timing[0][0]) / 1000.0


def opencv_matcher(name: str, num_disp: int):
    if name == "OpenCV SGBM":
        block = 5
        return cv2.StereoSGBM_create(
            minDisparity=0, numDisparities=num_disp, blockSize=block,
            P1=8 * block * block, P2=32 * block * block, disp12MaxDiff=1,
            uniquenessRatio=10, speckleWindowSize=100, speckleRange=2,
            mode=cv2.STEREO_SGBM_MODE_SGBM,
        )  # fmt: skip
    return cv2.StereoBM_create(numDisparities=num_disp, blockSize=15)


def run_opencv(name: str, fr: Frames) -> tuple[np.ndarray, float]:
    """Disparity of each pixel of A (NaN invalid) and the time of one call, ms."""
    num_disp = (fr.max_shift_px + 1 + 15) // 16 * 16
    left, right = fr.a, fr.b
    if fr.direction == "rightward":
        # A(x) = B(x + d): mirrored, A'(x) = B'(x - d), the left/right relation OpenCV knows.
        left, right = left[:, ::-1].copy(), right[:, ::-1].copy()
    matcher = opencv_matcher(name, num_disp)
    start = time.perf_counter()
    raw = matcher.compute(left, right)
    ms = (time.perf_counter() - start) * 1000.0
    disp = raw.astype(np.float64) / 16.0
    disp[raw < 0] = np.nan
    if fr.direction == "rightward":
        disp = disp[:, ::-1]
    return disp, ms


def run_sflm_disparity(sflm: Path, fr: Frames, frames: tuple[Path, Path], stem: Path) -> tuple[np.ndarray, float, float]:
    """``sflm pair --disparity``: the shift of each pixel of A (NaN not measured), and the
    median and min of its ``--repeat`` timed computations, ms."""
    path = stem.with_suffix(".disparity.png")
    path.unlink(missing_ok=True)
    cmd = [
        str(sflm), "pair", str(frames[0]), str(frames[1]),
        "--search", f"0..{fr.max_shift_px}", "--direction", fr.direction,
        "--disparity", str(path), "--csv", str(stem.with_suffix(".cells.csv")),
        "--repeat", str(DISPARITY_REPEAT),
    ]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise BenchError(f"{' '.join(cmd)}\nexited with {proc.returncode}:\n{proc.stderr}")
    timing = DISPARITY_TIMING_RE.findall(proc.stderr)
    if len(timing) != 1:
        raise BenchError(f"{' '.join(cmd)}\nprinted no disparity_time_us line:\n{proc.stderr}")
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED) if path.is_file() else None
    if raw is None or raw.shape != fr.a.shape or raw.dtype != np.uint16:
        raise BenchError(f"{' '.join(cmd)}\nwrote no {fr.width}x{fr.height} 16-bit disparity at {path}")
    # KITTI: shift x 256, 0 not measured.
    disp = np.where(raw > 0, raw / 256.0, np.nan)
    return disp, float(timing[0][0]) / 1000.0, float(timing[0][1]) / 1000.0


def time_opencv(name: str, fr: Frames) -> tuple[np.ndarray, float, float]:
    """``run_opencv`` DISPARITY_REPEAT times after one untimed call: the disparity, the median and
    min time, ms."""
    disp, _ = run_opencv(name, fr)
    times = [run_opencv(name, fr)[1] for _ in range(DISPARITY_REPEAT)]
    return disp, statistics.median(times), min(times)


def disparity_case(case: Case, sflm: Path, workdir: Path) -> dict[str, DisparityTally]:
    """Metric 3 on a real pair: every method scored once, timed over DISPARITY_ROUNDS rounds."""
    (fr,) = case.pairs
    stem = workdir / (re.sub(r"[^a-z0-9]+", "-", case.name.lower()) + "-disparity")
    frames = (stem.with_name(stem.name + "-a.png"), stem.with_name(stem.name + "-b.png"))
    for path, img in zip(frames, (fr.a, fr.b)):
        if not cv2.imwrite(str(path), img):
            raise BenchError(f"cannot write {path}")
    tallies = {name: DisparityTally() for name in DISPARITY_METHODS}
    for round_ in range(DISPARITY_ROUNDS):
        for name, t in tallies.items():
            if name.startswith("sflm"):
                disp, median, least = run_sflm_disparity(sflm, fr, frames, stem)
            else:
                disp, median, least = time_opencv(name, fr)
            if round_ == 0:
                t.add(disp, fr.truth_px)
            t.medians_ms.append(median)
            t.mins_ms.append(least)
    return tallies


def disparity_report(cases: list[Case], results: list[dict[str, DisparityTally]]) -> list[str]:
    out = [
        "",
        f"### Per-pixel disparity: within {TOLERANCE_PX:g} px of the ground truth, every pixel with a valid truth",
        "",
        f"Time: {DISPARITY_ROUNDS} rounds of each method in turn, {DISPARITY_REPEAT} timed calls each; the median",
        "of the rounds' medians and the least time. sflm: `disparity_time_us` of `sflm pair A B --search 0..MAX",
        f"--disparity D.png --repeat {DISPARITY_REPEAT}` (the computation: prefilter, costs, tests, sub-pixel; not the",
        "decoding or the PNG). OpenCV: `time.perf_counter` around `compute` (one thread).",
        "",
        "| pair | method | pixels | within 3 px % | valid % | wrong of valid % | time ms | min ms |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for case, tallies in zip(cases, results):
        for label, t in tallies.items():
            out.append(
                f"| {case.name} | {label} | {t.scored} | {pct(t.right, t.scored)} | {pct(t.valid, t.scored)} "
                f"| {pct(t.valid - t.right, t.valid)} | {statistics.median(t.medians_ms):.1f} | {min(t.mins_ms):.1f} |"
            )
    return out


# ---------------------------------------------------------------------------------------------
# The run


def score_case(case: Case, sflm: Path, workdir: Path) -> dict[str, Tally]:
    tallies: dict[str, Tally] = {}
    for i, fr in enumerate(case.pairs):
        stem = workdir / (re.sub(r"[^a-z0-9]+", "-", case.name.lower()) + f"-{i}")
        masks, lo_hi = {}, fr.band_px
        frames = (stem.with_name(stem.name + "-a.png"), stem.with_name(stem.name + "-b.png"))
        a_img = fr.a if fr.a_colour is None else fr.a_colour
        for path, img in zip(frames, (a_img, fr.b)):
            if not cv2.imwrite(str(path), img):
                raise BenchError(f"cannot write {path}")
        for label, options in SFLM_PROFILES:
            profile_stem = stem.with_name(stem.name + "-" + label.split()[-1])
            cells, mask, ms = run_sflm(sflm, fr, frames, options, profile_stem)
            t = tallies.setdefault(label, Tally())
            t.times_ms.append(ms)
            px = np.clip(np.floor(cells["x"]).astype(int), 0, fr.width - 1)
            py = np.clip(np.floor(cells["y"]).astype(int), 0, fr.height - 1)
            t.add_shifts(cells["shift"], cells["valid"] == 1, fr.truth_px[py, px])
            masks[label] = mask
        analysed = np.logical_and.reduce([m != 128 for m in masks.values()]) & fr.near_known
        truth = fr.near[analysed]
        for label, mask in masks.items():
            tallies[label].add_near(mask[analysed] == 255, truth)
        for name in ("OpenCV SGBM", "OpenCV BM"):
            disp, ms = run_opencv(name, fr)
            t = tallies.setdefault(name, Tally())
            t.times_ms.append(ms)
            region = np.logical_and.reduce([m != 128 for m in masks.values()])
            ok = np.isfinite(disp)
            t.add_shifts(np.nan_to_num(disp[region]), ok[region], fr.truth_px[region])
            near = ok & (np.nan_to_num(disp, nan=-1.0) >= lo_hi[0]) & (np.nan_to_num(disp) <= lo_hi[1])
            t.add_near(near[analysed], truth)
        if fr.oracle:
            # The best any distance-only mask can do: the true shift in the band.
            shift = np.nan_to_num(fr.truth_px, nan=-1.0)
            near = (shift >= lo_hi[0]) & (shift <= lo_hi[1])
            tallies.setdefault(ORACLE, Tally()).add_near(near[analysed], truth)
    return tallies


def report(
    cases: list[Case],
    results: list[dict[str, Tally]],
    disparity: list[str],
    header: list[str],
    notes: list[str],
) -> str:
    out = list(header)
    if not results:
        out += disparity
        if notes:
            out += ["", "Notes:", ""] + [f"- {n}" for n in notes]
        return "\n".join(out) + "\n"
    out += [
        "",
        f"### Shifts: within {TOLERANCE_PX:g} px of the ground truth",
        "",
        "sflm per cell, OpenCV per pixel of the region sflm analyses; only estimates with a valid",
        "truth count, an invalid estimate counts as wrong.",
        "",
        "| pair | method | scored | within 3 px % | valid % | time ms |",
        "| --- | --- | ---: | ---: | ---: | ---: |",
    ]
    for case, tallies in zip(cases, results):
        for label, t in tallies.items():
            if label == ORACLE:
                continue
            unit = "cells" if label.startswith("sflm") else "px"
            out.append(
                f"| {case.name} | {label} | {t.scored} {unit} | {pct(t.right, t.scored)} "
                f"| {pct(t.valid, t.scored)} | {statistics.median(t.times_ms):.1f} |"
            )
    out += [
        "",
        "### Near masks: per pixel, over the pixels every sflm profile analyses (valid truth)",
        "",
        "| pair | method | pixels | near % | TPR % | FPR % | ACC % |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for case, tallies in zip(cases, results):
        for label, t in tallies.items():
            n = t.tp + t.fp + t.tn + t.fn
            out.append(
                f"| {case.name} | {label} | {n} | {pct(t.tp + t.fn, n)} | {pct(t.tp, t.tp + t.fn)} "
                f"| {pct(t.fp, t.fp + t.tn)} | {pct(t.tp + t.tn, n)} |"
            )
    out += ["", "What is near in each pair:", ""]
    out += [f"- {case.name}: {case.threshold_note}" for case in cases]
    out += disparity
    if notes:
        out += ["", "Notes:", ""] + [f"- {n}" for n in notes]
    return "\n".join(out) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sflm", type=Path, default=REPO_ROOT / "target/release/sflm")
    ap.add_argument("--aloe-dir", type=Path, default=REPO_ROOT / "bench/.data/aloe")
    ap.add_argument("--workdir", type=Path, help="keep the PNGs, CSVs, masks and recordings here")
    ap.add_argument("--out", type=Path, help="also write the report there as Markdown")
    ap.add_argument("--no-sim", action="store_true", help="skip the simulator's pairs")
    ap.add_argument(
        "--disparity-only", action="store_true", help="only the per-pixel disparity table (real pairs)"
    )
    args = ap.parse_args()
    if not args.sflm.is_file():
        print(f"error: no sflm binary at {args.sflm}", file=sys.stderr)
        return 1
    cv2.setNumThreads(1)  # sflm matches on one thread
    tmp = None
    if args.workdir is None:
        tmp = tempfile.TemporaryDirectory(prefix="canopy-peers-")
        workdir = Path(tmp.name)
    else:
        workdir = args.workdir
        workdir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    notes: list[str] = []
    try:
        real = real_cases(args.aloe_dir, notes)
        cases, results = [], []
        if not args.disparity_only:
            cases = real + ([] if args.no_sim else sim_cases(args.sflm, workdir))
            results = [score_case(c, args.sflm, workdir) for c in cases]
        disparity = disparity_report(real, [disparity_case(c, args.sflm, workdir) for c in real])
    except BenchError as e:
        print(f"error: sflm failed: {e}", file=sys.stderr)
        return 1
    finally:
        if tmp is not None:
            tmp.cleanup()
    rev = subprocess.run(
        ["git", "-C", str(REPO_ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=False
    ).stdout.strip()
    header = [
        "## Canopy peers",
        "",
        f"sflm {rev or '?'}, OpenCV {cv2.__version__} (one thread), scikit-image {skimage.__version__}, "
        f"NumPy {np.__version__}; {time.perf_counter() - start:.0f} s.",
    ]
    text = report(cases, results, disparity, header, notes)
    print(text, end="")
    if args.out:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
