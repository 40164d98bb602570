"""The simulated Companion, measured with the real client.

What is measured (the simulator runs in its own process, ``gazecorr sim-device``, so its
CPU time is its own; the client runs here):

- latency: seconds from ``Device(address, port)`` to the first gaze datum, and (with a new
  ``Device``) to the first matched scene frame + gaze; median and worst of ``--repeats``;
- sustained delivery over ``--seconds``: gaze samples/s and world frames/s that the client
  library (``pupil_labs.realtime_api.streaming``) hands over, each as a ratio to the nominal
  rate (200 Hz, 30 fps) the simulator was asked for in the same run;
- the simulator's CPU share (process CPU seconds per wall second; 1.0 = one core) while
  it streams, and the client's, read from ``/proc``.

Run: ``python benchmarks/bench_companion.py [--seconds 5] [--repeats 5] [--transport rtspt]
[--json OUT]``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int | str = "self") -> float:
    """utime + stime of a process (all its threads), seconds."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def start_sim(transport: str) -> tuple[subprocess.Popen, str, int]:
    proc = subprocess.Popen([sys.executable, "-m", "pupil_gazecorr", "sim-device", "--transport",
                             transport], stdout=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    line = proc.stdout.readline()
    m = re.search(r"at (\S+) (\d+)", line)
    if not m:
        proc.kill()
        raise RuntimeError(f"sim-device did not start: {line!r}")
    return proc, m.group(1), int(m.group(2))


def latencies(address: str, port: int, repeats: int) -> dict:
    from pupil_labs.realtime_api.simple import Device

    # connect → first datum, a fresh Device each time, for each way of receiving
    receivers = {"gaze": lambda d: d.receive_gaze_datum(timeout_seconds=5),
                 "matched": lambda d: d.receive_matched_scene_video_frame_and_gaze(timeout_seconds=5)}
    times: dict[str, list[float]] = {k: [] for k in receivers}
    for _ in range(repeats):
        for kind, receive in receivers.items():
            t0 = time.perf_counter()
            d = Device(address, port)
            try:
                if receive(d) is not None:
                    times[kind].append(time.perf_counter() - t0)
            finally:
                d.close()

    def summary(v: list[float]) -> dict:
        return {"median_s": statistics.median(v) if v else None, "max_s": max(v) if v else None,
                "n": len(v), "of": repeats}

    return {"first_gaze": summary(times["gaze"]), "first_matched_frame": summary(times["matched"])}


async def _count(url_gaze: str, url_world: str, seconds: float) -> tuple[int, int, float]:
    from pupil_labs.realtime_api.streaming import RTSPGazeStreamer, RTSPVideoFrameStreamer

    counts = {"gaze": 0, "world": 0}
    started = asyncio.Event()
    t_start = [0.0]

    async def gaze() -> None:
        async with RTSPGazeStreamer(url_gaze) as s:
            async for _ in s.receive():
                if not started.is_set():
                    started.set()
                    t_start[0] = time.perf_counter()
                counts["gaze"] += 1

    async def world() -> None:
        async with RTSPVideoFrameStreamer(url_world) as s:
            async for frame in s.receive():
                frame.bgr_buffer()  # what the simple client does with every frame
                if started.is_set():
                    counts["world"] += 1

    tasks = [asyncio.create_task(gaze()), asyncio.create_task(world())]
    await asyncio.wait_for(started.wait(), 10)
    await asyncio.sleep(1.0)  # let the world stream start too, then count afresh
    counts["gaze"] = counts["world"] = 0
    t_start[0] = time.perf_counter()
    await asyncio.sleep(seconds)
    elapsed = time.perf_counter() - t_start[0]
    n_gaze, n_world = counts["gaze"], counts["world"]
    for t in tasks:
        t.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    return n_gaze, n_world, elapsed


def sustained(proc: subprocess.Popen, address: str, port: int, seconds: float) -> dict:
    from pupil_labs.realtime_api.simple import Device

    d = Device(address, port)
    try:
        url_gaze, url_world = d.gaze_sensor().url, d.world_sensor().url
    finally:
        d.close()
    sim0, me0, w0 = cpu_seconds(proc.pid), cpu_seconds(), time.perf_counter()
    n_gaze, n_world, elapsed = asyncio.run(_count(url_gaze, url_world, seconds))
    wall = time.perf_counter() - w0
    sim_cpu, me_cpu = cpu_seconds(proc.pid) - sim0, cpu_seconds() - me0
    return {"seconds": round(elapsed, 3), "gaze_per_s": n_gaze / elapsed,
            "frames_per_s": n_world / elapsed, "gaze_ratio_to_nominal": n_gaze / elapsed / 200.0,
            "frames_ratio_to_nominal": n_world / elapsed / 30.0,
            "simulator_cpu_share": sim_cpu / wall, "client_cpu_share": me_cpu / wall,
            "cores": os.cpu_count(), "load_avg_1min": os.getloadavg()[0]}


def main(argv: list[str] | None = None) -> int:
    import logging

    logging.getLogger("aiortsp.rtsp.reader").addFilter(lambda r: r.levelno >= logging.CRITICAL)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--transport", choices=("rtspt", "rtsp"), default="rtspt")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    proc, address, port = start_sim(args.transport)
    try:
        result = {"transport": args.transport, "data": "simulated device on loopback",
                  **latencies(address, port, args.repeats),
                  "sustained": sustained(proc, address, port, args.seconds)}
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(10)
    print(json.dumps(result, indent=2))
    if args.json:
        from pupil_gazecorr.core.atomic import atomic_write_json

        atomic_write_json(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
