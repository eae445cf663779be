#!/usr/bin/env python3
"""Greedy set cover of a corpus: `cover.py MAPS CORPUS OUT [MAX_FILES]`.

MAPS holds one afl-showmap edge list per input of CORPUS (`afl-showmap -e -i CORPUS -o MAPS`).
Copies to OUT the fewest inputs it can find that together reach every edge the whole corpus
reaches: the input that adds the most new edges first (the smaller on a tie), and so on.
At most MAX_FILES (default 200) are kept: the ones that reach the most, so a corpus that
needs more to reach everything (toml's and serde_json's many edges) keeps the most it can in a
size that the replay tests run in a moment; the next fuzzing run finds the rest again.
"""
import os
import shutil
import sys

maps, corpus, out = sys.argv[1:4]
max_files = int(sys.argv[4]) if len(sys.argv) > 4 else 200
edges = {}
for name in os.listdir(maps):
    with open(os.path.join(maps, name)) as f:
        edges[name] = {line.split(":")[0] for line in f if line.strip()}
size = {name: os.path.getsize(os.path.join(corpus, name)) for name in edges}
left = set().union(*edges.values())
total = len(left)
chosen = []
while left and len(chosen) < max_files:
    best = max(edges, key=lambda n: (len(edges[n] & left), -size[n]))
    gain = edges[best] & left
    if not gain:
        break
    chosen.append(best)
    left -= gain
os.makedirs(out, exist_ok=True)
for name in chosen:
    shutil.copy(os.path.join(corpus, name), os.path.join(out, name))
reached = total - len(left)
print(f"{len(chosen)} of {len(edges)} inputs reach {reached} of the {total} edges ({100 * reached / max(total, 1):.1f} %)")
