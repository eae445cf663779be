#!/usr/bin/env python3
"""A GPS for scripts/soak: $GPRMC + $GPVTG at a constant speed along a straight line.

    soak_nmea.py udp 127.0.0.1:PORT [--rate 10] [--speed 2.0]    # live, one datagram per fix
    soak_nmea.py log FILE --seconds 3700 [--rate 10]              # a log for gpsfake

Each fix is one RMC then one VTG (docs/GPS.md), valid checksums, status/mode A. The vehicle
starts at --lat/--lon and drives --speed m/s on --heading degrees; the RMC carries the UTC
time of the fix (today, from the start time) and the speed in knots (2.0 m/s = 3.888 kn), the
VTG the same speed in knots and km/h. Live fixes are sent at start + k/rate on the monotonic
clock until SIGTERM (Ctrl-C is ignored) or --seconds; a stats JSON (--stats) says how many were sent.
Standard library only.
"""

import argparse
import datetime
import math
import signal
import socket
import sys
import time

from soak_common import Every, write_json

EARTH_R_M = 6_371_008.8
KNOT_MPS = 1852.0 / 3600.0


def checksum(body):
    c = 0
    for b in body.encode("ascii"):
        c ^= b
    return f"{c:02X}"


def sentence(body):
    return f"${body}*{checksum(body)}\r\n"


def ddmm(deg, lat):
    hemi = ("N" if deg >= 0 else "S") if lat else ("E" if deg >= 0 else "W")
    deg = abs(deg)
    d = int(deg)
    m = (deg - d) * 60.0
    if round(m, 5) >= 60.0:
        d, m = d + 1, 0.0
    return (f"{d:02d}{m:08.5f}" if lat else f"{d:03d}{m:08.5f}"), hemi


def fix(t_s, start_utc, args):
    """The two sentences of the fix at t_s seconds after the start."""
    along = args.speed * t_s
    h = math.radians(args.heading)
    lat = args.lat + math.degrees(along * math.cos(h) / EARTH_R_M)
    lon = args.lon + math.degrees(along * math.sin(h) / (EARTH_R_M * math.cos(math.radians(args.lat))))
    utc = start_utc + datetime.timedelta(seconds=t_s)
    hms = utc.strftime("%H%M%S") + f".{utc.microsecond // 10000:02d}"
    date = utc.strftime("%d%m%y")
    la, lah = ddmm(lat, True)
    lo, loh = ddmm(lon, False)
    kn = args.speed / KNOT_MPS
    kmh = args.speed * 3.6
    rmc = sentence(f"GPRMC,{hms},A,{la},{lah},{lo},{loh},{kn:.3f},{args.heading:.1f},{date},,,A")
    vtg = sentence(f"GPVTG,{args.heading:.1f},T,,M,{kn:.3f},N,{kmh:.3f},K,A")
    return rmc + vtg


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mode", choices=("udp", "log"))
    ap.add_argument("target", help="HOST:PORT (udp) or FILE (log)")
    ap.add_argument("--rate", type=float, default=10.0, help="fixes per second")
    ap.add_argument("--speed", type=float, default=2.0, help="m/s")
    ap.add_argument("--heading", type=float, default=40.0, help="degrees true")
    ap.add_argument("--lat", type=float, default=44.8)
    ap.add_argument("--lon", type=float, default=10.3)
    ap.add_argument("--seconds", type=float, default=None, help="stop after this long (log: its length)")
    ap.add_argument("--stats", help="JSON stats file (udp), rewritten every second and at the end")
    args = ap.parse_args()

    start_utc = datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0)
    period = 1.0 / args.rate

    if args.mode == "log":
        if args.seconds is None:
            sys.exit("soak_nmea: log needs --seconds")
        n = int(args.seconds * args.rate) + 1
        with open(args.target, "w", newline="") as f:
            for k in range(n):
                f.write(fix(k * period, start_utc, args))
        print(f"soak_nmea: wrote {n} fixes ({n * period:.0f} s at {args.rate} Hz) to {args.target}", file=sys.stderr)
        return

    host, _, port = args.target.rpartition(":")
    addr = (host.strip("[]"), int(port))
    sock = socket.socket(socket.AF_INET6 if ":" in addr[0] else socket.AF_INET, socket.SOCK_DGRAM)
    stop = []
    # Ctrl-C reaches every process of the terminal's group: this one keeps going until
    # scripts/soak ends it with SIGTERM, after sflm has finished.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    state = {"fixes_sent": 0, "send_errors": 0, "last_error": None, "rate_hz": args.rate, "speed_mps": args.speed}

    def save():
        if args.stats:
            write_json(args.stats, state)

    start = time.monotonic()
    saving = Every(1.0, since=start)
    k = 0
    while not stop:
        due = start + k * period
        now = time.monotonic()
        if args.seconds is not None and due - start > args.seconds:
            break
        if now < due:
            time.sleep(min(due - now, 0.2))
            continue
        try:
            sock.sendto(fix(k * period, start_utc, args).encode("ascii"), addr)
            state["fixes_sent"] += 1
        except OSError as e:
            # Nothing listening yet gives ECONNREFUSED on some systems: count it, go on.
            state["send_errors"] += 1
            state["last_error"] = str(e)
        k += 1
        if saving.due(now):
            save()
    save()


if __name__ == "__main__":
    main()
