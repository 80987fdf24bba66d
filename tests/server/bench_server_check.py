#!/usr/bin/env python3
"""qdslam-bench-server end to end on a few frames: it must finish, write its JSON with every run's
figures, and sample the memory while the run goes on (a series whose frames rise to the run's
frame count, with a resident size, and its summary).

Usage: bench_server_check.py BENCH_SERVER DATASET WORK_DIR
"""
import json
import pathlib
import subprocess
import sys

FRAMES = 20


def fail(msg):
    print("bench_server_check: " + msg)
    sys.exit(1)


def main():
    bench, dataset, work = sys.argv[1], sys.argv[2], pathlib.Path(sys.argv[3])
    work.mkdir(parents=True, exist_ok=True)
    out = work / "bench_server.json"
    cmd = [bench, "--dataset", dataset, "--frames", str(FRAMES), "--repeat", "1", "--speed", "4", "--no-eval",
           "--json", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    print(r.stdout)
    print(r.stderr)
    if r.returncode != 0:
        fail("exit status %d" % r.returncode)
    if "frames preloaded" not in r.stderr:
        fail("the source line does not say the frames were preloaded")
    data = json.loads(out.read_text())
    run = data["runs"][0]
    if run["frames"] != FRAMES:
        fail("%s frames captured, not %d" % (run["frames"], FRAMES))
    series = run["memory_series"]
    if len(series) < 2:
        fail("the memory was sampled %d times" % len(series))
    if max(s["frames"] for s in series) != FRAMES:
        fail("the memory series never reached frame %d" % FRAMES)
    if any(b["t_s"] < a["t_s"] for a, b in zip(series, series[1:])):
        fail("the memory series is not in time order")
    if not all(s["rss_mb"] > 0 for s in series):
        fail("a memory sample has no resident size")
    if not all("dense_points" in s for s in series):
        fail("a memory sample lacks the dense cloud's points")
    for key in ("rss_at_last_frame_mb", "rss_growth_mb_per_1000_frames", "keyframe_growth_per_1000_frames",
                "dense_point_growth_per_1000_frames"):
        if key not in run["memory"]:
            fail("the memory summary lacks " + key)
    for key in ("final_cloud_after_last_frame_ms", "pairs", "background_s", "finish_steps_s", "cpu_share"):
        if key not in run:
            fail("the run lacks " + key)
    # The finish's steps follow one another between the last frame and the final cloud's
    # publication: each is there, none is negative, together they fit in that interval.
    steps = run["finish_steps_s"]
    for key in ("before", "pairs", "wait", "fusion", "cloud", "postprocess"):
        if key not in steps or steps[key] < 0:
            fail("finish_steps_s lacks %s or it is negative: %s" % (key, steps))
    if sum(steps.values()) > run["final_cloud_after_last_frame_ms"] / 1e3 + 0.005:
        fail("the finish's steps (%s) exceed the final cloud's delay (%s ms)"
             % (steps, run["final_cloud_after_last_frame_ms"]))
    if "RSS growth" not in r.stdout:
        fail("the table does not print the memory's growth")
    print("bench_server_check: ok")


if __name__ == "__main__":
    main()
