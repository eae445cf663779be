#!/usr/bin/env python3
"""A valve board for scripts/soak: decodes sflm's valve frames (docs/VALVES.md) and keeps count.

    soak_board.py serial PTY --stats FILE            # the far end of a socat pty pair
    soak_board.py udp 127.0.0.1:0 --stats FILE --port-file FILE

The frame: start 0xA5, sequence number, nozzle count N (1..64), mode (0 mask, 1 duty), the
states (ceil(N/8) mask bytes or N duty bytes), CRC-16/CCITT-FALSE of everything after the
start byte, high byte first. The serial stream is decoded as the firmware's StreamDecoder does
(drop bytes to a start byte; a candidate that does not check drops only its start byte); a
UDP datagram must be exactly one frame.

Counted: frames, bytes skipped, rejected candidates and bad datagrams (CRC or framing errors),
sequence-number gaps, frames per second (the busiest second and a histogram of the gaps
between frames), the longest gap between two valid frames and every gap beyond the board's
timeout (3 heartbeats, --timeout-ms 300), with the time it happened. The board "closes its
valves" on such a gap, as the firmware would; the count is what the soak judges. --changes
logs every change of the states with its arrival time (CLOCK_MONOTONIC). Stats are rewritten
as JSON every second and on SIGTERM, which ends the board (Ctrl-C is ignored). Standard
library only.
"""

import argparse
import os
import select
import signal
import socket
import termios
import time
import tty

from soak_common import Every, write_atomically, write_json

START = 0xA5
MAX_NOZZLES = 64
MAX_FRAME = 4 + MAX_NOZZLES + 2
# Histogram of the gaps between consecutive frames, upper bounds in ms.
GAP_BINS_MS = (1, 5, 20, 50, 90, 110, 150, 200, 300, 1000, float("inf"))


def crc16(data):
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


assert crc16(b"123456789") == 0x29B1
assert crc16(bytes.fromhex("2A06002D")) == 0x9C4A


def frame_len(count, mode):
    return 4 + ((count + 7) // 8 if mode == 0 else count) + 2


def check(buf):
    """None if buf (exactly one frame's bytes) is a valid frame, else the reason."""
    count, mode = buf[2], buf[3]
    payload = buf[4:-2]
    found = (buf[-2] << 8) | buf[-1]
    if crc16(buf[1:-2]) != found:
        return "checksum"
    if mode == 0:
        mask = int.from_bytes(payload, "little")
        if mask >> count:
            return "unused bits"
    return None


class Board:
    def __init__(self, name, timeout_ms, changes=None):
        self.name = name
        # A line per change of the states: arrival (CLOCK_MONOTONIC, s), sequence number, payload.
        self.changes = changes
        self.timeout_s = timeout_ms / 1e3
        self.started = time.monotonic()
        self.frames = 0
        self.bytes = 0
        self.skipped_bytes = 0
        self.rejected = 0  # candidates or datagrams that did not decode (CRC, framing)
        self.reject_reasons = {}
        self.seq_gaps = 0  # frames missing by the sequence number
        self.last_seq = None
        self.nozzles = None
        self.modes = set()
        self.first_t = None
        self.last_t = None
        self.max_gap_s = 0.0
        self.max_gap_at_s = None
        self.min_gap_s = None
        # Gaps beyond the timeout: [at_s since start, gap_ms, frames right after, CLOCK_MONOTONIC
        # of the frame that ended it].
        self.timeouts = []
        self.burst_from = None
        self.gap_hist = [0] * len(GAP_BINS_MS)
        self.per_second = {}  # whole second since the first frame -> frames
        self.state_changes = 0
        self.last_payload = None
        self.open_frames = 0  # frames with any nozzle on
        self.hangups = 0  # serial: the pty's other end closed

    def frame(self, buf, t):
        self.frames += 1
        seq, count, mode = buf[1], buf[2], buf[3]
        self.nozzles = count
        self.modes.add(mode)
        if self.last_seq is not None:
            self.seq_gaps += (seq - self.last_seq - 1) % 256
        self.last_seq = seq
        payload = bytes(buf[4:-2])
        if payload != self.last_payload:
            self.state_changes += 1
            self.last_payload = payload
            if self.changes:
                self.changes.write(f"{t:.6f},{seq},{payload.hex()}\n")
                self.changes.flush()
        if any(payload):
            self.open_frames += 1
        if self.first_t is None:
            self.first_t = t
        else:
            gap = t - self.last_t
            if gap > self.max_gap_s:
                self.max_gap_s, self.max_gap_at_s = gap, self.last_t - self.started
            if self.min_gap_s is None or gap < self.min_gap_s:
                self.min_gap_s = gap
            ms = gap * 1e3
            for i, b in enumerate(GAP_BINS_MS):
                if ms <= b:
                    self.gap_hist[i] += 1
                    break
            if gap > self.timeout_s:
                # The firmware would have closed every valve here. The third number counts the
                # frames that come within 5 ms after it: a backlog means the sender had sent them
                # in time and the link (here, the pty relay) held them up.
                self.timeouts.append([round(self.last_t - self.started, 3), round(gap * 1e3, 1), 0, round(t, 6)])
                self.burst_from = t
            elif self.burst_from is not None and t - self.burst_from <= 0.005:
                self.timeouts[-1][2] += 1
            else:
                self.burst_from = None
        self.last_t = t
        sec = int(t - self.first_t)
        self.per_second[sec] = self.per_second.get(sec, 0) + 1

    def reject(self, reason):
        self.rejected += 1
        self.reject_reasons[reason] = self.reject_reasons.get(reason, 0) + 1

    def stats(self):
        now = time.monotonic()
        secs = sorted(self.per_second)
        # Whole seconds only: the first and the current one are partial.
        full = [self.per_second[s] for s in secs[1:-1]]
        span = (self.last_t - self.first_t) if self.frames > 1 else 0.0
        return {
            "name": self.name,
            "uptime_s": round(now - self.started, 3),
            "frames": self.frames,
            "bytes": self.bytes,
            "nozzles": self.nozzles,
            "modes": sorted(self.modes),
            "crc_errors": self.rejected,
            "reject_reasons": self.reject_reasons,
            "skipped_bytes": self.skipped_bytes,
            "seq_gaps": self.seq_gaps,
            "hangups": self.hangups,
            "state_changes": self.state_changes,
            "open_frames": self.open_frames,
            "first_frame_s": None if self.first_t is None else round(self.first_t - self.started, 3),
            "last_frame_s": None if self.last_t is None else round(self.last_t - self.started, 3),
            "since_last_frame_s": None if self.last_t is None else round(now - self.last_t, 3),
            "mean_fps": round((self.frames - 1) / span, 3) if span > 0 else None,
            "max_fps_1s": max(full) if full else None,
            "min_fps_1s": min(full) if full else None,
            "max_gap_ms": round(self.max_gap_s * 1e3, 1),
            "max_gap_at_s": None if self.max_gap_at_s is None else round(self.max_gap_at_s, 3),
            "min_gap_ms": None if self.min_gap_s is None else round(self.min_gap_s * 1e3, 3),
            "timeout_ms": self.timeout_s * 1e3,
            "timeouts": len(self.timeouts),
            "timeout_list": self.timeouts[:50],
            "gap_hist_ms": {("<=%g" % b if b != float("inf") else ">1000"): n for b, n in zip(GAP_BINS_MS, self.gap_hist)},
        }


class StreamDecoder:
    """docs/VALVES.md, "Decoding a stream"."""

    def __init__(self, board):
        self.board = board
        self.buf = bytearray()

    def feed(self, data, t):
        b = self.board
        b.bytes += len(data)
        self.buf += data
        buf = self.buf
        while buf:
            if buf[0] != START:
                i = buf.find(START)
                n = len(buf) if i < 0 else i
                b.skipped_bytes += n
                del buf[:n]
                continue
            if len(buf) < 4:
                if len(buf) >= 3 and not (1 <= buf[2] <= MAX_NOZZLES):
                    b.reject("nozzle count")
                    del buf[:1]
                    continue
                break
            count, mode = buf[2], buf[3]
            if not (1 <= count <= MAX_NOZZLES):
                b.reject("nozzle count")
                del buf[:1]
                continue
            if mode not in (0, 1):
                b.reject("mode")
                del buf[:1]
                continue
            n = frame_len(count, mode)
            if len(buf) < n:
                break
            why = check(buf[:n])
            if why is None:
                b.frame(buf[:n], t)
                del buf[:n]
            else:
                b.reject(why)
                del buf[:1]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("kind", choices=("serial", "udp"))
    ap.add_argument("where", help="the pty's path (serial) or HOST:PORT to bind (udp; port 0: a free one)")
    ap.add_argument("--stats", required=True, help="JSON stats file")
    ap.add_argument("--port-file", help="udp: write the bound port here")
    ap.add_argument("--timeout-ms", type=float, default=300.0, help="the board's timeout (3 heartbeats)")
    ap.add_argument("--changes", help="CSV of every change of the states: monotonic_s,seq,payload_hex")
    args = ap.parse_args()

    stop = []
    # Ctrl-C reaches every process of the terminal's group: this one keeps going until
    # scripts/soak ends it with SIGTERM, after sflm has finished.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    changes = None
    if args.changes:
        changes = open(args.changes, "w")
        changes.write("monotonic_s,seq,payload_hex\n")
    board = Board(f"{args.kind}:{args.where}", args.timeout_ms, changes)

    def save():
        write_json(args.stats, board.stats(), indent=1)

    if args.kind == "serial":
        fd = os.open(args.where, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            tty.setraw(fd)
        except termios.error:
            pass
        dec = StreamDecoder(board)
        read = lambda: os.read(fd, 4096)
    else:
        host, _, port = args.where.rpartition(":")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind((host, int(port)))
        sock.setblocking(False)
        fd = sock.fileno()
        if args.port_file:
            write_atomically(args.port_file, str(sock.getsockname()[1]))
        read = lambda: sock.recv(4096)

    save()
    saving = Every(1.0, since=time.monotonic())
    hung_up = False
    while not stop:
        try:
            r, _, _ = select.select([fd], [], [], 0.1)
        except InterruptedError:
            continue
        if r:
            t = time.monotonic()
            try:
                data = read()
            except BlockingIOError:
                data = None
            except OSError:
                # EIO: the pty's other end is closed (sflm or socat gone). Wait for SIGTERM.
                if not hung_up:
                    hung_up = True
                    board.hangups += 1
                time.sleep(0.1)
                data = None
            if data == b"" and args.kind == "serial":
                time.sleep(0.1)
            elif data:
                hung_up = False
                if args.kind == "serial":
                    dec.feed(data, t)
                else:
                    board.bytes += len(data)
                    if len(data) < 7 or data[0] != START or not (1 <= data[2] <= MAX_NOZZLES) or data[3] not in (0, 1) \
                            or len(data) != frame_len(data[2], data[3]):
                        board.reject("framing")
                    else:
                        why = check(data)
                        if why is None:
                            board.frame(data, t)
                        else:
                            board.reject(why)
        if saving.due(time.monotonic()):
            save()
    save()


if __name__ == "__main__":
    main()
