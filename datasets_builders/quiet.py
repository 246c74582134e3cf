"""Quiet defaults for FORGE's commands (forge-build-sim, forge-convert-real, forge-merge, forge-visualize,
forge-demo): progress bars and results, not the libraries' banners. `--verbose` on each command (or
`quiet(verbose=True)`) brings everything back.

What is silenced, and how:
  * SVT-AV1 (LeRobot's video encoder) prints a ~20-line banner per episode at its default level:
    `SVT_LOG=1` (errors only) unless the caller set SVT_LOG itself;
  * LeRobot warns with torchcodec's whole loading traceback (~110 lines) every time a dataset opens on a
    machine without FFmpeg's shared libraries: one line, once, saying how to get the faster decoder;
  * FFmpeg's (PyAV's) informational lines, e.g. "[mp4 @ 0x...] Starting second pass: moving the moov atom
    to the beginning of the file", which FFmpeg's mov muxer logs at INFO for every `movflags=faststart` file
    LeRobot writes (`concatenate_video_files`: each episode's video appended to the chunk's, so once per
    saved episode but the first). PyAV's log level is set to errors, and FFmpeg's own level to warnings:
    LeRobot's encoders call `av.logging.restore_default_callback()` after each video, which hands the
    logs back to FFmpeg's default callback, printing to stderr at FFmpeg's own level (INFO by default);
    at WARNING that callback drops the INFO lines and still prints FFmpeg's warnings and errors;
  * the datasets library's `Map:` bar of every saved episode: LeRobot's own `SuppressProgressBars`
    (`progress_bars_off()` below), used around each save by the builders.
"""

from __future__ import annotations

import contextlib
import logging
import os

_USER_SVT_LOG = os.environ.get("SVT_LOG")
os.environ.setdefault("SVT_LOG", "1")

TORCHCODEC_LINE = ("torchcodec cannot load (FFmpeg's shared libraries are missing): videos decode with pyav; "
                   "install FFmpeg 4-8 (apt-get install ffmpeg, conda install ffmpeg) for the 1.3-2x faster decoder")
_VERBOSE = False


class _TorchcodecOnce(logging.Filter):
    """Replaces LeRobot's torchcodec fallback warning (with its traceback) by TORCHCODEC_LINE, once per process."""

    said = False

    def filter(self, record: logging.LogRecord) -> bool:
        if _VERBOSE:
            return True
        msg = record.getMessage()
        if "torchcodec" not in msg or "pyav" not in msg:
            return True
        if _TorchcodecOnce.said:
            return False
        _TorchcodecOnce.said = True
        record.msg, record.args = TORCHCODEC_LINE, ()
        return True


_FILTER = _TorchcodecOnce()


def quiet(verbose: bool = False) -> None:
    """Set the process's log levels for a FORGE command; idempotent."""
    global _VERBOSE
    _VERBOSE = verbose
    if verbose:
        if _USER_SVT_LOG is None:
            os.environ["SVT_LOG"] = "3"  # SVT-AV1's default level: its banner and warnings
    elif _USER_SVT_LOG is None:
        os.environ["SVT_LOG"] = "1"
    try:
        import av.logging

        av.logging.set_level(av.logging.INFO if verbose else av.logging.ERROR)
        # what FFmpeg's default callback prints once LeRobot restored it (FFmpeg's default: INFO)
        av.logging.set_libav_level(av.logging.INFO if verbose else av.logging.WARNING)
    except ImportError:  # PyAV comes with LeRobot; without it there is no FFmpeg log to quiet
        pass
    logger = logging.getLogger("lerobot.utils.import_utils")
    if _FILTER not in logger.filters:
        logger.addFilter(_FILTER)


def progress_bars_off():
    """LeRobot's SuppressProgressBars (the datasets library's per-episode bars), or nothing when verbose."""
    if _VERBOSE:
        return contextlib.nullcontext()
    from lerobot.utils.utils import SuppressProgressBars

    return SuppressProgressBars()


quiet(False)  # importing a builder is enough for the quiet defaults; main() calls quiet(args.verbose)
