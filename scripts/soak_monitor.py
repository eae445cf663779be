#!/usr/bin/env python3
"""The sampler of scripts/soak: every --interval seconds, one CSV row about the sflm process.

    soak_monitor.py --pid PID --csv soak.csv --events REPORT/events.log \
        --stream stream.json --board serial=board_serial.json --board udp=board_udp.json

Columns: t_s (since the process started, from /proc/PID/stat), phase (`running` while the
streamer still sends frames, `ending` after it is done: the report is being written then, so
those rows are not used for the leak check), rss_kib and hwm_kib (VmRSS, VmHWM), cpu_s (user +
system), cpu_pct (over the interval), threads, fds, frames_sent (by the streamer), the last
`status:` line of events.log (its t, frames, matched, skipped, fail_safes, latency p50/p99/max
in µs, outputs_failing: whichever it has; empty until one appears), and per board its frames,
CRC/framing errors, longest gap (ms) and gaps beyond the timeout. Ends when the process does.
Standard library only.
"""

import argparse
import csv
import os
import signal
import sys
import time

from soak_common import parse_status, read_json

STATUS_KEYS = ("frames", "matched", "skipped", "fail_safes", "latency_p50_us", "latency_p99_us", "latency_max_us",
               "outputs_failing")
BOARD_KEYS = (("frames", "frames"), ("crc_errors", "crc"), ("max_gap_ms", "max_gap_ms"), ("timeouts", "timeouts"))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pid", type=int, required=True)
    ap.add_argument("--csv", required=True)
    ap.add_argument("--interval", type=float, default=10.0)
    ap.add_argument("--events", help="sflm's events.log (status lines)")
    ap.add_argument("--stream", help="the streamer's progress JSON")
    ap.add_argument("--board", action="append", default=[], help="NAME=stats.json (repeatable)")
    args = ap.parse_args()

    stop = []
    # Ctrl-C reaches every process of the terminal's group: this one keeps going until
    # scripts/soak ends it with SIGTERM, after sflm has finished.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    tck = os.sysconf("SC_CLK_TCK")
    boards = [b.partition("=")[::2] for b in args.board]
    header = ["t_s", "phase", "rss_kib", "hwm_kib", "cpu_s", "cpu_pct", "threads", "fds", "frames_sent"]
    header += ["status_t_s"] + [f"status_{k}" for k in STATUS_KEYS]
    for name, _ in boards:
        header += [f"{name}_{col}" for _, col in BOARD_KEYS]
    out = open(args.csv, "w", newline="")
    w = csv.writer(out)
    w.writerow(header)
    out.flush()

    events_pos, last_status = 0, None
    prev = None  # (t_s, cpu_s)
    proc = f"/proc/{args.pid}"
    next_at = time.monotonic()
    while not stop:
        try:
            with open(f"{proc}/stat") as f:
                stat = f.read()
            with open(f"{proc}/status") as f:
                status = f.read()
            fds = len(os.listdir(f"{proc}/fd"))
            with open("/proc/uptime") as f:
                uptime = float(f.read().split()[0])
        except (FileNotFoundError, ProcessLookupError):
            break
        except PermissionError as e:
            sys.exit(f"soak_monitor: {e}")
        fields = stat[stat.rindex(")") + 2:].split()
        if fields[0] == "Z":
            break
        # Fields after the command: 0 state, 11 utime, 12 stime, 17 num_threads, 19 starttime.
        cpu_s = (int(fields[11]) + int(fields[12])) / tck
        t_s = uptime - int(fields[19]) / tck
        kv = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
        rss = int(kv.get("VmRSS", "0 kB").split()[0])
        hwm = int(kv.get("VmHWM", "0 kB").split()[0])
        threads = int(kv.get("Threads", "0").strip())
        cpu_pct = ""
        if prev and t_s > prev[0]:
            cpu_pct = f"{100.0 * (cpu_s - prev[1]) / (t_s - prev[0]):.1f}"
        prev = (t_s, cpu_s)
        stream = read_json(args.stream) if args.stream else None
        frames_sent = stream.get("frames_sent", "") if stream else ""
        phase = "ending" if stream and stream.get("done") else "running"
        if args.events:
            try:
                with open(args.events, "rb") as f:
                    f.seek(events_pos)
                    chunk = f.read()
                # Only whole lines; a partial one is read again next time.
                cut = chunk.rfind(b"\n") + 1
                events_pos += cut
                for line in chunk[:cut].decode(errors="replace").splitlines():
                    s = parse_status(line)
                    if s:
                        last_status = s
            except OSError:
                pass
        row = [f"{t_s:.1f}", phase, rss, hwm, f"{cpu_s:.2f}", cpu_pct, threads, fds, frames_sent]
        if last_status:
            row += [f"{last_status['t']:.3f}"] + [
                ("%g" % last_status[k]) if isinstance(last_status.get(k), float) else last_status.get(k, "")
                for k in STATUS_KEYS
            ]
        else:
            row += [""] * (1 + len(STATUS_KEYS))
        for _, path in boards:
            b = read_json(path) or {}
            row += [b.get(k, "") for k, _ in BOARD_KEYS]
        w.writerow(row)
        out.flush()
        next_at += args.interval
        while not stop and time.monotonic() < next_at:
            if not os.path.exists(proc):
                break
            time.sleep(min(0.25, max(0.0, next_at - time.monotonic())))
    out.close()


if __name__ == "__main__":
    main()
