"""Write a video from a frame source, in one process or split over several (SPEC §12).

Software GL (llvmpipe), the Python drawing code and the x264 encoder each run mostly on one
core, so on a multi-core machine a video is rendered fastest as contiguous segments in separate
processes, each with its own GL context and encoder, joined afterwards without re-encoding
(ffmpeg's concat demuxer, ``-c copy``). Frames are never buffered whole in either mode.

A frame source is any picklable object with ``n_frames``, ``open()``, ``draw(i) -> (h, w, 3)
uint8`` and ``close()``; ``open`` must build every GL and MuJoCo resource, so that a source can
be sent to a worker before it is opened.
"""
from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import subprocess
import tempfile
from pathlib import Path
from typing import Protocol

import numpy as np

from testbed.core import TestbedError

MIN_SECONDS_PER_SEGMENT = 2.0  # shorter segments cost more in process start-up than they save


class FrameSource(Protocol):
    n_frames: int

    def open(self) -> None: ...

    def draw(self, i: int) -> np.ndarray: ...

    def close(self) -> None: ...


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def check_workers(workers: int | None) -> None:
    if workers is not None and workers < 1:
        raise TestbedError(f"render workers must be >= 1, got {workers}; leave it out to use all cores")


def segment_count(n_frames: int, fps: int, workers: int | None) -> int:
    """How many processes to render ``n_frames`` with: ``workers`` (default all cores), but no
    more than one per ``MIN_SECONDS_PER_SEGMENT`` of video."""
    check_workers(workers)
    wanted = available_cores() if workers is None else workers
    return max(1, min(wanted, int(n_frames // max(1, round(MIN_SECONDS_PER_SEGMENT * fps)))))


def segment_bounds(n_frames: int, segments: int) -> list[tuple[int, int]]:
    """Contiguous [start, stop) frame ranges covering 0..n_frames, sizes differing by <= 1."""
    edges = np.linspace(0, n_frames, segments + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


def open_writer(path: Path, fps: int):
    import imageio.v2 as imageio
    # x264 "ultrafast", one thread: the encoder otherwise competes with the software rasteriser
    # for the cores; the files stay small (these scenes are mostly flat colour).
    return imageio.get_writer(str(path), fps=fps, codec="libx264", quality=7, macro_block_size=16,
                              ffmpeg_log_level="error", ffmpeg_params=["-preset", "ultrafast", "-threads", "1"])


def write_video(source: FrameSource, out: Path, fps: int, *, workers: int | None = None,
                progress: bool = False) -> Path:
    """Render every frame of ``source`` to ``out`` (.mp4), on ``segment_count`` processes.
    ``out`` appears only when the whole video is written."""
    segments = segment_count(source.n_frames, fps, workers)
    bar = _bar(source.n_frames, "render", progress)
    try:
        with tempfile.TemporaryDirectory(dir=out.parent, prefix=".render-") as tmp:
            staged = Path(tmp) / "video.mp4"
            if segments == 1:
                _write_frames(source, 0, source.n_frames, staged, fps, bar.update if bar else None)
            else:
                parts = _render_segments(source, fps, segment_bounds(source.n_frames, segments), Path(tmp), bar)
                _concatenate(parts, staged)
            os.replace(staged, out)
    finally:
        if bar is not None:
            bar.close()
    return out


def _write_frames(source: FrameSource, start: int, stop: int, path: Path, fps: int, tick) -> None:
    source.open()
    writer = None
    try:
        writer = open_writer(path, fps)
        for i in range(start, stop):
            writer.append_data(source.draw(i))
            if tick is not None:
                tick(1)
    finally:
        if writer is not None:
            writer.close()
        source.close()


# --- several processes ------------------------------------------------------------------------
_frames_done = None  # a shared counter in each worker, set by _init_worker


def _init_worker(counter, gl_threads: int) -> None:
    global _frames_done
    _frames_done = counter
    # llvmpipe reads this when the GL context is made: one rasteriser thread per core we own
    os.environ["LP_NUM_THREADS"] = str(gl_threads)


def _count_frame(n: int) -> None:
    with _frames_done.get_lock():
        _frames_done.value += n


def _segment_job(source: FrameSource, start: int, stop: int, path: str, fps: int) -> str:
    _write_frames(source, start, stop, Path(path), fps, _count_frame)
    return path


def _render_segments(source: FrameSource, fps: int, bounds: list[tuple[int, int]], folder: Path, bar) -> list[Path]:
    ctx = mp.get_context("spawn")  # a fresh interpreter: no GL context or MuJoCo state inherited
    counter = ctx.Value("q", 0)
    gl_threads = max(1, available_cores() // len(bounds))
    paths = [folder / f"segment{k:03d}.mp4" for k in range(len(bounds))]
    with cf.ProcessPoolExecutor(len(bounds), mp_context=ctx, initializer=_init_worker,
                                initargs=(counter, gl_threads)) as pool:
        futures = [pool.submit(_segment_job, source, a, b, str(p), fps) for (a, b), p in zip(bounds, paths)]
        try:
            pending = set(futures)
            shown = 0
            while pending:
                done, pending = cf.wait(pending, timeout=0.25)
                for f in done:
                    f.result()  # a worker's exception ends the render here
                if bar is not None:
                    bar.update(counter.value - shown)
                    shown = counter.value
        except BaseException as exc:
            for f in futures:
                f.cancel()
            if isinstance(exc, cf.process.BrokenProcessPool):
                raise TestbedError(f"a render worker died ({exc}); rerun with --render-workers 1 to see why") from None
            raise
    return paths


def _concatenate(parts: list[Path], out: Path) -> None:
    """Join h264 segments with identical settings into one mp4 without re-encoding."""
    import imageio_ffmpeg
    listing = out.with_suffix(".txt")
    listing.write_text("".join(f"file '{p.resolve()}'\n" for p in parts))
    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-y", "-f", "concat", "-safe", "0",
           "-i", str(listing), "-c", "copy", "-movflags", "+faststart", str(out)]
    run = subprocess.run(cmd, capture_output=True, text=True)
    if run.returncode != 0:
        raise TestbedError(f"joining the video segments failed: {run.stderr.strip()[-500:]}")


def _bar(total: int, desc: str, enabled: bool):
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, desc=desc, unit="frame", leave=False)
