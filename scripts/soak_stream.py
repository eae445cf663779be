#!/usr/bin/env python3
"""Stream a recording's frames as YUV4MPEG2 (4:2:0, C420jpeg) on a pipe, looped, paced.

Part of scripts/soak. Every PNG of RECORDING/frames is converted once to a Y4M payload
(BT.601 limited range, as sflm's own reader and writer use, chroma the mean of each 2x2 block),
then the payloads are written in a loop until --frames frames are sent:

    soak_stream.py --rec DIR --frames 54000 --fps 15 --out FIFO --progress FILE

--pace stream (the default) sends frame k at start + k/fps, as a camera delivers frames;
--pace none writes as fast as the pipe takes them (then `sflm run --realtime` paces).
The progress file (JSON, rewritten every second and at the end) says how many frames were
sent and how late the writes were. Needs Pillow (PNG decoding); standard library otherwise.
"""

import argparse
import os
import signal
import sys
import time

from soak_common import Every, write_json

# BT.601 limited range, the coefficients of crates/sflm-io/src/yuv.rs.
KR, KB = 0.299, 0.114
KG = 1.0 - KR - KB
Y_M = (219 / 255 * KR, 219 / 255 * KG, 219 / 255 * KB, 16.0)
CB_M = (-112 / 255 * KR / (1 - KB), -112 / 255 * KG / (1 - KB), 112 / 255, 128.0)
CR_M = (112 / 255, -112 / 255 * KG / (1 - KR), -112 / 255 * KB / (1 - KR), 128.0)


def convert(path):
    """One PNG to (width, height, Y4M payload: Y plane, Cb, Cr at half size)."""
    from PIL import Image

    im = Image.open(path).convert("RGB")
    w, h = im.size
    ycc = im.convert("RGB", matrix=Y_M + CB_M + CR_M)
    y, cb, cr = ycc.split()
    cw, ch = (w + 1) // 2, (h + 1) // 2
    # The mean of each 2x2 block (the edge blocks of odd sizes average what they cover).
    cb = cb.resize((cw, ch), Image.BOX)
    cr = cr.resize((cw, ch), Image.BOX)
    return w, h, y.tobytes() + cb.tobytes() + cr.tobytes()


def write_all(fd, data):
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rec", required=True, help="recording directory (sflm simulate --out)")
    ap.add_argument("--frames", type=int, required=True, help="frames to send in all (looping)")
    ap.add_argument("--fps", type=float, default=15.0)
    ap.add_argument("--out", default="-", help="where to write: a FIFO or file, or - for stdout")
    ap.add_argument("--pace", choices=("stream", "none"), default="stream")
    ap.add_argument("--progress", help="JSON progress file")
    ap.add_argument("--ready", help="touch this file once the frames are converted")
    args = ap.parse_args()

    stopping = []
    # SIGTERM or Ctrl-C: stop at a frame boundary, so sflm sees a clean end of stream.
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(1))
    signal.signal(signal.SIGINT, lambda *_: stopping.append(1))
    signal.signal(signal.SIGPIPE, signal.SIG_IGN)  # EPIPE as BrokenPipeError

    frames_dir = os.path.join(args.rec, "frames")
    names = sorted(n for n in os.listdir(frames_dir) if n.lower().endswith(".png"))
    if not names:
        sys.exit(f"soak_stream: no PNG frames in {frames_dir}")
    t0 = time.monotonic()
    payloads, size = [], None
    for n in names:
        w, h, p = convert(os.path.join(frames_dir, n))
        if size is None:
            size = (w, h)
        elif size != (w, h):
            sys.exit(f"soak_stream: {n} is {w}x{h}, the first frame {size[0]}x{size[1]}")
        payloads.append(b"FRAME\n" + p)
    print(
        f"soak_stream: {len(payloads)} frames of {size[0]}x{size[1]} converted in {time.monotonic() - t0:.1f} s "
        f"({len(payloads[0]) - 6} bytes each)",
        file=sys.stderr,
        flush=True,
    )
    if args.ready:
        open(args.ready, "w").close()

    # F: the frame rate as a fraction (15 -> 15:1, 29.97 -> 30000:1001).
    num, den = (int(round(args.fps)), 1) if abs(args.fps - round(args.fps)) < 1e-9 else (int(round(args.fps * 1001)), 1001)
    header = f"YUV4MPEG2 W{size[0]} H{size[1]} F{num}:{den} Ip A1:1 C420jpeg\n".encode()

    fd = 1 if args.out == "-" else os.open(args.out, os.O_WRONLY)
    state = {"frames_sent": 0, "frames_planned": args.frames, "loop_frames": len(payloads), "done": False,
             "error": None, "late_frames": 0, "late_list": [], "max_late_ms": 0.0, "started_unix": None, "elapsed_s": 0.0}

    def save():
        if args.progress:
            write_json(args.progress, state)

    period = 1.0 / args.fps
    try:
        write_all(fd, header)
        start = time.monotonic()
        state["started_unix"] = time.time()
        saving = Every(1.0, since=start)
        for k in range(args.frames):
            if stopping:
                state["error"] = "stopped by a signal"
                break
            if args.pace == "stream":
                due = start + k * period
                now = time.monotonic()
                if now < due:
                    time.sleep(due - now)
                else:
                    late = (now - due) * 1e3
                    # Late by more than a frame period: the reader did not keep up.
                    if late > period * 1e3:
                        state["late_frames"] += 1
                        if len(state["late_list"]) < 200:
                            # CLOCK_MONOTONIC, as the boards stamp frames: the verdict matches them.
                            state["late_list"].append([round(due, 6), round(late, 1)])
                    state["max_late_ms"] = max(state["max_late_ms"], late)
            write_all(fd, payloads[k % len(payloads)])
            state["frames_sent"] = k + 1
            now = time.monotonic()
            if saving.due(now):
                state["elapsed_s"] = now - start
                save()
        state["elapsed_s"] = time.monotonic() - start
    except BrokenPipeError:
        state["error"] = "the reader closed the pipe (sflm exited?)"
    except OSError as e:
        state["error"] = f"write failed: {e}"
    finally:
        state["done"] = True
        save()
        if fd != 1:
            os.close(fd)
    print(f"soak_stream: sent {state['frames_sent']} of {args.frames} frames"
          + (f" ({state['error']})" if state["error"] else ""), file=sys.stderr, flush=True)
    sys.exit(0 if state["frames_sent"] == args.frames else 1)


if __name__ == "__main__":
    main()
