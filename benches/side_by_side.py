#!/usr/bin/env python3
"""Our criterion benches beside the peer scripts of ../shared/peers, in one sitting.

usage: python3 benches/side_by_side.py --peers DIR [--jobs poisson,labelling,flow,dissolve,reinhard,pnp]
                                       [--measurement-time S] [--out FILE.md] [--log docs/performance.md]

DIR is a writable copy of ../shared/peers with its virtualenv installed (see its README):
    work=$(mktemp -d) && cp -r ../shared/peers "$work" && cd "$work/peers"
    python3 -m venv .venv && .venv/bin/pip install -r requirements.txt

For each job the peer script runs first, then the matching criterion benchmark, back to back, so
both see the same machine. Each line of the table gives the two medians and the ratio
peer / ours (> 1: ours is faster). The jobs are close, not identical: the "what" column says
what each side does. Run it on a quiet machine; the peer scripts record the other load they saw
(`other_procs_cores_avg`), shown in the last column.

--log FILE inserts the table into the performance log as a new dated section, newest first
(before the log's first "## " heading), with the sitting's UTC times, the machine (cores,
memory) and its load average before and after: the log's side-by-side figures are written by
this script, not by hand.
"""
import argparse
import datetime
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# job: (peer argv, [(peer method, peer size filter, peer field, peer scale to seconds,
#        our bench, our criterion id, what)])
JOBS = {
    "poisson": (
        ["poisson.py", "1024", "--only", "cv2", "--repeats", "7"],
        [("cv2.seamlessClone NORMAL_CLONE", {"size": 1024}, "median_s", 1.0,
          "poisson", "poisson/conceal/1024",
          "Poisson seam concealment of a 1024² texture (ours: after factorisation)")],
    ),
    "labelling": (
        ["labelling.py", "20000", "100000", "--labels", "4,8", "--repeats", "5", "--no-save"],
        [("gco GCO expansion (int x1000)", {"size": 20000, "labels": 4}, "median_s", 1.0,
          "labelling", "alpha_expansion/mrf_T20000_L4", "alpha-expansion, 20k nodes, 4 labels"),
         ("gco GCO expansion (int x1000)", {"size": 100000, "labels": 8}, "median_s", 1.0,
          "labelling", "alpha_expansion/mrf_T100000_L8", "alpha-expansion, 100k nodes, 8 labels")],
    ),
    "flow": (
        ["flow.py", "1024", "--repeats", "7"],
        [("cv2 DIS PRESET_MEDIUM", {"size": 1024}, "median_s", 1.0,
          "faceblend", "faceblend_registration/1024",
          "dense registration of a 1024² pair (ours: eq. 21 control mesh)")],
    ),
    "dissolve": (
        ["dissolve.py", "1024", "--repeats", "7"],
        [("numpy/scipy dissolve 60 frames float32", {"size": 1024}, "per_frame_ms", 1e-3,
          "faceblend", "faceblend_warp_dissolve_frame/dissolve_only/1024",
          "one anisotropic dissolve frame, 1024²"),
         ("numpy/scipy dissolve 60 frames float32", {"size": 1024}, "per_frame_ms", 1e-3,
          "faceblend", "faceblend_warp_dissolve_frame/mid_window/1024",
          "one frame, 1024² (ours: warp + dissolve; peer: dissolve only)")],
    ),
    "reinhard": (
        ["reinhard.py", "1024", "--repeats", "7"],
        [("cv2 Lab (cvtColor float32) + numpy stats", {"size": 1024}, "median_s", 1.0,
          "poisson", "colour/estimate/1024",
          "Reinhard statistics (ours: estimate over 4 cameras' shared texels)")],
    ),
    "pnp": (
        ["pnp.py", "500", "--repeats", "201"],
        [("cv2 solvePnP ITERATIVE (no guess)", {"size": 500}, "median_s", 1.0,
          "facetrack", "facetrack/fiducial_fit_8_points_24_starts/1280x720",
          "pose from points (ours: 8 fiducials, 24 starts, with jaw; peer: 500 points)")],
    ),
}


def run_peer(peers, argv):
    py = os.path.join(peers, ".venv", "bin", "python")
    out = subprocess.run([py] + argv, cwd=peers, capture_output=True, text=True, check=True)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
    return json.loads(lines[-1])


def run_ours(bench, ident, mtime):
    cmd = ["cargo", "bench", "-p", "benches", "--bench", bench, "--", "--exact", ident,
           "--warm-up-time", "2", "--measurement-time", str(mtime)]
    subprocess.run(cmd, cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
    group, _, rest = ident.rpartition("/")
    # criterion writes a group "a/b" under the folder "a_b".
    path = os.path.join(target, "criterion", group.replace("/", "_"), rest, "new", "estimates.json")
    if not os.path.exists(path):
        path = os.path.join(target, "criterion", *ident.split("/"), "new", "estimates.json")
    with open(path) as f:
        return json.load(f)["median"]["point_estimate"] * 1e-9


def pick(doc, method, filt):
    for r in doc["results"]:
        if r.get("method") == method and all(r.get(k) == v for k, v in filt.items()):
            return r
    raise KeyError(f"{method} {filt} not in the peer's output")


def fmt(s):
    return f"{s * 1e3:.2f} ms" if s < 1 else f"{s:.2f} s"


def machine():
    """Cores and memory of this machine, as the log's sections state them."""
    cores = os.cpu_count()
    mem = ""
    try:
        with open("/proc/meminfo") as f:
            kb = int(f.readline().split()[1])
        mem = f", {kb / 2**20:.0f} GiB"
    except (OSError, ValueError, IndexError):
        pass
    return f"{cores} cores{mem}"


def load():
    """The 1-, 5- and 15-minute load averages."""
    return "/".join(f"{x:.2f}" for x in os.getloadavg())


def log_section(path, jobs, started, load_before, table):
    """Inserts a dated section holding `table` before the first "## " heading of `path`."""
    ended = datetime.datetime.now(datetime.timezone.utc)
    head = (f"## {started:%Y-%m-%d}: side by side with the peers ({jobs})\n\n"
            f"Written by `python3 benches/side_by_side.py --jobs {jobs}` on {machine()}, "
            f"{started:%H:%M}–{ended:%H:%M} UTC; load average (1/5/15 min) {load_before} before, "
            f"{load()} after. Ratio = peer / ours (above 1: ours is faster).\n\n")
    with open(path) as f:
        text = f.read()
    at = text.find("\n## ")
    at = len(text) if at < 0 else at + 1
    new = text[:at] + head + table + "\n\n" + text[at:]
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write(new)
    os.replace(tmp, path)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--peers", required=True)
    ap.add_argument("--jobs", default=",".join(JOBS))
    ap.add_argument("--measurement-time", type=float, default=8.0)
    ap.add_argument("--out")
    ap.add_argument("--log", help="the performance log to add a dated section to")
    a = ap.parse_args()
    started = datetime.datetime.now(datetime.timezone.utc)
    load_before = load()
    rows = ["| what | peer | peer median | ours | our median | peer / ours | other load (cores) |",
            "|---|---|---|---|---|---|---|"]
    for job in a.jobs.split(","):
        argv, pairs = JOBS[job]
        doc = run_peer(a.peers, argv)
        other = doc.get("contention", {}).get("other_procs_cores_avg")
        for method, filt, field, scale, bench, ident, what in pairs:
            peer_s = pick(doc, method, filt)[field] * scale
            ours_s = run_ours(bench, ident, a.measurement_time)
            rows.append(f"| {what} | {method} | {fmt(peer_s)} | `{ident}` | {fmt(ours_s)} | "
                        f"{peer_s / ours_s:.2f} | {other} |")
            print(rows[-1], flush=True)
    table = "\n".join(rows)
    print(table)
    if a.out:
        with open(a.out, "w") as f:
            f.write(table + "\n")
    if a.log:
        log_section(a.log, a.jobs, started, load_before, table)


if __name__ == "__main__":
    sys.exit(main())
