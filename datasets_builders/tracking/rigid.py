"""`--tracker local` (the default): every tool keypoint carried by the moving grid points around it,
offline (`LocalRigidTracker.track`) and one frame at a time (`OnlineLocal`)."""

from __future__ import annotations

import cv2
import numpy as np

from .base import TARGET, TOOL_GROUP
from .lk import lk_forward_backward, track_offline
from .target import TargetMatcher


class LocalRigidTracker:
    """`--tracker local`: every tool keypoint carried by the moving points around it, never tracked itself.

    A grid of points (every `step_frac` of the image side) within `radius_frac` of the 6 tool-group
    keypoints is tracked frame to frame with a small LK window (9 px at 128 px) and the forward-backward
    check. Each keypoint is then moved from its first-frame position by a similarity motion (LMedS) fitted
    since frame 0 to its `k` nearest surviving grid points among those that moved (at least `moving_frac`
    of the largest motion around it, and >= 1 px at 128 px): the camera is static, so what stays put near a
    tool keypoint is background. Points inside the tool mask count as nearer (`mask_weight`), so a good
    mask helps, but a bad one (a white gripper over a white table, GrabCut's mask taking the table) does
    not drag the keypoints onto the background as it drags LK's rigid motion. This removes LK's two
    failures on recordings unlike ToolHit's (benchmarks/tracking_offscene.py, docs/real_data.md): the
    hitting point lies on the tool's edge by construction, where LK's window sees mostly background and,
    along a straight edge, cannot tell the motion; and a small tool at 128 px drowns in a 15-px window.
    Two more checks keep it on the tool when frame-to-frame tracking loses it. `reacquire`: a lost grid
    point that carried a keypoint is looked for again, near where the keypoint's motion puts it, from the
    frame it was last seen in (a tool back from a short occlusion or from past the image's edge); a
    keypoint whose carriers are all lost is lost (not visible), not sent back to its frame-0 place by the
    background there. `redetect`: when fewer than half of the tool's frame-0 corners (anchors) are found
    where the fit puts them, the frame-0 template of the tool (turned by up to 20 degrees, scaled 0.85-1.2)
    is searched over the whole frame, and the tool's grid points move there if markedly more anchors
    confirm that place (LK from frame 0, checked back) than the current one (a tool that came back far
    from where it left, or points that slid off the tool onto the background along its silhouette).
    The first settings were chosen on robosuite recordings and ToolHit renders, the re-detection's on
    five recording sets (seeds 0, 100, 200 and two unseeded); reported on another (seed 300), recorded
    after every setting was fixed (docs/real_data.md).
    The target: `TargetMatcher`, as `LKTracker`."""

    def __init__(self, radius_frac: float = 0.24, step_frac: float = 3 / 128, k: int = 30, window_frac: float = 0.07,
                 fb_px: float = 1.3, moving_frac: float = 0.5, mask_weight: float = 2.0, model: str = "similarity",
                 reacquire: bool = True, reacquire_px: float = 32.0, reacquire_min: int = 6, reacquire_tol_px: float = 1.5,
                 redetect: bool = True, anchors: int = 64, verify_px: float = 3.0, redetect_score: float = 0.5,
                 redetect_angles: tuple = (-20, -10, 0, 10, 20), redetect_scales: tuple = (0.85, 1.0, 1.2)):
        self.radius_frac, self.step_frac, self.k, self.window_frac = radius_frac, step_frac, k, window_frac
        self.fb_px, self.moving_frac, self.mask_weight, self.model = fb_px, moving_frac, mask_weight, model
        self.reacquire, self.reacquire_px = reacquire, reacquire_px
        self.reacquire_min, self.reacquire_tol_px = reacquire_min, reacquire_tol_px
        self.redetect, self.anchors, self.verify_px, self.redetect_score = redetect, anchors, verify_px, redetect_score
        self.redetect_angles, self.redetect_scales = redetect_angles, redetect_scales

    def online(self, frame0: np.ndarray, points: np.ndarray, tool_mask: np.ndarray,
               target_image: np.ndarray | None = None) -> OnlineLocal:
        return OnlineLocal(self, frame0, points, tool_mask, target_image)

    def track(self, frames: np.ndarray, points: np.ndarray, tool_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return track_offline(self, frames, points, tool_mask)



REF_FRAMES_BYTES = 64 << 20  # OnlineLocal's frames kept for re-acquisition: ~4,000 at 128 px, ~200 at 640 x 480


class OnlineLocal:
    """LocalRigidTracker one frame at a time (as OnlineLK for LKTracker)."""

    def __init__(self, tracker: LocalRigidTracker, frame0: np.ndarray, points: np.ndarray, tool_mask: np.ndarray,
                 target_image: np.ndarray | None = None):
        self.tr = tr = tracker
        self.gray = cv2.cvtColor(np.ascontiguousarray(frame0), cv2.COLOR_RGB2GRAY)
        self.h, self.w = h, w = self.gray.shape
        size = min(h, w)
        win = int(np.clip(round(tr.window_frac * size) // 2 * 2 + 1, 7, 31))
        self.lk = {"winSize": (win, win), "maxLevel": 3, "criteria": (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)}
        self.fb_max, self.px = tr.fb_px * size / 128, size / 128  # thresholds in pixels of a 128-px image
        step = max(1, round(tr.step_frac * size))
        ys, xs = np.mgrid[step // 2 : h : step, step // 2 : w : step]
        grid = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float32)  # OpenCV pixel coordinates
        self.idx = np.array(TOOL_GROUP)
        self.points = np.asarray(points, np.float32).copy()
        self.p0 = self.points[self.idx] - 0.5
        near = np.linalg.norm(grid[:, None] - self.p0[None], axis=-1) <= tr.radius_frac * size
        self.s0, self.near = grid[near.any(axis=1)], near[near.any(axis=1)]
        in_mask = np.asarray(tool_mask, bool)[self.s0[:, 1].astype(int), self.s0[:, 0].astype(int)]
        self.weight = np.where(in_mask, tr.mask_weight, 1.0)
        self.cur, self.alive = self.s0.copy(), np.ones(len(self.s0), bool)
        self.last = self.p0.copy()
        # re-acquisition: each grid point's last sighting (position, frame), the frames still referenced,
        # each keypoint's last fitted motion since frame 0 and the keypoint each grid point belongs to
        self.t, self.frames = 0, {0: self.gray}
        self.ref_pos, self.ref_t = self.s0.copy(), np.zeros(len(self.s0), int)
        self.motion = np.tile(np.eye(2, 3, dtype=np.float64), (len(self.p0), 1, 1))
        self.owner = np.argmin(np.linalg.norm(self.s0[:, None] - self.p0[None], axis=-1), axis=1)
        self.carrier = np.zeros(len(self.s0), bool)  # grid points that have moved a keypoint (on the tool)
        self.in_mask = in_mask
        # re-detection: corners of the tool in frame 0 (appearance anchors) and the template around them
        self.gray0 = self.gray
        region = (np.asarray(tool_mask, bool) & (np.linalg.norm(
            np.stack(np.mgrid[0:h, 0:w][::-1], -1)[:, :, None] - self.p0[None, None], axis=-1).min(-1) <= tr.radius_frac * size))
        corners = cv2.goodFeaturesToTrack(self.gray0, tr.anchors, 0.05, max(2.0, 2 * self.px), mask=region.astype(np.uint8) * 255) \
            if tr.redetect and region.any() else None
        self.anc = np.zeros((0, 2), np.float32) if corners is None else corners.reshape(-1, 2).astype(np.float32)
        self.anc_owner = np.argmin(np.linalg.norm(self.anc[:, None] - self.p0[None], axis=-1), axis=1) if len(self.anc) else np.zeros(0, int)
        self._keep_anchors(np.ones(len(self.anc), bool))
        self.target = TargetMatcher(self.gray if target_image is None else target_image, points[TARGET], size)
        self.visible = self._inside(self.points).astype(np.float32)  # frame 0: the annotation itself

    def _inside(self, p: np.ndarray) -> np.ndarray:
        return (p[:, 0] >= 0) & (p[:, 0] < self.w) & (p[:, 1] >= 0) & (p[:, 1] < self.h)

    def step(self, frame: np.ndarray, gray: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The next frame (H, W, 3) uint8 -> keypoints (7, 2) pixels and visible (7,) in {0, 1}."""
        tr, lk = self.tr, self.lk
        b = gray if gray is not None else cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2GRAY)
        a = np.nonzero(self.alive)[0]
        if len(a):
            before = self.cur[a].copy()
            self.cur[a], self.alive[a] = lk_forward_backward(self.gray, b, self.cur[a], self.fb_max, lk)
            lost = a[~self.alive[a]]
            if len(lost):  # last seen in the previous frame, there
                self.ref_pos[lost], self.ref_t[lost] = before[~self.alive[a]], self.t
                if self.carrier[lost].any():  # only tool points are looked for again
                    self.frames[self.t] = self.gray
                    self._bound_frames()
        seen = self._fit()
        if len(self.anc) >= tr.reacquire_min and self._redetect(b):  # (anchors can only be dropped)
            seen = self._fit()
        if tr.reacquire and not self.alive[self.carrier].all():
            self._reacquire(b, seen)
        pts, vis = self.points.copy(), self.visible.copy()
        pts[self.idx] = self.last + 0.5
        vis[self.idx] = self._inside(pts[self.idx]) & seen
        pts[TARGET], vis[TARGET] = self.target(b, self.points[TARGET])
        self.points, self.visible, self.gray = pts.astype(np.float32), vis.astype(np.float32), b
        self.t += 1
        return self.points.copy(), self.visible.copy()

    def _fit(self) -> np.ndarray:
        """Each tool keypoint moved by the grid points around it that moved -> seen (6,) bool"""
        tr = self.tr
        moved = self.cur - self.s0
        seen = np.zeros(len(self.p0), bool)
        for i, p in enumerate(self.p0):
            nb = np.nonzero(self.alive & self.near[:, i])[0]
            if len(nb) < 3:
                continue  # lost: stays where it was, not visible
            mag = np.linalg.norm(moved[nb], axis=1)
            moving = nb[mag >= max(self.px, tr.moving_frac * mag.max())]
            if len(moving) >= 3:
                self.carrier[moving] = True
            elif tr.reacquire and self.carrier[self.near[:, i]].any() and not (self.alive & self.carrier)[nb].any():
                continue  # every point that carried it is lost (the tool left the image): lost, not back at frame 0
            cand = moving if len(moving) >= 3 else nb
            chosen = cand[np.argsort(np.linalg.norm(self.s0[cand] - p, axis=1) / self.weight[cand])[: tr.k]]
            m = None
            if tr.model == "similarity" and len(chosen) >= 4:
                m, _ = cv2.estimateAffinePartial2D(self.s0[chosen], self.cur[chosen], method=cv2.LMEDS)
            if m is None:
                m = np.hstack([np.eye(2), np.median(moved[chosen], axis=0)[:, None]])
            self.last[i], self.motion[i] = p @ m[:, :2].T + m[:, 2], m
            seen[i] = True
        return seen

    def _from_frame0(self, b: np.ndarray, src: np.ndarray, guess: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """LK from frame 0's points src (N, 2) into b, started at guess (N, 2), checked back to frame 0 ->
        (found (N, 2), ok (N,): both passes found it, the way back (started at src) within the FB threshold,
        and it stayed within `verify_px` of the guess)"""
        if not len(src):
            return np.zeros((0, 2), np.float32), np.zeros(0, bool)
        # one pyramid level: the guess is a few pixels off at most, and coarse levels would match the whole
        # scene (its background is not frame 0's any more) and pull the points away from it
        p1, ok = lk_forward_backward(self.gray0, b, src, self.fb_max, {**self.lk, "maxLevel": 1}, guess)
        return p1, ok & (np.linalg.norm(p1 - guess, axis=1) <= self.tr.verify_px * self.px)

    def _keep_anchors(self, keep: np.ndarray) -> None:
        """keeps the anchors `keep` (bool) and cuts the template around them from frame 0"""
        self.anc, self.anc_owner = self.anc[keep], self.anc_owner[keep]
        self.templates = []  # (template, the frame-0 -> template motion): the tool turned and scaled in the image
        if len(self.anc) >= self.tr.reacquire_min:
            # searched at <= 128 px on the short side: 15 templates over a 640-px frame would cost ~10x more
            self.search_f = f = min(1.0, 128 / min(self.h, self.w))
            g0 = self.gray0 if f == 1 else cv2.resize(self.gray0, None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
            anc = (self.anc + 0.5) * f - 0.5
            pad = 4
            lo, hi = anc.min(0) - pad, anc.max(0) + pad
            centre, half = (lo + hi) / 2, (hi - lo) / 2
            for angle in self.tr.redetect_angles:
                for scale in self.tr.redetect_scales:
                    m = cv2.getRotationMatrix2D((float(centre[0]), float(centre[1])), angle, scale)
                    hw = np.ceil(half * scale).astype(int)
                    m[:, 2] += hw - centre  # the template's top-left corner at (0, 0)
                    t = cv2.warpAffine(g0, m, (int(2 * hw[0] + 1), int(2 * hw[1] + 1)), flags=cv2.INTER_LINEAR,
                                       borderMode=cv2.BORDER_REPLICATE)
                    if t.shape[0] < g0.shape[0] and t.shape[1] < g0.shape[1]:
                        self.templates.append((t, m))

    def _redetect(self, b: np.ndarray) -> bool:
        """Finds the tool again where frame-to-frame tracking has lost it or slid off it (onto the background
        along its silhouette, which the forward-backward check cannot see): the frame-0 template of the tool
        is matched over the whole frame, and the tool's frame-0 corners (anchors) are looked for there and
        where the current fit puts them, each with LK from frame 0 and checked back. When markedly more
        anchors confirm the template's place (at least `reacquire_min`, twice the current fit's, one
        similarity motion by RANSAC) and it is not the current one, the tool's grid points are moved there
        (where LK from frame 0 confirms them; the carriers it does not confirm are dropped if they contradict
        the new place) -> True. Whenever the
        current fit is confirmed as well, nothing changes: a tool that has turned in depth since frame 0
        confirms neither, and frame-to-frame tracking goes on."""
        tr, px = self.tr, self.px
        m = self.motion[self.anc_owner]
        cur = np.einsum("nij,nj->ni", m[:, :, :2], self.anc) + m[:, :, 2]
        away = np.nonzero(np.linalg.norm(cur - self.anc, axis=1) > 2 * tr.verify_px * px)[0]
        if len(away):
            # its keypoint has moved away from where it was in frame 0: an anchor still found there is
            # background (a mask that took some of the table), dropped, or the template would find the tool home
            still = np.zeros(len(self.anc), bool)
            still[away] = self._from_frame0(b, self.anc[away], self.anc[away])[1]
            if still.any():
                self._keep_anchors(~still)
                if len(self.anc) < tr.reacquire_min:
                    return False
                cur = cur[~still]
        ok_cur = self._from_frame0(b, self.anc, cur)[1]
        n_cur = int(ok_cur.sum())
        if n_cur >= len(self.anc) // 2:
            return False  # the current fit holds: no search
        if not self.templates:
            return False
        f = self.search_f
        bs = b if f == 1 else cv2.resize(b, None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
        best = max(((cv2.minMaxLoc(cv2.matchTemplate(bs, t, cv2.TM_CCOEFF_NORMED))[1:4:2], m) for t, m in self.templates),
                   key=lambda x: x[0][0])
        (score, loc), m = best
        if score < tr.redetect_score:
            return False
        anc = (self.anc + 0.5) * f - 0.5
        guess = ((anc @ m[:, :2].T + m[:, 2] + np.array(loc, np.float32) + 0.5) / f - 0.5).astype(np.float32)
        found, ok = self._from_frame0(b, self.anc, guess)
        if ok.sum() < tr.reacquire_min:
            return False
        M, inl = cv2.estimateAffinePartial2D(self.anc[ok], found[ok], method=cv2.RANSAC,  # noqa: N806 (the affine matrix, as OpenCV names it)
                                             ransacReprojThreshold=tr.reacquire_tol_px * px)
        if M is None:
            return False
        # evidence: only the anchors that the two places put apart tell them apart
        apart = np.linalg.norm(self.anc @ M[:, :2].T + M[:, 2] - cur, axis=1) > tr.verify_px * px
        n_new = int((apart[ok] & (inl.ravel() == 1)).sum())
        if n_new < max(tr.reacquire_min, 2 * int((ok_cur & apart).sum()) + 1):
            return False
        cand = np.nonzero(self.carrier | self.in_mask)[0]
        g, okg = self._from_frame0(b, self.s0[cand], self.s0[cand] @ M[:, :2].T + M[:, 2])
        if okg.sum() < tr.reacquire_min:
            return False
        # the carriers that contradict the new place are dropped; those that agree with it stay (a tool turned
        # in depth since frame 0 confirms few of them from frame 0, but they still carry it frame to frame)
        off = np.linalg.norm(self.cur[cand] - (self.s0[cand] @ M[:, :2].T + M[:, 2]), axis=1) > 2 * tr.verify_px * px
        drop = cand[~okg & self.carrier[cand] & (off | ~self.alive[cand])]
        self.cur[cand[okg]], self.alive[cand[okg]], self.carrier[cand[okg]] = g[okg], True, True
        self.alive[drop], self.carrier[drop] = False, False
        self.motion[:] = M
        return True

    def _bound_frames(self) -> None:
        """Keeps the frames that lost points were last seen in within `REF_FRAMES_BYTES` (a long episode at
        640 px would otherwise keep hundreds): the points last seen in the oldest ones are not looked for
        again (the re-detection can still bring them back)."""
        while len(self.frames) > 2 and sum(g.nbytes for g in self.frames.values()) > REF_FRAMES_BYTES:
            oldest = min(t for t in self.frames if t != 0)
            self.carrier[~self.alive & (self.ref_t == oldest)] = False
            del self.frames[oldest]

    def _reacquire(self, b: np.ndarray, seen: np.ndarray) -> None:
        """Brings lost tool points back when the tool shows again (it left the image, was occluded, LK lost
        it), for the next frames' fits: a lost grid point that has carried a keypoint (it moved with the
        tool) is looked for with LK from the frame it was last seen in, starting where its keypoint's motion
        since frame 0 puts it now (the last one fitted, for a keypoint with no support left), and checked
        back (forward-backward). It comes back if it lies within `reacquire_tol_px` of that motion (a
        keypoint still tracked this frame), or (a lost keypoint, whose last motion is stale) if at least
        `reacquire_min` found points of the keypoint agree on one similarity motion (RANSAC): a few points
        matched on a plain table do not bring a keypoint back."""
        tr, px = self.tr, self.px
        dead = np.nonzero(~self.alive & self.carrier)[0]
        m = self.motion[self.owner[dead]]
        pred = np.einsum("nij,nj->ni", m[:, :, :2], self.s0[dead]) + m[:, :, 2]
        half = self.lk["winSize"][0] / 2
        inside = (pred[:, 0] >= half) & (pred[:, 0] < self.w - half) & (pred[:, 1] >= half) & (pred[:, 1] < self.h - half)
        dead, pred = dead[inside], pred[inside].astype(np.float32)
        found, ok = np.zeros((len(dead), 2), np.float32), np.zeros(len(dead), bool)
        for t in np.unique(self.ref_t[dead]):
            sel = np.nonzero(self.ref_t[dead] == t)[0]
            found[sel], ok[sel] = lk_forward_backward(self.frames[t], b, self.ref_pos[dead[sel]], self.fb_max, self.lk, pred[sel])
        tol = tr.reacquire_tol_px * px
        for i in np.unique(self.owner[dead[ok]]):
            cand = np.nonzero(ok & (self.owner[dead] == i))[0]
            if seen[i]:
                back = np.linalg.norm(found[cand] - pred[cand], axis=1) <= tol
            else:
                near = np.linalg.norm(found[cand] - pred[cand], axis=1) <= tr.reacquire_px * px
                cand = cand[near]
                if len(cand) < tr.reacquire_min:
                    continue
                mi, inl = cv2.estimateAffinePartial2D(self.s0[dead[cand]], found[cand], method=cv2.RANSAC,
                                                      ransacReprojThreshold=tol)
                back = np.zeros(len(cand), bool) if mi is None else inl.ravel() == 1
                if back.sum() < tr.reacquire_min:
                    continue
            j = dead[cand[back]]
            self.cur[j], self.alive[j] = found[cand[back]], True
        still = set(self.ref_t[~self.alive & self.carrier].tolist())
        self.frames = {t: g for t, g in self.frames.items() if t in still or t == 0}

