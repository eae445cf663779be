"""What the helpers of scripts/soak share: reading a JSON file another helper may be rewriting,
writing a file so that a reader never sees half of it, and a clock that says when a second has
gone by (the stats and progress files are rewritten once a second). Imported by soak_board.py,
soak_nmea.py, soak_stream.py, soak_monitor.py and soak_verdict.py, which scripts/soak runs from
this directory. Standard library only.
"""

import json
import re
import os


def read_json(path):
    """The JSON in `path`, or None where the file is missing or not JSON (yet)."""
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def write_atomically(path, text):
    """Writes `text` to `path` through `path`.tmp renamed into place: a reader sees the old file
    or the new one, never half of either."""
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def write_json(path, obj, **dump_args):
    """Writes `obj` to `path` as JSON (json.dump's `dump_args`), atomically."""
    write_atomically(path, json.dumps(obj, **dump_args))


class Every:
    """`due(now)` is true at most once per `period_s` seconds of `now` (time.monotonic()), the
    first time `period_s` after `since`."""

    def __init__(self, period_s, since):
        self.period_s = period_s
        self.last = since

    def due(self, now):
        if now - self.last >= self.period_s:
            self.last = now
            return True
        return False


# The events log's status line: `t=60.000s status: frames=900 latency_p50_us=575 ...`.
STATUS = re.compile(r"^t=(?P<t>[0-9.]+)s status: (?P<rest>.*)$")


def parse_status(line):
    """The `key=value` fields of a status line and its time `t`, numbers as floats; None for
    any other line (anything without `=`, e.g. `(last 900 frames)`, is left out)."""
    m = STATUS.match(line.strip())
    if not m:
        return None
    d = {"t": float(m.group("t"))}
    for kv in m.group("rest").split():
        k, _, v = kv.partition("=")
        if k and v:
            try:
                d[k] = float(v)
            except ValueError:
                d[k] = v
    return d
