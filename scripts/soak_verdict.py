#!/usr/bin/env python3
"""The verdict of scripts/soak: reads a soak's output directory, prints a table, writes
soak_summary.txt (and soak_latency.csv, one row per status line), exits 0 on PASS, 1 on FAIL.

    soak_verdict.py OUT --exit-code N --frames-planned N [--bounds: see --help]

Reads OUT/soak.csv (soak_monitor.py), OUT/stream.json (soak_stream.py), OUT/board_*.json
(soak_board.py), OUT/report/summary.json and OUT/report/events.log (sflm run). The bounds come
from the top of scripts/soak, which says why each is what it is. Standard library only.
"""

import argparse
import csv
import os
import re
import statistics

from soak_common import parse_status, read_json

def num(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


def status_lines(path):
    try:
        with open(path, errors="replace") as f:
            return [d for d in map(parse_status, f) if d is not None]
    except OSError:
        return []


def slope(xs, ys):
    """Least-squares slope of ys on xs, or None."""
    if len(xs) < 2:
        return None
    mx, my = statistics.fmean(xs), statistics.fmean(ys)
    sxx = sum((x - mx) ** 2 for x in xs)
    if sxx == 0:
        return None
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx


def change_timing(out, name):
    """The board's state changes against the same changes in the csv output (valves.csv, the
    loop's t_s): how much later than its t_s, beyond the earliest, each reached the board, ms.
    On time, the spread is a few ms (scheduling); changes computed on valve ticks between frames
    but sent only when the next frame arrives spread over a frame period."""
    try:
        with open(os.path.join(out, "valves.csv")) as f:
            r = csv.reader(f)
            next(r)
            loop = []
            for row in r:
                mask = sum(1 << i for i, v in enumerate(row[1:]) if float(v) >= 0.5)
                if not loop or loop[-1][1] != mask:
                    loop.append((float(row[0]), mask))
        with open(os.path.join(out, f"board_{name}_changes.csv")) as f:
            r = csv.reader(f)
            next(r)
            board = [(float(a), int.from_bytes(bytes.fromhex(p), "little")) for a, _, p in r]
    except (OSError, ValueError, StopIteration):
        return None
    n = min(len(loop), len(board))
    if n < 2:
        return None
    mismatched = sum(1 for i in range(n) if loop[i][1] != board[i][1])
    d = [board[i][0] - loop[i][0] for i in range(n)]
    base = min(d)
    late = sorted((x - base) * 1e3 for x in d)
    q = lambda p: late[min(n - 1, round(p * (n - 1)))]
    return n, len(loop), len(board), mismatched, q(0.5), q(0.99), late[-1]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out")
    ap.add_argument("--exit-code", type=int, required=True, help="sflm run's exit code")
    ap.add_argument("--frames-planned", type=int, required=True)
    ap.add_argument("--fps", type=float, default=15.0)
    ap.add_argument("--full-frames", type=int, default=54000, help="the full soak's length, for extrapolation")
    ap.add_argument("--rss-baseline-s", type=float, default=300.0)
    ap.add_argument("--rss-growth-kib", type=float, default=2048.0)
    ap.add_argument("--latency-p99-us", type=float, default=5000.0)
    ap.add_argument("--trend-minutes", type=int, default=10)
    ap.add_argument("--trend-ratio", type=float, default=1.5)
    ap.add_argument("--gap-ms", type=float, default=300.0)
    ap.add_argument("--boards", default="serial,udp")
    ap.add_argument("--interrupted", action="store_true")
    args = ap.parse_args()
    out = args.out

    rows = []
    try:
        with open(os.path.join(out, "soak.csv")) as f:
            rows = list(csv.DictReader(f))
    except OSError:
        pass
    summary = read_json(os.path.join(out, "report", "summary.json")) or {}
    stream = read_json(os.path.join(out, "stream.json")) or {}
    statuses = status_lines(os.path.join(out, "report", "events.log"))
    checks = []  # (name, measured, bound, ok: True/False/None for n/a)
    info = []  # (name, value)

    def check(name, measured, bound, ok):
        checks.append((name, measured, bound, ok))

    # 1. Exit code.
    check("sflm exit code", str(args.exit_code), "0", args.exit_code == 0)
    if args.interrupted:
        info.append(("interrupted", "yes (Ctrl-C or a signal): the run is incomplete"))

    # 2. Frames.
    sent = stream.get("frames_sent")
    processed = summary.get("frames")
    check(
        "frames processed = sent = planned",
        f"{processed} / {sent} / {args.frames_planned}",
        "all equal",
        processed is not None and processed == sent == args.frames_planned,
    )

    # 3. RSS, from the rows sampled while frames were still being sent.
    run = [r for r in rows if r.get("phase") == "running" and num(r.get("rss_kib"))]
    # A short run's baseline: half-way, but not before 30 s (the first seconds grow the buffers).
    SHORT_MIN_S = 30.0
    t = [num(r["t_s"]) for r in run]
    base_i = next((i for i, x in enumerate(t) if x >= args.rss_baseline_s), None)
    short = base_i is None or base_i >= len(run) - 1
    if short and len(run) >= 2:
        half = max(t[0] + (t[-1] - t[0]) / 2, SHORT_MIN_S)
        base_i = next((i for i, x in enumerate(t) if x >= half), None)
    if base_i is not None and base_i < len(run) - 1:
        rss = [num(r["rss_kib"]) for r in run]
        span = t[-1] - t[0]
        growth = rss[-1] - rss[base_i]
        peak = max(rss[base_i:]) - rss[base_i]
        label = f"RSS growth from t={t[base_i]:.0f} s to the end" + (" (short run: from half-way)" if short else "")
        check(label, f"{growth:+.0f} KiB (peak {peak:+.0f})", f"<= {args.rss_growth_kib:.0f} KiB",
              growth <= args.rss_growth_kib and peak <= args.rss_growth_kib)
        s = slope(t[base_i:], rss[base_i:])
        if s is not None:
            per_frame = s * 1024 / args.fps
            info.append(("RSS trend after the baseline", f"{s * 60:+.1f} KiB/min = {per_frame:+.1f} B/frame, "
                         f"{per_frame * args.full_frames / 1024:+.0f} KiB over {args.full_frames} frames if it held"))
        info.append(("RSS first / baseline / last / max", f"{rss[0]:.0f} / {rss[base_i]:.0f} / {rss[-1]:.0f} / {max(rss):.0f} KiB"))
        hwm = [num(r.get("hwm_kib")) for r in rows if num(r.get("hwm_kib"))]
        if hwm:
            info.append(("VmHWM at the last sample", f"{hwm[-1]:.0f} KiB"))
        fds = [num(r.get("fds")) for r in run if num(r.get("fds")) is not None]
        thr = [num(r.get("threads")) for r in run if num(r.get("threads")) is not None]
        # Descriptors or threads that grow while nothing changes are a leak like memory.
        after = slice(base_i, None)
        check("fds and threads constant after the baseline",
              f"fds {min(fds[after]):.0f}..{max(fds[after]):.0f}, threads {min(thr[after]):.0f}..{max(thr[after]):.0f}",
              "no change", max(fds[after]) == min(fds[after]) and max(thr[after]) == min(thr[after]))
        cpu = [num(r.get("cpu_s")) for r in run]
        if span > 0:
            info.append(("CPU while running", f"{100 * (cpu[-1] - cpu[0]) / span:.1f} % of one core "
                         f"({cpu[-1]:.1f} s CPU at t={t[-1]:.0f} s)"))
    else:
        check("RSS growth", f"run too short ({len(run)} samples, none after {SHORT_MIN_S:.0f} s with one after it)",
              f"<= {args.rss_growth_kib:.0f} KiB", None if len(run) >= 2 else False)

    # 4./5. Latency per minute from the status lines; the whole run's from summary.json.
    lat = summary.get("latency_us") or {}
    if lat:
        info.append(("latency over the whole run (summary.json)",
                     f"median {lat.get('median', 0):.0f} µs, p99 {lat.get('p99', 0):.0f} µs, max {lat.get('max', 0):.0f} µs"))
    p99s = [(s["t"], s.get("latency_p99_us")) for s in statuses if isinstance(s.get("latency_p99_us"), float)]
    if p99s:
        worst = max(p99s, key=lambda x: x[1])
        check("latency p99 per minute (status lines), worst", f"{worst[1]:.0f} µs at t={worst[0]:.0f} s ({len(p99s)} lines)",
              f"<= {args.latency_p99_us:.0f} µs", worst[1] <= args.latency_p99_us)
        n = min(args.trend_minutes, len(p99s) // 2)
        if n >= 1:
            first = statistics.median(v for _, v in p99s[:n])
            last = statistics.median(v for _, v in p99s[-n:])
            check(f"latency trend: median p99, last {n} min vs first {n} min", f"{last:.0f} vs {first:.0f} µs "
                  f"({last / first:.2f}x)" if first > 0 else f"{last:.0f} vs {first:.0f} µs",
                  f"<= {args.trend_ratio}x", last <= args.trend_ratio * first)
        else:
            check("latency trend (last vs first minutes)", "one status line only", f"<= {args.trend_ratio}x", None)
    else:
        p99 = lat.get("p99")
        check("latency p99 (no status lines: the whole run's, summary.json)",
              "none" if p99 is None else f"{p99:.0f} µs", f"<= {args.latency_p99_us:.0f} µs",
              None if p99 is None else p99 <= args.latency_p99_us)
        check("latency trend (needs the per-minute status lines)", "no status lines in events.log",
              f"<= {args.trend_ratio}x", None)
    if statuses:
        with open(os.path.join(out, "soak_latency.csv"), "w", newline="") as f:
            keys = ["t"] + sorted({k for s in statuses for k in s} - {"t"})
            w = csv.DictWriter(f, fieldnames=keys)
            w.writeheader()
            for s in statuses:
                w.writerow({k: ("%g" % v) if isinstance(v, float) else v for k, v in s.items()})

    # 6. Boards.
    for name in [b for b in args.boards.split(",") if b]:
        b = read_json(os.path.join(out, f"board_{name}.json"))
        if b is None:
            check(f"{name} board", "no stats", "", False)
            continue
        ok = b["frames"] > 0 and b["timeouts"] == 0
        check(f"{name} board: gaps > {args.gap_ms:.0f} ms between valve frames",
              f"{b['timeouts']} (longest {b['max_gap_ms']:.0f} ms at t={b['max_gap_at_s']} s)", "0", ok)
        bad = b["crc_errors"] + b.get("skipped_bytes", 0)
        check(f"{name} board: CRC/framing errors", f"{b['crc_errors']} rejected, {b.get('skipped_bytes', 0)} bytes skipped",
              "0", bad == 0 and b["frames"] > 0)
        if b["timeouts"]:
            late = stream.get("late_list") or []
            why = []
            for at, g, *rest in b["timeout_list"]:
                n = rest[0] if rest else 0
                end = rest[1] if len(rest) > 1 else None
                text = f"{g:.0f} ms at t={at:.1f} s"
                # A frame the streamer sent late within the gap: the input stalled, and the
                # heartbeats, which run on sflm's own clock, should not have (a regression).
                hit = [ms for due, ms in late if end is not None and end - g / 1e3 - 0.1 <= due <= end]
                if hit:
                    text += f", while the input was {max(hit):.0f} ms late (the streamer or sflm's read starved)"
                elif n >= max(2, int(g / 200)):
                    # At least half the heartbeats of the gap came at once: sflm had sent them.
                    text += f", then {n} frames at once (sent in time, held up on the way)"
                why.append(text)
            info.append((f"{name} board gaps beyond {args.gap_ms:.0f} ms", "; ".join(why)))
        info.append((f"{name} board frames", f"{b['frames']} frames, {b['mean_fps']} /s mean, "
                     f"{b['min_fps_1s']}..{b['max_fps_1s']} per whole second, shortest gap {b['min_gap_ms']} ms, "
                     f"seq gaps {b['seq_gaps']}, state changes {b['state_changes']}"))
        timing = change_timing(out, name)
        if timing:
            n, nl, nb, bad, p50, p99, mx = timing
            info.append((f"{name} board state changes vs the loop's t_s (valves.csv)",
                         f"{nb} on the board, {nl} in valves.csv, {bad} of the first {n} differ; arrival − t_s "
                         f"beyond the earliest: median {p50:.1f} ms, p99 {p99:.1f} ms, max {mx:.1f} ms"))
        info.append((f"{name} board gap histogram (ms)",
                     ", ".join(f"{k}: {v}" for k, v in b["gap_hist_ms"].items() if v)))

    # Everything else worth a look.
    for k in ("frames_matched", "frames_skipped", "frames_no_speed", "fail_safes", "late_transitions",
              "speed_events", "ticks", "wall_time_s", "total_m", "error"):
        if k in summary:
            v = summary[k]
            info.append((f"summary.json {k}", f"{v:.1f}" if isinstance(v, float) else str(v)))
    if stream:
        info.append(("streamer", f"{stream.get('frames_sent')} frames sent, {stream.get('late_frames')} later than one "
                     f"frame period, latest by {stream.get('max_late_ms', 0):.0f} ms"
                     + (f", error: {stream['error']}" if stream.get("error") else "")))
    try:
        with open(os.path.join(out, "report", "events.log"), errors="replace") as f:
            kinds = {}
            for line in f:
                text = line.split(" ", 1)[1] if " " in line else line
                key = re.sub(r"[0-9.]+", "#", text.strip())[:70]
                if not key.startswith("status:"):
                    kinds[key] = kinds.get(key, 0) + 1
        for k, v in sorted(kinds.items(), key=lambda kv: -kv[1])[:8]:
            info.append(("events.log", f"{v} x {k}"))
    except OSError:
        pass

    failed = [c for c in checks if c[3] is False]
    verdict = "FAIL" if failed or args.interrupted else "PASS"
    w1 = max(len(c[0]) for c in checks)
    w2 = max(len(c[1]) for c in checks)
    lines = [f"sflm soak: {out}", ""]
    lines.append(f"{'check':<{w1}}  {'measured':<{w2}}  {'bound':<12}  result")
    for name, measured, bound, ok in checks:
        res = "n/a" if ok is None else ("ok" if ok else "FAIL")
        lines.append(f"{name:<{w1}}  {measured:<{w2}}  {bound:<12}  {res}")
    lines.append("")
    for name, value in info:
        lines.append(f"  {name}: {value}")
    lines.append("")
    lines.append(f"verdict: {verdict}" + (f" ({len(failed)} check(s) failed)" if failed else ""))
    text = "\n".join(lines) + "\n"
    print(text, end="")
    with open(os.path.join(out, "soak_summary.txt"), "w") as f:
        f.write(text)
    raise SystemExit(0 if verdict == "PASS" else 1)


if __name__ == "__main__":
    main()
