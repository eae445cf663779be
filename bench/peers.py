"""Peer comparison: sflm against the NumPy/OpenCV peers the paper measured.

Run it through ``bench/run_peers.sh``, which sets up the virtualenv, builds
sflm in release mode and forwards its arguments here.

Scene
-----
Two frame pairs, 8-bit grey PNG, generated from ``numpy.random.default_rng(seed)``:

* portrait: width 480, height 640 (used by the projection matchers);
* landscape: width 640, height 480 (used by the block matchers and StereoBM).

Each frame is two layers seen by a camera moving sideways, so all content
moves leftward from A to B, ``A(x) = B(x - d)``:

* background: Gaussian-blurred white noise (sigma 1.5 px), contrast-stretched
  so its 1st..99th percentiles span 0..255; shift ``d = 8`` px;
* leaves: random filled ellipses of a second, independent texture of the same
  kind, added until they cover about half of the canvas; they are nearer, so
  they occlude the background and shift ``d = 30`` px.

B is rendered first from a canvas 30 px wider than the frame, and A is cut from
the same canvas so that every layer satisfies ``A(x) = B(x - d)`` exactly.
Then independent Gaussian noise (sigma 2 grey levels) is added to A and to B.
The true shift of a pixel of A is the shift of the layer it shows there.

What is measured
----------------
All peers run on the same pairs in one run:

1. sflm projection matcher on the portrait pair, with its default refinements
   and with ``--paper`` (the paper profile);
2. sflm block matcher on the landscape pair, full frame (columns 64..640: every column
   that has a match for all 64 leftward candidates) and default band;
3. OpenCV ``StereoBM`` (64 disparities, block 15, one thread) on the landscape
   pair, A as the left image and B as the right one;
4. the paper's algorithm in plain vectorised NumPy on the portrait pair
   (``paper_numpy`` below).

sflm reports its own timing (``--repeat``; image decode excluded). The Python
peers get one untimed warm-up call, then ``time.perf_counter`` around each of
``--repeats`` calls on the decoded arrays. Every peer is also scored against
the true layer shifts: the share of cells (StereoBM: pixels) whose shift is
within 0.5 px of the truth, skipping those within 8 px of a layer boundary.

The NumPy result must equal sflm's paper-profile CSV cell for cell; any
difference, or missing sflm output, ends the script with a non-zero status.
"""

from __future__ import annotations

import argparse
import csv
import re
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from frame_size import FrameSize

REPO_ROOT = Path(__file__).resolve().parent.parent

# Scene.
PORTRAIT = (640, 480)  # (height, width)
LANDSCAPE = (480, 640)
SHIFT_BACKGROUND = 8
SHIFT_LEAVES = 30
TEXTURE_SIGMA = 1.5
LEAF_COVERAGE = 0.5
NOISE_SIGMA = 2.0

# The paper's matcher.
BAND = 200
STRIP_H = 16
STRIP_STRIDE = 4
WIN = 16
WIN_STRIDE = 4
MAX_SHIFT = 63

# Scoring.
BOUNDARY_MARGIN = 8
TOLERANCE = 0.5

CSV_HEADER = ["x", "y", "shift", "cost", "valid"]
TIMING_RE = re.compile(r"pair_time_us median=(\S+) min=(\S+)")


class BenchError(Exception):
    """A failure that must end the run with a non-zero status."""


# --------------------------------------------------------------------------
# Scene generation
# --------------------------------------------------------------------------


@dataclass(eq=False)
class Pair(FrameSize):
    name: str
    a: np.ndarray  # uint8, (height, width)
    b: np.ndarray
    truth: np.ndarray  # true shift of each pixel of A
    path_a: Path
    path_b: Path

    @property
    def label(self) -> str:
        return f"{self.name} {self.width}x{self.height}"


def texture(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """Blurred white noise, contrast-stretched to 0..255 (float32)."""
    noise = rng.standard_normal((height, width)).astype(np.float32)
    blurred = cv2.GaussianBlur(noise, (0, 0), TEXTURE_SIGMA)
    lo, hi = np.percentile(blurred, [1, 99])
    return np.clip((blurred - lo) * (255.0 / (hi - lo)), 0, 255)


def leaf_mask(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """Random filled ellipses, added until they cover LEAF_COVERAGE of the canvas."""
    mask = np.zeros((height, width), np.uint8)
    short = min(height, width)
    while mask.mean() < LEAF_COVERAGE:
        centre = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        axes = tuple(int(v) for v in rng.integers(short // 12, short // 5, size=2))
        angle = float(rng.uniform(0, 180))
        cv2.ellipse(mask, centre, axes, angle, 0, 360, 1, thickness=-1)
    return mask.astype(bool)


def add_noise(rng: np.random.Generator, img: np.ndarray) -> np.ndarray:
    noisy = img + rng.normal(0.0, NOISE_SIGMA, img.shape)
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)


def make_pair(
    rng: np.random.Generator, name: str, shape: tuple[int, int], workdir: Path
) -> Pair:
    """Render B from a canvas SHIFT_LEAVES px wider than the frame, then cut A.

    Canvas column u holds B's column u - margin. A layer with shift d puts
    B's column x - d at A's column x, i.e. canvas column x - d + margin.
    """
    height, width = shape
    margin = SHIFT_LEAVES
    canvas_w = width + margin
    background = texture(rng, height, canvas_w)
    leaves = texture(rng, height, canvas_w)
    mask = leaf_mask(rng, height, canvas_w)

    def cut(d: int) -> slice:
        return slice(margin - d, margin - d + width)

    b = np.where(mask[:, margin:], leaves[:, margin:], background[:, margin:])
    leaf_a = mask[:, cut(SHIFT_LEAVES)]
    a = np.where(
        leaf_a, leaves[:, cut(SHIFT_LEAVES)], background[:, cut(SHIFT_BACKGROUND)]
    )
    truth = np.where(leaf_a, SHIFT_LEAVES, SHIFT_BACKGROUND).astype(np.uint8)

    a = add_noise(rng, a)
    b = add_noise(rng, b)
    path_a = workdir / f"{name}_A.png"
    path_b = workdir / f"{name}_B.png"
    for path, img in ((path_a, a), (path_b, b)):
        if not cv2.imwrite(str(path), img):
            raise BenchError(f"could not write {path}")
    # Time the peers on what sflm decodes, not on what was meant to be written.
    a = cv2.imread(str(path_a), cv2.IMREAD_UNCHANGED)
    b = cv2.imread(str(path_b), cv2.IMREAD_UNCHANGED)
    return Pair(name, a, b, truth, path_a, path_b)


# --------------------------------------------------------------------------
# The paper's algorithm in NumPy
# --------------------------------------------------------------------------


def paper_geometry(height: int, width: int) -> tuple[int, np.ndarray, np.ndarray]:
    """Band origin x0, strip rows y0 and window starts p of the paper's grid."""
    x0 = (width - BAND) // 2
    if x0 < MAX_SHIFT:
        raise BenchError(
            f"frame width {width}: the band must start at least {MAX_SHIFT} px in"
        )
    y0 = np.arange(0, height - STRIP_H + 1, STRIP_STRIDE)
    p = np.arange(x0, x0 + BAND - WIN + 1, WIN_STRIDE)
    return x0, y0, p


def median3x3(grid: np.ndarray) -> np.ndarray:
    """3x3 median over the cell and its existing neighbours (upper median if even)."""
    rows, cols = grid.shape
    absent = np.iinfo(np.int32).max
    padded = np.full((rows + 2, cols + 2), absent, np.int32)
    padded[1:-1, 1:-1] = grid
    stack = np.stack(
        [padded[dy : dy + rows, dx : dx + cols] for dy in range(3) for dx in range(3)]
    )
    count = (stack != absent).sum(axis=0)
    stack.sort(axis=0)  # absent cells sort last
    return np.take_along_axis(stack, (count // 2)[None], axis=0)[0]


def paper_numpy(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The paper's projection matcher; integer shift per (strip, window) cell."""
    height, width = a.shape
    x0, y0, p = paper_geometry(height, width)
    lo = x0 - MAX_SHIFT  # leftmost column of B any candidate reads

    def project(cols: np.ndarray) -> np.ndarray:
        """Column sums over each strip: (strips, columns)."""
        acc = np.zeros((height + 1, cols.shape[1]), np.int32)
        np.cumsum(cols, axis=0, dtype=np.int32, out=acc[1:])
        return acc[y0 + STRIP_H] - acc[y0]

    sa = project(a[:, x0 : x0 + BAND])  # sa[:, i] is column x0 + i
    sb = project(b[:, lo : x0 + BAND])  # sb[:, j] is column lo + j
    shifts = np.arange(MAX_SHIFT + 1)
    # For shift d, band sample i of A meets column x0 + i - d of B.
    index = (x0 - lo) + np.arange(BAND)[None, :] - shifts[:, None]
    diff = np.abs(sa[:, None, :] - sb[:, index])  # (strips, shifts, band)
    acc = np.zeros(diff.shape[:2] + (BAND + 1,), np.int32)
    np.cumsum(diff, axis=2, out=acc[:, :, 1:])
    start = p - x0
    cost = acc[:, :, start + WIN] - acc[:, :, start]  # (strips, shifts, windows)
    best = cost.argmin(axis=1)  # first minimum: ties go to the smallest shift
    return median3x3(best.astype(np.int32))


# --------------------------------------------------------------------------
# Scoring against the scene
# --------------------------------------------------------------------------


@dataclass
class Score:
    evaluated: int
    correct: int
    invalid: int

    def __str__(self) -> str:
        share = 100.0 * self.correct / self.evaluated if self.evaluated else 0.0
        return f"{share:.1f}% of {self.evaluated}"


def interior(truth: np.ndarray) -> np.ndarray:
    """Pixels with no layer boundary within BOUNDARY_MARGIN px (square neighbourhood)."""
    kernel = np.ones((2 * BOUNDARY_MARGIN + 1,) * 2, np.uint8)
    return cv2.erode(truth, kernel) == cv2.dilate(truth, kernel)


def score(
    pair: Pair, cx: np.ndarray, cy: np.ndarray, shift: np.ndarray, valid: np.ndarray
) -> Score:
    """Share of cells centred at pixel (cx, cy) whose shift is within TOLERANCE.

    Invalid cells count as evaluated but not correct.
    """
    keep = interior(pair.truth)[cy, cx]
    good = valid & (np.abs(shift - pair.truth[cy, cx]) <= TOLERANCE)
    return Score(int(keep.sum()), int((good & keep).sum()), int((~valid & keep).sum()))


# --------------------------------------------------------------------------
# Peers
# --------------------------------------------------------------------------


@dataclass(eq=False)
class Result:
    peer: str
    pair: Pair
    median_us: float
    min_us: float
    score: Score


@dataclass
class Cells:
    x: np.ndarray
    y: np.ndarray
    shift: np.ndarray
    valid: np.ndarray

    def centre_pixels(self, pair: Pair) -> tuple[np.ndarray, np.ndarray]:
        cx = np.floor(self.x).astype(int)
        cy = np.floor(self.y).astype(int)
        if not (
            (0 <= cx).all()
            and (cx < pair.width).all()
            and (0 <= cy).all()
            and (cy < pair.height).all()
        ):
            raise BenchError(f"cell centre outside the {pair.label} frame")
        return cx, cy


def time_calls(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Median and min wall time in microseconds, after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e6, min(times) * 1e6


def read_cells(path: Path) -> Cells:
    if not path.is_file():
        raise BenchError(f"sflm wrote no CSV at {path}")
    with path.open(newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header != CSV_HEADER:
            raise BenchError(f"{path}: header {header}, expected {CSV_HEADER}")
        rows = list(reader)
    if not rows:
        raise BenchError(f"{path}: no cells")
    try:
        x, y, shift, _cost, valid = np.array(rows, dtype=float).T
    except ValueError as err:
        raise BenchError(f"{path}: {err}") from err
    if not np.isin(valid, (0, 1)).all():
        raise BenchError(f"{path}: valid column is not 0/1")
    return Cells(x, y, shift, valid.astype(bool))


def run_sflm(
    sflm: Path,
    peer: str,
    pair: Pair,
    options: list[str],
    repeat: int,
    csv_path: Path,
) -> tuple[Result, Cells]:
    cmd = [
        str(sflm), "pair", str(pair.path_a), str(pair.path_b),
        *options,
        "--search", f"0..{MAX_SHIFT}",
        "--direction", "leftward",
        "--repeat", str(repeat),
        "--csv", str(csv_path),
    ]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise BenchError(
            f"{' '.join(cmd)}\nexited with {proc.returncode}:\n{proc.stderr}"
        )
    timings = TIMING_RE.findall(proc.stderr)
    if len(timings) != 1:
        raise BenchError(
            f"{' '.join(cmd)}\nprinted {len(timings)} pair_time_us lines on stderr,"
            f" expected 1:\n{proc.stderr}"
        )
    median_us, min_us = (float(v) for v in timings[0])
    cells = read_cells(csv_path)
    cx, cy = cells.centre_pixels(pair)
    result = Result(
        peer, pair, median_us, min_us, score(pair, cx, cy, cells.shift, cells.valid)
    )
    return result, cells


def run_numpy(pair: Pair, repeats: int) -> tuple[Result, np.ndarray]:
    median_us, min_us = time_calls(lambda: paper_numpy(pair.a, pair.b), repeats)
    grid = paper_numpy(pair.a, pair.b)
    _, y0, p = paper_geometry(pair.height, pair.width)
    cy, cx = np.meshgrid(y0 + STRIP_H // 2, p + WIN // 2, indexing="ij")
    valid = np.ones(grid.shape, bool)
    result = Result(
        "numpy paper", pair, median_us, min_us, score(pair, cx, cy, grid, valid)
    )
    return result, grid


def run_stereobm(pair: Pair, repeats: int) -> Result:
    bm = cv2.StereoBM_create(numDisparities=MAX_SHIFT + 1, blockSize=15)
    median_us, min_us = time_calls(lambda: bm.compute(pair.a, pair.b), repeats)
    raw = bm.compute(pair.a, pair.b)  # fixed point, 4 fractional bits
    cy, cx = np.indices(raw.shape)
    s = score(pair, cx, cy, raw / 16.0, raw >= 0)
    return Result("opencv StereoBM", pair, median_us, min_us, s)


# --------------------------------------------------------------------------
# Cross-check and report
# --------------------------------------------------------------------------


def cross_check(pair: Pair, grid: np.ndarray, cells: Cells) -> list[str]:
    """Compare NumPy's grid with sflm's paper-profile cells; return mismatch lines."""
    _, y0, p = paper_geometry(pair.height, pair.width)
    if cells.x.size != grid.size:
        raise BenchError(
            f"sflm paper profile has {cells.x.size} cells, NumPy has"
            f" {grid.shape[0]} strips x {grid.shape[1]} windows = {grid.size}"
        )
    cy, cx = np.meshgrid(y0 + STRIP_H / 2, p + WIN / 2, indexing="ij")
    if not (
        np.array_equal(cells.x, cx.ravel()) and np.array_equal(cells.y, cy.ravel())
    ):
        raise BenchError("sflm paper profile cell centres differ from the paper's grid")
    expected = grid.ravel()
    return [
        f"  cell x={cells.x[i]:g} y={cells.y[i]:g}: numpy {expected[i]}, sflm {cells.shift[i]:g}"
        for i in np.flatnonzero(cells.shift != expected)
    ]


def ratio(value: float) -> str:
    return f"{value:.0f}x" if value >= 10 else f"{value:.2g}x"


def report(
    args: argparse.Namespace,
    sflm_results: list[Result],
    peer_results: list[Result],
    default: Result,
    agree: int,
    total: int,
) -> str:
    """The Markdown report; `default` is the sflm run whose accuracy is quoted."""
    lines = [
        "# sflm peer comparison",
        "",
        (
            f"Seed {args.seed}; background shift {SHIFT_BACKGROUND} px, leaves"
            f" {SHIFT_LEAVES} px; sflm --repeat {args.sflm_repeats},"
            f" Python peers {args.repeats} repeats."
        ),
        "",
        (
            f"Cross-check, numpy paper vs sflm projection (paper profile):"
            f" {agree}/{total} cells agree exactly."
        ),
        "",
        (
            f"sflm projection (default): {default.score} cells within {TOLERANCE} px"
            " of the true layer shift."
        ),
        "",
        (
            f"Accuracy: cells (StereoBM: pixels) within {TOLERANCE} px of the true"
            f" layer shift, among those more than {BOUNDARY_MARGIN} px from a layer"
            " boundary; invalid ones count as misses."
        ),
        "",
        f"| peer | frame | median (µs) | min (µs) | within {TOLERANCE} px | invalid |",
        "| --- | --- | ---: | ---: | ---: | ---: |",
    ]
    for r in [*sflm_results, *peer_results]:
        lines.append(
            f"| {r.peer} | {r.pair.label} | {r.median_us:.1f} | {r.min_us:.1f}"
            f" | {r.score} | {r.score.invalid} |"
        )
    lines += ["", "Median time ratios:", ""]
    for peer in peer_results:
        for base in sflm_results:
            lines.append(
                f"- {peer.peer} [{peer.pair.name}] / {base.peer} [{base.pair.name}]"
                f" = {ratio(peer.median_us / base.median_us)}"
            )
    return "\n".join(lines) + "\n"


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--seed", type=int, default=7, help="scene seed (default 7)")
    parser.add_argument(
        "--workdir",
        type=Path,
        help="keep the frame pairs and CSVs here (default: a temp dir)",
    )
    parser.add_argument(
        "--repeats",
        type=int,
        default=50,
        help="timed calls per NumPy/OpenCV peer (default 50)",
    )
    parser.add_argument(
        "--sflm-repeats", type=int, default=2000, help="sflm --repeat (default 2000)"
    )
    parser.add_argument(
        "--sflm",
        type=Path,
        default=REPO_ROOT / "target" / "release" / "sflm",
        help="sflm binary (default: target/release/sflm)",
    )
    parser.add_argument(
        "--out", type=Path, help="also write the report here as Markdown"
    )
    args = parser.parse_args()
    if args.repeats < 1 or args.sflm_repeats < 1:
        parser.error("repeat counts must be at least 1")
    return args


def bench(args: argparse.Namespace, workdir: Path) -> int:
    if not args.sflm.is_file():
        raise BenchError(
            f"no sflm binary at {args.sflm}: run bench/run_peers.sh, or"
            " cargo build --release -p sflm-cli"
        )
    cv2.setNumThreads(1)
    rng = np.random.default_rng(args.seed)
    portrait = make_pair(rng, "portrait", PORTRAIT, workdir)
    landscape = make_pair(rng, "landscape", LANDSCAPE, workdir)

    def sflm(
        peer: str, pair: Pair, options: list[str], tag: str
    ) -> tuple[Result, Cells]:
        return run_sflm(
            args.sflm, peer, pair, options, args.sflm_repeats, workdir / f"{tag}.csv"
        )

    proj_default, _ = sflm(
        "sflm projection (default)",
        portrait,
        ["--mode", "projection"],
        "projection_default",
    )
    proj_paper, paper_cells = sflm(
        "sflm projection (paper profile)",
        portrait,
        ["--mode", "projection", "--paper"],
        "projection_paper",
    )
    block_full, _ = sflm(
        "sflm block (full frame)",  # every column with a match for all 64 candidates
        landscape,
        ["--mode", "block", "--band-x", "64", "--band-width", str(landscape.width - 64)],
        "block_full",
    )
    block_band, _ = sflm(
        "sflm block (default band)", landscape, ["--mode", "block"], "block_band"
    )
    sflm_results = [proj_default, proj_paper, block_full, block_band]

    numpy_result, grid = run_numpy(portrait, args.repeats)
    stereobm_result = run_stereobm(landscape, args.repeats)

    mismatches = cross_check(portrait, grid, paper_cells)
    text = report(
        args,
        sflm_results,
        [numpy_result, stereobm_result],
        proj_default,
        grid.size - len(mismatches),
        grid.size,
    )
    print(text, end="")
    if args.out:
        args.out.write_text(text, encoding="utf-8")
    if mismatches:
        print(
            f"cross-check FAILED: {len(mismatches)} cells differ\n"
            + "\n".join(mismatches[:20]),
            file=sys.stderr,
        )
        return 1
    return 0


def main() -> int:
    args = parse_args()
    try:
        if args.workdir:
            args.workdir.mkdir(parents=True, exist_ok=True)
            return bench(args, args.workdir)
        with tempfile.TemporaryDirectory(prefix="sflm-peers-") as tmp:
            return bench(args, Path(tmp))
    except BenchError as err:
        print(f"peers.py: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
