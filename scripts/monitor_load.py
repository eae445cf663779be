#!/usr/bin/env python3
"""The loop's latency with the live monitor under a hostile load (docs/MONITOR.md).

    monitor_load.py [--sflm target/release/sflm] [--length 100] [--rounds 2] [--out DIR]

Plays one simulated recording (`sflm simulate --length M`) with --realtime, in rounds of three
runs each: without --monitor; with --monitor and no client; with --monitor and the load — 1000
idle TCP connections that never send a byte, ten viewers (each reads the event stream and
fetches the picture five times a second) and one client that opens the event stream with a
small receive buffer and never reads it. The clients run in a process of their own, 10 nicer
than sflm: on a tractor they are phones, here they share the machine's two cores. The loop's latency (a frame's arrival to its step
done: summary.json's latency_us) of each run is printed, and the p99 of all rounds of each
kind against the runs without the monitor. Only loopback is used; every client stops with its
run. Standard library only.
"""

import argparse
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time

IDLE = 1000
VIEWERS = 10


def clients(host, port):
    """The load, until SIGTERM: its counts as JSON on standard output."""
    addr = (host, port)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    counts = {"idle": 0, "pictures": 0, "events_bytes": 0}
    socks = []
    for _ in range(IDLE):
        socks.append(socket.create_connection(addr))
    counts["idle"] = len(socks)
    stalled = socket.socket()
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stalled.connect(addr)
    stalled.sendall(b"GET /api/events HTTP/1.1\r\nHost: x\r\n\r\n")
    socks.append(stalled)
    lock = threading.Lock()

    def viewer():
        s = socket.create_connection(addr)
        s.settimeout(0.2)
        s.sendall(b"GET /api/events HTTP/1.1\r\nHost: x\r\n\r\n")
        next_picture = time.monotonic()
        while not stop.is_set():
            try:
                n = len(s.recv(65536))
                if n == 0:
                    break
                with lock:
                    counts["events_bytes"] += n
            except (socket.timeout, OSError):
                pass
            if time.monotonic() >= next_picture:
                next_picture += 0.2
                try:
                    with socket.create_connection(addr, timeout=2) as f:
                        f.sendall(b"GET /api/frame.jpg HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
                        while f.recv(65536):
                            pass
                    with lock:
                        counts["pictures"] += 1
                except OSError:
                    pass
        s.close()

    threads = [threading.Thread(target=viewer, daemon=True) for _ in range(VIEWERS)]
    for t in threads:
        t.start()
    while not stop.is_set():
        stop.wait(0.5)
    for t in threads:
        t.join(timeout=2)
    print(json.dumps(counts), flush=True)


def run(sflm, recording, report, monitor, load):
    """One run; the summary's latency and, with the load, what the clients did."""
    shutil.rmtree(report, ignore_errors=True)
    cmd = [sflm, "run", "--input", recording, "--realtime", "-q", "--report", report]
    if monitor:
        cmd += ["--monitor", "127.0.0.1:0"]
    p = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    load_proc = None
    counts = {}
    if monitor:
        port = None
        while port is None:
            line = p.stderr.readline()
            if not line:
                raise SystemExit("sflm ended before printing its monitor's address")
            m = re.search(r"http://127\.0\.0\.1:(\d+)/\?token=", line)
            if m:
                port = m.group(1)
        if load:
            # The clients are phones on a tractor; here they share the machine, 10 nicer.
            load_proc = subprocess.Popen(["nice", "-n", "10", sys.executable, os.path.abspath(__file__),
                                          "--clients", f"127.0.0.1:{port}"], stdout=subprocess.PIPE, text=True)
    threading.Thread(target=lambda: [None for _ in p.stderr], daemon=True).start()
    code = p.wait()
    if load_proc:
        load_proc.send_signal(signal.SIGTERM)
        out, _ = load_proc.communicate(timeout=30)
        counts = json.loads(out.strip().splitlines()[-1]) if out.strip() else {}
    if code != 0:
        raise SystemExit(f"sflm exited {code} ({' '.join(cmd)})")
    with open(os.path.join(report, "summary.json")) as f:
        s = json.load(f)
    return s["latency_us"], s["frames"], counts


def percentile(values, q):
    v = sorted(values)
    return v[min(len(v) - 1, int(round(q * (len(v) - 1))))]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--sflm", default=os.path.join(here, "..", "target", "release", "sflm"))
    ap.add_argument("--length", default="100", help="metres of the simulated pass (2 m/s, 15 fps)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--out", default=os.path.join(here, "..", "target", "monitor-load"))
    ap.add_argument("--clients", metavar="HOST:PORT", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.clients:
        host, port = args.clients.rsplit(":", 1)
        clients(host, int(port))
        return 0
    os.makedirs(args.out, exist_ok=True)
    recording = os.path.join(args.out, "recording")
    if not os.path.exists(os.path.join(recording, "meta.json")):
        subprocess.run([args.sflm, "simulate", "--out", recording, "--length", args.length], check=True,
                       stdout=subprocess.DEVNULL)
    kinds = [("no monitor", False, False), ("monitor, no client", True, False),
             (f"monitor, {IDLE} idle + {VIEWERS} viewers + 1 stalled", True, True)]
    p99s = {k: [] for k, _, _ in kinds}
    for r in range(args.rounds):
        for kind, monitor, load in kinds:
            lat, frames, counts = run(args.sflm, recording, os.path.join(args.out, f"report-{r}"), monitor, load)
            p99s[kind].append(lat["p99"])
            extra = ""
            if load:
                extra = (f"; clients: {counts.get('idle')} idle, {counts.get('pictures')} pictures fetched, "
                         f"{counts.get('events_bytes', 0) // 1024} KiB of events read")
            print(f"round {r + 1}, {kind}: {frames} frames, latency median {lat['median'] / 1e3:.2f} ms, "
                  f"p99 {lat['p99'] / 1e3:.2f} ms, max {lat['max'] / 1e3:.2f} ms{extra}", flush=True)
    base = sum(p99s[kinds[0][0]]) / len(p99s[kinds[0][0]])
    print()
    print("| run | p99 of each round, ms | mean p99, ms | against no monitor |")
    print("| --- | --- | --- | --- |")
    for kind, _, _ in kinds:
        v = p99s[kind]
        mean = sum(v) / len(v)
        print(f"| {kind} | {', '.join(f'{x / 1e3:.2f}' for x in v)} | {mean / 1e3:.2f} | "
              f"{100 * (mean - base) / base:+.1f} % |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
