#!/usr/bin/env python3
"""OpenCV DIS medium and faceblend's registration on the very same pairs, in alternating rounds.

usage (in a virtualenv with numpy and opencv-python-headless; the pairs from peer_pair.py):
    cargo build --release -p faceblend --example register_pair
    VENV/bin/python benches/register_side_by_side.py PAIR_DIR [PAIR_DIR ...]
        [--rounds 5] [--repeats 7] [--threads 2] [--register PATH] [-- REGISTER_PAIR_OPTIONS]

Each round times, per pair, DIS medium (`--repeats` calls of `calc` on the grey pair, median,
with `cv2.setNumThreads(--threads)`) and then `register_pair --repeats` on the same files
(its printed median), back to back, so both see the same machine; the machine's speed drifts by
up to 1.5x within minutes, which one measurement of each would read as a difference of the
methods. The table gives, per pair, the median over the rounds of each side's medians, their
ratio (ours / DIS: below 1, ours is faster), the rounds themselves, and both end-point errors
against the pair's truth.f32.
"""
import argparse
import os
import re
import statistics
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main():
    argv = sys.argv[1:]
    extra = []
    if "--" in argv:
        k = argv.index("--")
        argv, extra = argv[:k], argv[k + 1:]
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("pairs", nargs="+", help="directories holding first.png, last.png, truth.f32")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--threads", type=int, default=2, help="cv2.setNumThreads")
    ap.add_argument("--register", default=os.path.join(
        ROOT, "target", "release", "examples", "register_pair"))
    a = ap.parse_args(argv)
    import cv2
    import numpy as np

    cv2.setNumThreads(a.threads)
    if not os.path.exists(a.register):
        sys.exit(f"{a.register} not found: cargo build --release -p faceblend --example register_pair")
    rows = {p: {"dis": [], "ours": []} for p in a.pairs}
    for _ in range(a.rounds):
        for p in a.pairs:
            first, last, truth = (os.path.join(p, f) for f in ("first.png", "last.png", "truth.f32"))
            i0 = cv2.imread(first, cv2.IMREAD_GRAYSCALE)
            i1 = cv2.imread(last, cv2.IMREAD_GRAYSCALE)
            if i0 is None or i1 is None or i0.shape != i1.shape:
                sys.exit(f"{p}: first.png and last.png must be readable images of one size")
            gt = np.fromfile(truth, dtype="<f4").reshape(i0.shape[0], i0.shape[1], 2)
            dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
            ts = []
            for _ in range(a.repeats):
                t = time.perf_counter()
                f = dis.calc(i0, i1, None)
                ts.append((time.perf_counter() - t) * 1e3)
            rows[p]["dis"].append(statistics.median(ts))
            rows[p]["epe_dis"] = float(np.linalg.norm(f - gt, axis=2).mean())
            out = subprocess.run(
                [a.register, first, last, "--truth", truth, "--repeats", str(a.repeats)] + extra,
                capture_output=True, text=True, check=True).stdout
            rows[p]["ours"].append(float(re.search(r"registered in ([0-9.]+) ms", out).group(1)))
            rows[p]["epe_ours"] = float(re.search(r"end-point error ([0-9.]+) px", out).group(1))
    print("| pair | ours | DIS medium | ours / DIS | rounds, ours | rounds, DIS | end-point error, ours / DIS |")
    print("|---|---|---|---|---|---|---|")
    for p in a.pairs:
        r = rows[p]
        ours, dis = statistics.median(r["ours"]), statistics.median(r["dis"])
        fmt = lambda v: ", ".join(f"{x:.0f}" for x in v)
        print(f"| {os.path.basename(os.path.normpath(p))} | {ours:.1f} ms | {dis:.1f} ms | {ours / dis:.2f} "
              f"| {fmt(r['ours'])} | {fmt(r['dis'])} | {r['epe_ours']:.3f} / {r['epe_dis']:.3f} px |")


if __name__ == "__main__":
    main()
