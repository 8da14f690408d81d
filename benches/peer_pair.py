#!/usr/bin/env python3
"""Writes flow.py's warped pair of the peers (../shared/peers) to disk, for registering the very
same pair with faceblend, and prints OpenCV DIS's end-point error on it.

usage (in the peers' virtualenv, see side_by_side.py):
    DIR/.venv/bin/python benches/peer_pair.py --peers DIR --out PAIR_DIR [--size 1024]
then
    cargo run --release -p faceblend --example register_pair -- \
        PAIR_DIR/first.png PAIR_DIR/last.png --truth PAIR_DIR/truth.f32

first.png is flow.py's I0 and last.png its I1 (grey, 8 bit), so that faceblend's convention
T_first(x) ≈ T_last(x + d(x)) is OpenCV's I0(x) ≈ I1(x + f(x)) and the ground truth f is the
field d to recover. truth.f32 holds f as little-endian f32, row-major (height, width, 2),
(x, y) per texel.
"""
import argparse
import json
import os
import sys


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--peers", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--size", type=int, default=1024)
    a = ap.parse_args()
    sys.path.insert(0, os.path.abspath(a.peers))
    import cv2
    import numpy as np

    import flow

    i0, i1, gt, resid = flow.make_pair(a.size)
    os.makedirs(a.out, exist_ok=True)
    cv2.imwrite(os.path.join(a.out, "first.png"), i0)
    cv2.imwrite(os.path.join(a.out, "last.png"), i1)
    gt.astype("<f4").tofile(os.path.join(a.out, "truth.f32"))
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    f = dis.calc(i0, i1, None)
    print(json.dumps({
        "size": a.size,
        "truth_max_px": float(np.linalg.norm(gt, axis=2).max()),
        "truth_fixed_point_residual": resid,
        "epe_zero_flow": flow.epe(np.zeros_like(gt), gt),
        "dis_medium_epe": flow.epe(f, gt),
        "dis_medium_epe_interior": flow.epe(f, gt, 16),
    }))


if __name__ == "__main__":
    main()
