"""Learning curves of the benchmark: success at several checkpoints of a run, its loss, and a verdict.

A method is *converged* when the success rates of its last two evaluated checkpoints lie inside each
other's 95 % interval and its training loss has flattened (the mean logged loss of the last fifth of the
run within FLAT of the fifth before); otherwise *still rising* (or *not flattened* when success has
settled but the loss still falls). docs/benchmark.md prints the verdicts; the figure draws them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .stats import rate

FLAT = 0.05  # relative fall of the mean loss between the last two fifths of a run that still counts as flat


def loss_flattened(log: Path) -> dict:
    from .plots import read_loss

    try:
        steps, loss = read_loss(log)
    except (ValueError, FileNotFoundError):
        return {"flattened": None, "why": f"no loss lines in {log.name}"}
    if len(loss) < 10:
        return {"flattened": None, "why": f"{len(loss)} logged losses: too few to judge"}
    k = len(loss) // 5
    before, last = float(np.mean(loss[-2 * k:-k])), float(np.mean(loss[-k:]))
    fall = (before - last) / before if before else 0.0
    return {"flattened": bool(fall < FLAT), "loss_before": before, "loss_last": last, "relative_fall": fall,
            "window_steps": [int(steps[-2 * k]), int(steps[-1])]}


def inside_each_other(a: dict, b: dict) -> bool:
    """Two rates ({rate, ci95}) each inside the other's 95 % interval: the curve's test of having settled."""
    return bool(a["ci95"][0] <= b["rate"] <= a["ci95"][1] and b["ci95"][0] <= a["rate"] <= b["ci95"][1])


def learning_curve(points: dict[int, list[dict]], log: Path) -> dict:
    """points: step -> that checkpoint's evaluation cells ({tool, setting, n, successes})."""
    curve = []
    for step in sorted(points):
        cells = points[step]
        curve.append({"step": step, **rate(sum(c["successes"] for c in cells), sum(c["n"] for c in cells))})
    loss = loss_flattened(log)
    out = {"points": curve, "loss": loss}
    if len(curve) < 2:
        out["verdict"] = "one checkpoint: no curve"
        return out
    a, b = curve[-2], curve[-1]
    inside = inside_each_other(a, b)
    out["last_two_inside"] = inside
    if not inside:
        out["verdict"] = "still rising" if b["rate"] > a["rate"] else "still changing (fell)"
    elif loss["flattened"] is False:
        out["verdict"] = "not converged (success settled, loss still falling)"
    elif loss["flattened"] is None:
        out["verdict"] = "success settled; loss not judged"
    else:
        out["verdict"] = "converged"
    return out


def curve_plot(methods: dict[str, dict], labels: dict[str, str], logs: dict[str, Path], out: Path,
               w: int = 1100, h: int = 380) -> Path:
    """Success against step (95 % intervals) for every method, beside their loss curves."""
    import cv2

    from .plots import FONT, LINE_COLOURS, loss_plot

    half = w * 6 // 11
    img = np.full((h, half, 3), 255, np.uint8)
    left, right, top, bottom = 50, 20, 30, 40
    xmax = max(p["step"] for m in methods.values() for p in m["curve"]["points"])
    ymax = max(0.2, min(1.0, max(p["ci95"][1] for m in methods.values() for p in m["curve"]["points"]) + 0.05))
    x_of = lambda s: int(left + (half - left - right) * s / xmax)  # noqa: E731
    y_of = lambda v: int(h - bottom - (h - top - bottom) * v / ymax)  # noqa: E731
    for frac in np.linspace(0, 1, 5):
        cv2.line(img, (left, y_of(ymax * frac)), (half - right, y_of(ymax * frac)), (230, 230, 230), 1)
        cv2.putText(img, f"{ymax * frac:.2f}", (5, y_of(ymax * frac) + 4), FONT, 0.4, (90, 90, 90), 1, cv2.LINE_AA)
        cv2.putText(img, f"{int(xmax * frac)}", (x_of(xmax * frac) - 12, h - bottom + 18), FONT, 0.4, (90, 90, 90), 1,
                    cv2.LINE_AA)
    cv2.putText(img, "training step", (half // 2 - 50, h - 6), FONT, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "unseen-tool success (first seed, 95 % CI)", (left, 20), FONT, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    for i, (name, m) in enumerate(methods.items()):
        c = LINE_COLOURS[i % len(LINE_COLOURS)]
        pts = [(x_of(p["step"]), y_of(p["rate"])) for p in m["curve"]["points"]]
        for p, (x, y) in zip(m["curve"]["points"], pts, strict=False):
            cv2.line(img, (x, y_of(p["ci95"][0])), (x, y_of(p["ci95"][1])), c, 1, cv2.LINE_AA)
            cv2.circle(img, (x, y), 3, c, -1, cv2.LINE_AA)
        cv2.polylines(img, [np.array(pts, np.int32).reshape(-1, 1, 2)], False, c, 2, cv2.LINE_AA)
        cv2.putText(img, f"{labels.get(name, name)}: {m['curve']['verdict']}", (left + 10, top + 20 + 18 * i), FONT, 0.42,
                    c, 1, cv2.LINE_AA)
    have = {n: f for n, f in logs.items() if f.exists()}
    loss_file = out.with_name(out.stem + "_loss.png")
    panels = [img]
    if have:
        try:
            colour = {n: LINE_COLOURS[i % len(LINE_COLOURS)] for i, n in enumerate(methods)}  # as the success panel's
            loss_plot(list(have.values()), [labels.get(n, n) for n in have], loss_file, w=w - half, h=h,
                      colours=[colour[n] for n in have])
            panels.append(cv2.imread(str(loss_file)))
        except ValueError:
            pass
        loss_file.unlink(missing_ok=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), np.hstack(panels))
    return out
