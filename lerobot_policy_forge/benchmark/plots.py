"""The benchmark's line charts, drawn with OpenCV (no plotting library among the dependencies): training
loss read from lerobot-train's own log lines; the colours and font every figure shares."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np

FONT = cv2.FONT_HERSHEY_SIMPLEX
LINE_COLOURS = [(200, 90, 30), (40, 120, 220), (60, 160, 60), (150, 60, 170), (30, 30, 30)]  # BGR


def read_loss(log: Path) -> tuple[np.ndarray, np.ndarray]:
    """(steps, losses) from a lerobot-train log (its `step:N ... loss:X` lines; a resumed run's too).

    LeRobot prints the step rounded above 1000 ("step:2K"), so steps are counted: one line every
    log_freq steps (from the config it logs), from 0, or for a resumed attempt (a `$ ... --resume=true`
    line, as forge-benchmark writes before each attempt) from the last checkpoint before it; lines a
    resumed run redoes replace the killed attempt's."""
    text = Path(log).read_text(errors="replace")
    freq = re.search(r"'log_freq': (\d+)", text) or re.search(r"--log_freq=(\d+)", text)
    pairs: dict[int, float] = {}
    step, last_checkpoint = 0, 0
    for line in text.splitlines():
        if line.startswith("$ "):
            step = last_checkpoint if "--resume=true" in line else 0
        m = re.search(r"Checkpoint policy after step (\d+)", line)
        if m:
            last_checkpoint = int(m.group(1))
        m = re.search(r"step:(\d+(?:\.\d+)?)([KM]?) .*?loss:([0-9.eE+-]+)", line)
        if m:
            if freq:
                step += int(freq.group(1))
            else:  # no config in the log: LeRobot's (rounded) step
                step = int(float(m.group(1)) * {"": 1, "K": 1e3, "M": 1e6}[m.group(2)])
            pairs[step] = float(m.group(3))
    if not pairs:
        raise ValueError(f"{log} has no 'step:N ... loss:X' lines: pass a lerobot-train log")
    steps = np.array(sorted(pairs))
    return steps, np.array([pairs[s] for s in steps])


def loss_plot(logs: list[Path], labels: list[str], out: Path, w: int = 720, h: int = 360,
              colours: list[tuple] | None = None) -> Path:
    curves = [read_loss(p) for p in logs]
    img = np.full((h, w, 3), 255, np.uint8)
    left, right, top, bottom = 60, 20, 30, 40
    xmax = max(c[0].max() for c in curves)
    ymax = max(c[1].max() for c in curves) * 1.05
    x_of = lambda s: int(left + (w - left - right) * s / xmax)  # noqa: E731
    y_of = lambda v: int(h - bottom - (h - top - bottom) * v / ymax)  # noqa: E731
    for frac in np.linspace(0, 1, 5):
        v = ymax * frac
        cv2.line(img, (left, y_of(v)), (w - right, y_of(v)), (230, 230, 230), 1)
        cv2.putText(img, f"{v:.2f}", (5, y_of(v) + 4), FONT, 0.4, (90, 90, 90), 1, cv2.LINE_AA)
        s = xmax * frac
        cv2.putText(img, f"{int(s)}", (x_of(s) - 12, h - bottom + 18), FONT, 0.4, (90, 90, 90), 1, cv2.LINE_AA)
    cv2.putText(img, "training step", (w // 2 - 50, h - 6), FONT, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "flow-matching loss (lerobot-train log)", (left, 20), FONT, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    for i, ((steps, loss), label) in enumerate(zip(curves, labels, strict=True)):
        c = colours[i] if colours else LINE_COLOURS[i % len(LINE_COLOURS)]  # a caller's: its own panel's
        pts = np.stack([[x_of(s) for s in steps], [y_of(v) for v in loss]], axis=1).astype(np.int32)
        cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, c, 2, cv2.LINE_AA)
        cv2.putText(img, label, (w - right - 260, top + 20 + 18 * i), FONT, 0.45, c, 1, cv2.LINE_AA)
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), img)
    return out
