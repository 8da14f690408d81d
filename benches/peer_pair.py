#!/usr/bin/env python3
"""Writes a warped pair with ground truth to disk, for registering the very same pair with
faceblend, and prints OpenCV DIS medium's end-point error and median time on it.

usage (in a virtualenv with numpy, opencv-python-headless and scikit-image):
    VENV/bin/python benches/peer_pair.py --peers DIR --out PAIR_DIR [--size 1024]
        [--field smooth|bumps|affine|similarity] [--image FACE.png] [--repeats 7]
then
    cargo run --release -p faceblend --example register_pair -- \
        PAIR_DIR/first.png PAIR_DIR/last.png --truth PAIR_DIR/truth.f32

The image is flow.py's grey astronaut (a face photograph), or with --image any picture (grey,
resized to the size with cv2.INTER_CUBIC), e.g. the synthetic actor's face texture:
    cargo run --release -p tools --example actor_texture -- FACE.png
Fields:
  smooth  flow.py's own pair: 4 sinusoids per component, at most 5 px (the default).
  bumps   local Gaussian bumps: 12 bumps, centres in the middle 70 % of the image, widths 4-10 %
          of the side, the largest |d| 3 px at 1024^2 (scaled with the size).
  affine  the bumps plus a global similarity about the image centre: 1 % scale and 0.5 degree
          rotation (up to ~7 px at the middle of a 1024^2 image's sides, ~10 px at its corners),
          the small global motion between two takes.
  similarity  that global similarity alone.

first.png is I0 and last.png is I1 = I0(y + d(y)) (grey, 8 bit), so that faceblend's convention
T_first(x) ≈ T_last(x + f(x)) is OpenCV's I0(x) ≈ I1(x + f(x)) and the ground truth
f(x) = -d(x + f(x)) (solved by fixed-point iteration, as flow.py does) is the field to recover.
truth.f32 holds f as little-endian f32, row-major (height, width, 2), (x, y) per texel.
"""
import argparse
import json
import os
import sys

BUMPS = 12
BUMP_MAX_PX_AT_1024 = 3.0
SCALE = 0.01
ROTATION_DEG = 0.5


def bumps(n, rng):
    import numpy as np

    yy, xx = np.mgrid[0:n, 0:n].astype(np.float64)
    d = np.zeros((n, n, 2))
    for _ in range(BUMPS):
        cx, cy = rng.uniform(0.15, 0.85, 2) * n
        sigma = rng.uniform(0.04, 0.10) * n
        ang = rng.uniform(0, 2 * np.pi)
        amp = rng.uniform(0.5, 1.0)
        g = amp * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * sigma ** 2))
        d[..., 0] += g * np.cos(ang)
        d[..., 1] += g * np.sin(ang)
    mag = np.linalg.norm(d, axis=2).max()
    return d * (BUMP_MAX_PX_AT_1024 * n / 1024 / mag)


def similarity(n):
    import numpy as np

    yy, xx = np.mgrid[0:n, 0:n].astype(np.float64)
    c = (n - 1) / 2
    th = np.deg2rad(ROTATION_DEG)
    a = (1 + SCALE) * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]) - np.eye(2)
    x, y = xx - c, yy - c
    return np.stack([a[0, 0] * x + a[0, 1] * y, a[1, 0] * x + a[1, 1] * y], 2)


def load_grey(path, n):
    import cv2

    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if img is None:
        sys.exit(f"peer_pair: cannot read {path}")
    if img.shape != (n, n):
        img = cv2.resize(img, (n, n), interpolation=cv2.INTER_CUBIC)
    return img


def make_pair(n, field, image=None, seed=0):
    import cv2
    import numpy as np

    import common
    import flow

    rng = np.random.default_rng(seed)
    i0 = common.gray_image("astronaut", n) if image is None else load_grey(image, n)
    if field == "smooth":
        d = flow.displacement(n, rng)
    elif field == "similarity":
        d = similarity(n)
    else:
        d = bumps(n, rng)
    if field == "affine":
        d = d + similarity(n)
    d = d.astype(np.float32)
    yy, xx = np.mgrid[0:n, 0:n].astype(np.float32)
    i1 = cv2.remap(i0, xx + d[..., 0], yy + d[..., 1], cv2.INTER_LINEAR,
                   borderMode=cv2.BORDER_REFLECT)
    f = -d.copy()
    for _ in range(50):
        f_new = -flow.bilinear(d, xx + f[..., 0], yy + f[..., 1])
        delta = np.abs(f_new - f).max()
        f = f_new
        if delta < 1e-6:
            break
    resid = np.abs(f + flow.bilinear(d, xx + f[..., 0], yy + f[..., 1])).max()
    return i0, i1, f, float(resid)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--peers", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--field", choices=["smooth", "bumps", "affine", "similarity"], default="smooth")
    ap.add_argument("--image", default=None)
    ap.add_argument("--repeats", type=int, default=7)
    a = ap.parse_args()
    sys.path.insert(0, os.path.abspath(a.peers))
    import cv2
    import numpy as np

    import common
    import flow

    i0, i1, gt, resid = make_pair(a.size, a.field, a.image)
    os.makedirs(a.out, exist_ok=True)
    cv2.imwrite(os.path.join(a.out, "first.png"), i0)
    cv2.imwrite(os.path.join(a.out, "last.png"), i1)
    gt.astype("<f4").tofile(os.path.join(a.out, "truth.f32"))
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    med, ts, f = common.timeit(lambda: dis.calc(i0, i1, None), a.repeats)
    print(json.dumps({
        "size": a.size,
        "field": a.field,
        "image": a.image or "astronaut",
        "truth_max_px": float(np.linalg.norm(gt, axis=2).max()),
        "truth_fixed_point_residual": resid,
        "epe_zero_flow": flow.epe(np.zeros_like(gt), gt),
        "dis_medium_epe": flow.epe(f, gt),
        "dis_medium_epe_interior": flow.epe(f, gt, 16),
        "dis_medium_median_ms": 1e3 * med,
        "dis_medium_min_ms": 1e3 * min(ts),
        "contention": common.contention(),
    }))


if __name__ == "__main__":
    main()
