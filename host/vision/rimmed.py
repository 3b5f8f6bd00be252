"""Rimmed-wheel sinkage and terrain interface angles ([RW]): superpixels + normalized cuts.

Per frame ([RW] §III):
1. Undistort with the calibrated intrinsics (none without a checkerboard calibration), downsample to
   320 x 240 (`work_width_px`).
2. L*u*v* colour; superpixels. [RW] uses mean-shift (hs = 7, hr = 6.5, M = 20 px); here they are
   compact watershed superpixels: a regular grid of seeds, each moved to the lowest colour gradient
   in its cell, flooded by `cv2.watershed` over the L*u*v* image (boundary-adherent like mean-shift
   regions, a few hundred of them, in about a millisecond instead of ~40 ms for
   `pyrMeanShiftFiltering` alone).
3. Region adjacency graph: w(i, j) = exp(-|F_i - F_j|^2 / sigma_F) for superpixels sharing more than
   one boundary pixel, F = mean L*u*v* scaled to unit range (L / 100, u / 100, v / 100).
4. Normalized cut ([RW] Eq. 1-3; Shi & Malik): the second-smallest generalized eigenvector of
   (D - W) y = lambda D y (shift-invert Lanczos on one sparse LU of D - W, or dense `eigh` for small
   graphs), split at the threshold of least Ncut; the largest segment is split again until N = 40
   segments.
5. Segments touching the image bottom = soil. In each column crossing the wheel, the first non-soil
   pixel up from the soil is the wheel-soil boundary; the inner rim (masked, [RW]) and the wheel's
   outline are left out, so sinkage past the rim uses only the tyre part of the boundary. Superpixel
   borders follow the colour edge only to a few pixels: for the line fit (ncut), each column's row is
   moved to the strongest soil-to-tyre colour step within `refine_band_px` rows (sub-pixel); whether
   a boundary is accepted is still decided on the segmentation's own points.
6. Boundary pixels -> wheel plane (homography); least-squares line; h = distance of the wheel centre
   to it; S_e = R - h. The terrain interface angles at the two ends of the boundary ([RW] Eq. 4:
   theta = acos(V_down . c p / |c p|)), entry on the side of travel.
7. Quality from the line-fit residual; a boundary that is mostly not straight is refused.

Baselines the paper compares against (`--method otsu | kmeans`): Otsu's threshold on L*, and k-means
(k = 2) on L*u*v*, the soil class being the one at the image bottom; the same boundary and line fit.
Zero sinkage: no boundary inside the tyre -> 0 mm, interface angles null.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import asdict, dataclass
from functools import lru_cache
from typing import Any

import cv2
import numpy as np

from host.vision import calibration as C
from host.vision import result as R
from host.vision.image_checks import check_frame

METHODS = ("ncut", "otsu", "kmeans")


@dataclass(frozen=True)
class RimmedSettings:
    work_width_px: int = 320  # [RW]: 640x480 -> 320x240
    superpixel_px: float = 14.0  # seed spacing: ~390 superpixels at 320x240 ([RW]: 238-383)
    sigma_f: float = 0.045  # [RW]; on F = (L*, u*, v*) / 100
    smoothing_px: float = 1.5  # Gaussian on L*u*v* before the superpixels (ncut only)
    illumination_sigma_px: float = 12.0  # scale of the shading divided out before segmenting (ncut; 0: off)
    segments: int = 40  # [RW] N
    min_shared_px: int = 2  # superpixels touch when they share more than one boundary pixel
    edge_margin_mm: float = 3.0  # boundary points this close to the tyre outline / rim are dropped
    min_boundary_fraction: float = 0.12  # fewer boundary columns than this x the wheel width: zero sinkage
    max_line_rms_mm: float = 8.0  # a boundary this far from straight is not trusted
    inlier_mm: float = 4.0  # boundary points within 2x this of the robust line are kept
    min_inlier_fraction: float = 0.6
    min_inlier_span_fraction: float = 0.75  # ... and spans this much of the boundary's width
    min_contrast_fraction: float = 0.35  # colour step across the boundary vs the soil-tyre contrast
    refine_band_px: int = 8  # ncut: boundary rows refined to the colour step within +-this (~ superpixel / 2 + 1)


DEFAULT_SETTINGS = RimmedSettings()


@dataclass
class RimmedCalibration:
    method: str
    image_size_px: tuple[int, int] | None  # None: not known (no sample image given), any size is measured
    wheel_radius_mm: float
    rim_radius_mm: float
    homography: np.ndarray  # wheel plane (x right, y up, mm) -> undistorted image px
    homography_rms_px: float
    intrinsics: np.ndarray | None
    dist_coeffs: np.ndarray | None
    forward: str = "right"
    intrinsics_rms_px: float | None = None
    settings: RimmedSettings = DEFAULT_SETTINGS

    def to_json(self) -> dict[str, Any]:
        return {"kind": "rimmed", "method": self.method,
                "image_size_px": None if self.image_size_px is None else list(self.image_size_px),
                "wheel_radius_mm": self.wheel_radius_mm, "rim_radius_mm": self.rim_radius_mm,
                "homography_wheel_mm_to_px": self.homography.tolist(),
                "homography_reprojection_rms_px": self.homography_rms_px,
                "intrinsics": None if self.intrinsics is None else self.intrinsics.tolist(),
                "dist_coeffs": None if self.dist_coeffs is None else self.dist_coeffs.tolist(),
                "intrinsics_reprojection_rms_px": self.intrinsics_rms_px, "forward": self.forward,
                "wheel_frame": "x towards the image right, y up, mm, origin at the wheel centre",
                "settings": asdict(self.settings)}

    @classmethod
    def from_json(cls, doc: dict[str, Any], where: str = "calibration") -> RimmedCalibration:
        doc = C.check(doc, where)
        if doc["kind"] != "rimmed":
            raise C.CalibrationError(f"{where}: a {doc['kind']} calibration, not a rimmed-wheel one")
        try:
            hm = np.array(doc["homography_wheel_mm_to_px"], np.float64)
            if hm.shape != (3, 3) or not np.all(np.isfinite(hm)):
                raise ValueError
        except (KeyError, ValueError, TypeError):
            raise C.CalibrationError(f"{where}: homography_wheel_mm_to_px must be a 3x3 matrix") from None
        k = doc.get("intrinsics")
        dist = doc.get("dist_coeffs")
        if doc.get("forward", "right") not in ("right", "left"):
            raise C.CalibrationError(f"{where}: forward must be 'right' or 'left'")
        try:
            settings = RimmedSettings(**(doc.get("settings") or {}))
        except TypeError as e:
            raise C.CalibrationError(f"{where}: bad settings: {e}") from None
        r_w = C.require(doc, "wheel_radius_mm", where, True)
        r_r = C.require(doc, "rim_radius_mm", where, True)
        if r_r >= r_w:
            raise C.CalibrationError(f"{where}: rim_radius_mm must be smaller than wheel_radius_mm")
        size = doc.get("image_size_px")
        return cls(doc["method"], None if size is None else tuple(size), r_w, r_r, hm,
                   float(doc.get("homography_reprojection_rms_px") or 0.0),
                   None if k is None else np.array(k, np.float64),
                   None if dist is None else np.array(dist, np.float64), doc.get("forward", "right"),
                   doc.get("intrinsics_reprojection_rms_px"), settings)


# --------------------------------------------------------------------------------- superpixels
def superpixels(luv: np.ndarray, spacing_px: float) -> np.ndarray:
    """Compact watershed superpixels: int32 labels 0..n-1 (every pixel labelled)."""
    h, w = luv.shape[:2]
    # Colour gradient magnitude (max over channels) for seed placement and as the flooding relief.
    grad = np.zeros((h, w), np.float32)
    for c in range(3):
        ch = np.ascontiguousarray(luv[:, :, c])
        gx = cv2.Sobel(ch, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(ch, cv2.CV_32F, 0, 1, ksize=3)
        np.maximum(grad, cv2.magnitude(gx, gy), out=grad)
    markers = np.zeros((h, w), np.int32)
    # seed at the lowest gradient of each cell's central half (SLIC's perturbation), all cells at once
    cells, valid = _seed_cells(h, w, spacing_px)
    g = np.where(valid, grad.ravel()[cells], np.inf)
    seeds = cells[np.arange(cells.shape[0]), np.argmin(g, axis=1)]
    markers.ravel()[seeds] = np.arange(1, seeds.size + 1, dtype=np.int32)
    relief = cv2.normalize(grad, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    cv2.watershed(cv2.merge([relief, relief, relief]), markers)
    # watershed lines (-1) join the neighbour above / left (labels must cover every pixel)
    lines = markers < 0
    if lines.any():
        fill = markers.copy()
        fill[lines] = 0
        fill = cv2.dilate(fill.astype(np.float32), np.ones((3, 3), np.uint8)).astype(np.int32)
        markers[lines] = fill[lines]
        markers[markers <= 0] = 1
    return markers - 1


@lru_cache(maxsize=8)
def _seed_cells(h: int, w: int, spacing_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Flat pixel indices of each seed cell's central half (row-major, padded) and which are real:
    a regular grid of ny x nx cells, one row per cell (the same for every frame of a size)."""
    ny, nx = max(1, int(round(h / spacing_px))), max(1, int(round(w / spacing_px)))
    rows = []
    for iy in range(ny):
        y0, y1 = int(iy * h / ny), int((iy + 1) * h / ny)
        for ix in range(nx):
            x0, x1 = int(ix * w / nx), int((ix + 1) * w / nx)
            cy0, cy1 = y0 + (y1 - y0) // 4, y1 - (y1 - y0) // 4
            cx0, cx1 = x0 + (x1 - x0) // 4, x1 - (x1 - x0) // 4
            ys, xs = np.arange(cy0, min(cy1 + 1, h)), np.arange(cx0, min(cx1 + 1, w))
            rows.append((ys[:, None] * w + xs[None, :]).ravel())
    width = max(r.size for r in rows)
    cells = np.zeros((len(rows), width), np.int64)
    valid = np.zeros((len(rows), width), bool)
    for k, r in enumerate(rows):
        cells[k, :r.size] = r
        valid[k, :r.size] = True
    cells.setflags(write=False)
    valid.setflags(write=False)
    return cells, valid


def boundary_pairs(labels: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Keys lo * n + hi (lo < hi) of the label pairs that touch (4-neighbourhood), sorted, and how
    many boundary pixel pairs each shares."""
    sel = []
    for a, b in ((labels[:, :-1], labels[:, 1:]), (labels[:-1, :], labels[1:, :])):
        d = a != b
        sel += [a[d], b[d]]
    a = np.concatenate(sel[0::2]).astype(np.int64)
    b = np.concatenate(sel[1::2]).astype(np.int64)
    return np.unique(np.minimum(a, b) * n + np.maximum(a, b), return_counts=True)


def adjacency(labels: np.ndarray, n: int, min_shared: int) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (i < j) of labels sharing at least min_shared boundary pixel pairs (4-neighbourhood)."""
    keys, counts = boundary_pairs(labels, n)
    keep = keys[counts >= min_shared]
    return keep // n, keep % n


def merged_adjacency(keys: np.ndarray, counts: np.ndarray, n: int, group: np.ndarray, n_groups: int,
                     min_shared: int) -> tuple[np.ndarray, np.ndarray]:
    """`adjacency` of the image relabelled by group (label -> group id) from the labels' boundary_pairs:
    the boundary pixel pairs between two groups are those between their labels."""
    gi, gj = group[keys // n], group[keys % n]
    d = gi != gj
    gk, inv = np.unique(np.minimum(gi[d], gj[d]) * n_groups + np.maximum(gi[d], gj[d]), return_inverse=True)
    keep = gk[np.bincount(inv, weights=counts[d], minlength=gk.size) >= min_shared]
    return keep // n_groups, keep % n_groups


def _fiedler(w: np.ndarray, deg: np.ndarray, edges: tuple[np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray | None:
    """Second-smallest generalized eigenvector of (D - W) y = lambda D y.

    Small graphs (<= 60 nodes): dense `eigh` of M = D^-1/2 W D^-1/2 (second-largest eigenvector).
    Larger ones: shift-invert Lanczos. The spectrum of M crowds near 1 (a smooth graph), so Lanczos on
    M needs many matrix products and restarts; on B = D^1/2 (L + eps D)^-1 D^1/2 (L = D - W, sparse:
    a RAG has a handful of edges a node, so one sparse LU) the wanted eigenvalue 1 / (lambda_2 + eps)
    stands far from the rest and a few steps converge. The known eigenvector D^1/2 1 (lambda = 0) is
    projected out of every Lanczos vector; full reorthogonalisation. L + eps D is factored densely
    (Cholesky) up to `FIEDLER_DENSE_MAX` nodes, where that is cheaper than the sparse LU's set-up.
    edges: (i, j, w_ij), i != j, each pair once, the same weights as w."""
    from scipy.linalg import eigh

    n = deg.size
    y = _fiedler_lanczos(w, deg, edges) if n > 60 else None
    if y is None:  # small, or Lanczos did not converge
        dinv = 1.0 / np.sqrt(np.maximum(deg, 1e-12))
        vals, vecs = eigh(dinv[:, None] * w * dinv[None, :], subset_by_index=[n - 2, n - 1])
        y = vecs[:, 0] * dinv
    return y


FIEDLER_SHIFT = 1e-6  # eps above, relative to the degrees: far below lambda_2, far above rounding
FIEDLER_TOL = 1e-10  # Ritz residual relative to the Ritz value
FIEDLER_MAX_STEPS = 120
FIEDLER_DENSE_MAX = 160  # nodes up to which a dense Cholesky of L + eps D is cheaper than a sparse LU


def _fiedler_lanczos(w: np.ndarray, deg: np.ndarray,
                     edges: tuple[np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray | None:
    """The Fiedler vector by shift-invert Lanczos (see `_fiedler`); None if it did not converge."""
    n = deg.size
    try:
        if n <= FIEDLER_DENSE_MAX:
            from scipy.linalg import cho_factor, cho_solve

            lmat = -w
            lmat[np.diag_indices(n)] = deg * (1.0 + FIEDLER_SHIFT)
            cf = cho_factor(lmat, check_finite=False)

            def solve(b: np.ndarray) -> np.ndarray:
                return cho_solve(cf, b, check_finite=False)
        else:
            import scipy.sparse as sp
            from scipy.sparse.linalg import splu

            i, j, wv = edges
            diag = np.arange(n)
            lmat = sp.csc_matrix((np.concatenate([-wv, -wv, deg * (1.0 + FIEDLER_SHIFT)]),
                                  (np.concatenate([i, j, diag]), np.concatenate([j, i, diag]))), shape=(n, n))
            solve = splu(lmat, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                         options={"SymmetricMode": True}).solve
    except (RuntimeError, np.linalg.LinAlgError):  # singular: cannot happen for deg > 0, eps > 0; never crash
        return None
    sq = np.sqrt(deg)
    v1 = sq / math.sqrt(float(deg.sum()))
    m = min(n - 1, FIEDLER_MAX_STEPS)
    q = np.zeros((m + 1, n))
    x = np.linspace(-1.0, 1.0, n)
    x -= (v1 @ x) * v1
    q[0] = x / np.linalg.norm(x)
    t = np.zeros((m, m))  # the Lanczos tridiagonal
    for k in range(m):
        z = sq * solve(sq * q[k])
        z -= (v1 @ z) * v1
        t[k, k] = q[k] @ z
        for _ in range(2):  # full reorthogonalisation, twice is enough
            z -= q[:k + 1].T @ (q[:k + 1] @ z)
        beta = math.sqrt(float(z @ z))
        if (k >= 3 and k % 2 == 1) or beta < 1e-14 * abs(t[k, k]) or k == n - 2:
            vals, vecs = np.linalg.eigh(t[:k + 1, :k + 1])
            theta, s = vals[-1], vecs[:, -1]
            if beta * abs(s[-1]) <= FIEDLER_TOL * abs(theta) or beta < 1e-14 * abs(theta) or k == n - 2:
                return (s @ q[:k + 1]) / sq
        if k < m - 1:
            t[k, k + 1] = t[k + 1, k] = beta
            q[k + 1] = z / beta
    return None


def normalized_cuts(feat: np.ndarray, sizes: np.ndarray, ii: np.ndarray, jj: np.ndarray, sigma_f: float,
                    n_segments: int) -> np.ndarray:
    """Segment id per node: recursive two-way normalized cuts until n_segments (the biggest first)."""
    n = feat.shape[0]
    d2 = np.sum((feat[ii] - feat[jj]) ** 2, axis=1)
    wv = np.exp(-d2 / sigma_f)
    w_all = np.zeros((n, n))  # the pairs (ii, jj) are distinct, i < j
    w_all[ii, jj] = wv
    w_all[jj, ii] = wv
    seg = np.zeros(n, np.int64)
    pos = np.zeros(n, np.int64)  # node -> its index in the segment being split
    n_seg = 1
    stuck: set[int] = set()
    while n_seg < n_segments:
        area = np.bincount(seg, weights=sizes, minlength=n_seg)
        for s in stuck:
            area[s] = -1
        target = int(np.argmax(area))
        if area[target] <= 0:
            break
        idx = np.nonzero(seg == target)[0]
        if idx.size < 2:
            stuck.add(target)
            continue
        sub = w_all[idx][:, idx]
        deg = sub.sum(axis=1)
        if np.any(deg <= 0):  # an isolated node: cut it off
            cut = deg <= 0
        else:
            inside = (seg[ii] == target) & (seg[jj] == target)
            pos[idx] = np.arange(idx.size)
            y = _fiedler(sub, deg, (pos[ii[inside]], pos[jj[inside]], wv[inside]))
            if y is None:
                stuck.add(target)
                continue
            cut = _best_split(sub, deg, y)
        if cut is None or cut.all() or not cut.any():
            stuck.add(target)
            continue
        seg[idx[cut]] = n_seg
        n_seg += 1
    return seg


SPLIT_QUANTILES = np.linspace(0.08, 0.92, 12)  # the thresholds tried on the Fiedler vector


def _quantiles(y: np.ndarray, q: np.ndarray) -> np.ndarray:
    """np.quantile(y, q) (linear, 0 < q < 1), the same arithmetic without its per-call overhead."""
    ys = np.sort(y)
    vi = (ys.size - 1) * q
    lo = np.floor(vi).astype(np.int64)
    hi = np.minimum(lo + 1, ys.size - 1)
    g = vi - lo
    a, b = ys[lo], ys[hi]
    d = b - a
    return np.where(g >= 0.5, b - d * (1 - g), a + d * g)


def _best_split(w: np.ndarray, deg: np.ndarray, y: np.ndarray) -> np.ndarray | None:
    """The threshold on y with the smallest Ncut (Shi & Malik); all thresholds in one matrix product."""
    total = float(deg.sum())
    a = y[:, None] > _quantiles(y, SPLIT_QUANTILES)[None, :]
    av = a.astype(np.float64)
    assoc_a = deg @ av
    cut = np.einsum("ij,ij->j", av, w @ (1.0 - av))
    assoc_b = total - assoc_a
    ok = a.any(axis=0) & ~a.all(axis=0) & (assoc_a > 0) & (assoc_b > 0)
    if not ok.any():
        return None
    ncut = np.where(ok, cut / np.where(ok, assoc_a, 1.0) + cut / np.where(ok, assoc_b, 1.0), np.inf)
    return a[:, int(np.argmin(ncut))]


# ---------------------------------------------------------------------------------- segmentation
def soil_mask_ncut(luv: np.ndarray, refs: tuple[np.ndarray, np.ndarray], s: RimmedSettings,
                   debug: dict | None = None) -> np.ndarray:
    labels = superpixels(luv, s.superpixel_px)
    n = int(labels.max()) + 1
    flat = labels.ravel()
    sizes = np.bincount(flat, minlength=n).astype(np.float64)
    lf = luv.reshape(-1, 3)
    sums = np.column_stack([np.bincount(flat, weights=lf[:, c], minlength=n) for c in range(3)])  # float64
    feat = sums / (100.0 * np.maximum(sizes, 1))[:, None]
    keys, counts = boundary_pairs(labels, n)
    pair = keys[counts >= s.min_shared_px]
    ii, jj = pair // n, pair % n
    seg = normalized_cuts(feat, sizes, ii, jj, s.sigma_f, s.segments)
    seg_img = seg[labels]
    # Group the segments: the ones touching the image bottom are soil ([RW]); the soil region then
    # grows into a neighbouring segment whose mean colour is within half the soil-tyre contrast of
    # the soil segment it touches (a local test: a light gradient or a soft shadow across the soil
    # changes the colour step by step, the tyre edge in one step).
    nseg = int(seg.max()) + 1
    cnt = np.bincount(seg, weights=sizes, minlength=nseg)
    means = np.column_stack([np.bincount(seg, weights=sums[:, c], minlength=nseg) for c in range(3)]) / np.maximum(
        cnt, 1)[:, None]
    soil_ref, tyre_ref = refs
    tau = 0.5 * float(np.linalg.norm(soil_ref - tyre_ref))
    si, sj = merged_adjacency(keys, counts, n, seg, nseg, s.min_shared_px)
    nbrs: list[list[int]] = [[] for _ in range(nseg)]
    for a_, b_ in zip(si.tolist(), sj.tolist(), strict=True):
        nbrs[a_].append(b_)
        nbrs[b_].append(a_)
    is_soil = np.zeros(nseg, bool)
    queue = list(np.unique(seg_img[-1, :]))
    is_soil[queue] = True
    soil_like = np.sum((means - soil_ref) ** 2, axis=1) < np.sum((means - tyre_ref) ** 2, axis=1)
    while queue:
        i = queue.pop()
        for j in nbrs[i]:
            step = float(np.linalg.norm(means[j] - means[i]))
            if not is_soil[j] and (step < 0.25 * tau * 2 or (step < tau and soil_like[j])):
                is_soil[j] = True
                queue.append(j)
    mask = _connected_to_bottom(is_soil[seg_img])
    if debug is not None:
        debug["superpixels"] = _draw_labels(luv, labels)
        debug["segments"] = _draw_labels(luv, seg_img, fill=True)
    return mask


def _connected_to_bottom(mask: np.ndarray) -> np.ndarray:
    n, lab = cv2.connectedComponents(mask.astype(np.uint8), connectivity=4)
    keep = np.unique(lab[-1, :][mask[-1, :]])
    return np.isin(lab, keep)


def soil_mask_otsu(luv: np.ndarray, refs: tuple[np.ndarray, np.ndarray], s: RimmedSettings,
                   debug: dict | None = None) -> np.ndarray:
    lum = cv2.normalize(luv[:, :, 0], None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    _, th = cv2.threshold(lum, 0, 1, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    cls = th.astype(bool)
    soil_cls = np.mean(cls[-1, :]) >= 0.5
    return cls == soil_cls


def soil_mask_kmeans(luv: np.ndarray, refs: tuple[np.ndarray, np.ndarray], s: RimmedSettings,
                     debug: dict | None = None) -> np.ndarray:
    data = luv.reshape(-1, 3).astype(np.float32)
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 0.5)
    cv2.setRNGSeed(1)
    _, lab, _ = cv2.kmeans(data, 2, None, crit, 2, cv2.KMEANS_PP_CENTERS)
    lab = lab.reshape(luv.shape[:2])
    soil = np.bincount(lab[-1, :], minlength=2).argmax()
    return lab == soil


MASKERS = {"ncut": soil_mask_ncut, "otsu": soil_mask_otsu, "kmeans": soil_mask_kmeans}


def _draw_labels(luv: np.ndarray, labels: np.ndarray, fill: bool = False) -> np.ndarray:
    bgr = cv2.cvtColor(luv, cv2.COLOR_Luv2BGR)
    bgr = np.clip(bgr * 255, 0, 255).astype(np.uint8)
    if fill:
        rng = np.random.default_rng(0)
        pal = rng.integers(40, 255, (int(labels.max()) + 1, 3), dtype=np.uint8)
        bgr = cv2.addWeighted(bgr, 0.4, pal[labels], 0.6, 0)
    edge = np.zeros(labels.shape, bool)
    edge[:, 1:] |= labels[:, 1:] != labels[:, :-1]
    edge[1:, :] |= labels[1:, :] != labels[:-1, :]
    bgr[edge] = (0, 255, 255)
    return bgr


# --------------------------------------------------------------------------------- measurement
def _wheel_mask(h_work: np.ndarray, shape: tuple[int, int], radius_mm: float) -> np.ndarray:
    a = np.linspace(0, 2 * math.pi, 181)
    poly = cv2.perspectiveTransform(np.column_stack([radius_mm * np.cos(a), radius_mm * np.sin(a)]).reshape(
        -1, 1, 2), h_work).reshape(-1, 2)
    m = np.zeros(shape, np.uint8)
    cv2.fillPoly(m, [np.rint(poly * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
    return m.astype(bool)


def boundary_points(soil: np.ndarray, tyre: np.ndarray, rim: np.ndarray) -> np.ndarray:
    """(u, v) per column: the first non-soil pixel above the soil that touches the bottom, when it is
    on the tyre (not on the rim, not outside the wheel)."""
    h, w = soil.shape
    pts = []
    for u in range(w):
        col = soil[:, u]
        if not col[-1]:
            continue
        nz = np.nonzero(~col[::-1])[0]
        if nz.size == 0:
            continue
        v = h - 1 - int(nz[0])  # first non-soil pixel going up
        if tyre[v, u] and not rim[v, u]:
            pts.append((u, v + 0.5))  # the boundary lies between this pixel and the soil below it
    return np.array(pts, np.float64).reshape(-1, 2)


def refine_rows(luv: np.ndarray, pts: np.ndarray, band_px: int, refs: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Each boundary point moved, in its column, to the strongest soil-to-tyre colour step within
    band_px rows (sub-pixel by a parabola through the step's neighbours): superpixel borders follow
    the colour edge only to within a few pixels. The step is the colour change going up projected on
    the soil-to-tyre colour direction, so texture edges of the other sign do not count."""
    if pts.shape[0] == 0:
        return pts
    h = luv.shape[0]
    d = (refs[1] - refs[0]).astype(np.float32)
    nd = float(np.linalg.norm(d))
    if nd <= 0:
        return pts
    # colour step between rows r and r + 1 (upper minus lower), located at r + 0.5 (the boundary convention)
    step = -np.diff(luv.astype(np.float32), axis=0) @ (d / nd)
    out = pts.copy()
    for k, (u, v) in enumerate(pts):
        r0 = int(v - 0.5)  # the boundary lies between rows r0 and r0 + 1
        lo, hi = max(0, r0 - band_px), min(h - 2, r0 + band_px)
        col = step[lo:hi + 1, int(u)]
        i = int(np.argmax(col))
        off = 0.0
        if 0 < i < col.size - 1:
            den = col[i - 1] - 2 * col[i] + col[i + 1]
            if den < 0:
                off = 0.5 * (col[i - 1] - col[i + 1]) / den
        out[k, 1] = lo + i + 0.5 + off
    return out


def measure(img: np.ndarray | None, cal: RimmedCalibration | None, method: str | None = None,
            debug: dict[str, np.ndarray] | None = None) -> R.VisionResult:
    meth = method or (cal.method if cal else "ncut")
    if cal is None:
        return R.VisionResult.refuse(meth, R.NO_CALIBRATION)
    if meth not in METHODS:
        return R.VisionResult.refuse(meth, R.BAD_CALIBRATION, f"{meth!r} is not a rimmed-wheel method")
    why = check_frame(img, cal.image_size_px)
    if why:
        return R.VisionResult.refuse(meth, why)
    assert img is not None
    s = cal.settings
    bgr = img if img.ndim == 3 else cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    bgr = bgr[:, :, :3]
    if cal.intrinsics is not None and cal.dist_coeffs is not None and np.any(cal.dist_coeffs):
        bgr = cv2.undistort(bgr, cal.intrinsics, cal.dist_coeffs)
    h0, w0 = bgr.shape[:2]
    scale = s.work_width_px / w0
    work = cv2.resize(bgr, (s.work_width_px, int(round(h0 * scale))), interpolation=cv2.INTER_AREA)
    # pixel-centre convention: work = (full + 0.5) * scale - 0.5
    to_work = np.array([[scale, 0, 0.5 * scale - 0.5], [0, scale, 0.5 * scale - 0.5], [0, 0, 1]])
    h_work = to_work @ cal.homography
    wf = work.astype(np.float32) / 255.0
    if meth == "ncut" and s.illumination_sigma_px > 0:
        # Shading (a soft shadow, light falling off) multiplies the image smoothly: divide it out
        # by the local mean brightness, so that the soil in and out of a shadow looks alike.
        lum = cv2.GaussianBlur(wf.mean(axis=2), (0, 0), s.illumination_sigma_px)
        wf = np.clip(wf * (0.5 / np.maximum(lum, 0.02))[:, :, None], 0.0, 1.0)
    luv = cv2.cvtColor(wf, cv2.COLOR_BGR2Luv)
    if meth == "ncut":  # mean-shift's smoothing, which the superpixels here do not have: the grain
        luv = cv2.GaussianBlur(luv, (0, 0), s.smoothing_px)
    shape = luv.shape[:2]
    r_m = s.edge_margin_mm
    tyre = _wheel_mask(h_work, shape, cal.wheel_radius_mm - r_m)
    rim = _wheel_mask(h_work, shape, cal.rim_radius_mm + r_m)
    upper = _wheel_mask(h_work, shape, cal.wheel_radius_mm - 2 * r_m) & ~_wheel_mask(
        h_work, shape, cal.rim_radius_mm + 2 * r_m)
    centre_v = float(cv2.perspectiveTransform(np.zeros((1, 1, 2)), h_work)[0, 0, 1])
    upper[int(max(0, centre_v)):, :] = False
    bottom_rows = max(2, shape[0] // 40)
    refs = (luv[-bottom_rows:].reshape(-1, 3).mean(axis=0),
            luv[upper].mean(axis=0) if upper.any() else luv[:bottom_rows].reshape(-1, 3).mean(axis=0))
    if _bottom_is_tyre(luv, h_work, cal.wheel_radius_mm - s.edge_margin_mm - 1.0, refs):
        # the tyre's lowest part is in view: the wheel rests on the soil ([RW] zero-sinkage condition)
        return R.VisionResult(meth, 0.0, 0.8, None, None, None, extra={"tyre_bottom_visible": True})
    soil = MASKERS[meth](luv, refs, s, debug)
    pts = boundary_points(soil, tyre, rim)
    # the boundary is accepted or refused on the segmentation's own points (below); the line is then
    # fitted to the points refined to the colour step (ncut), once it is accepted
    wheel_cols = np.nonzero(tyre.any(axis=0))[0]
    if debug is not None:
        vis = work.copy()
        vis[soil] = (0.5 * vis[soil] + (0, 90, 0)).astype(np.uint8)
        for u, v in pts:
            cv2.circle(vis, (int(u), int(v)), 1, (0, 0, 255), -1)
        debug["boundary"] = vis
    if pts.shape[0] < max(6, s.min_boundary_fraction * wheel_cols.size):
        return R.VisionResult(meth, 0.0, 0.9, None, None, None, extra={"boundary_points": int(pts.shape[0])})
    hinv = np.linalg.inv(h_work)
    mm = cv2.perspectiveTransform(pts.reshape(-1, 1, 2), hinv).reshape(-1, 2)
    if float(np.median(np.hypot(mm[:, 0], mm[:, 1]))) > cal.wheel_radius_mm - 2 * s.edge_margin_mm:
        # the "boundary" hugs the tyre's outline: the soil only touches the wheel
        return R.VisionResult(meth, 0.0, 0.8, None, None, None, extra={"boundary_points": int(pts.shape[0])})
    # resample evenly in x (columns are not evenly spaced on the wheel plane), fit y = a x + b
    order = np.argsort(mm[:, 0])
    mm = mm[order]
    n_all = mm.shape[0]
    a, b, keep = _robust_line(mm, s.inlier_mm)
    span_all = float(np.ptp(mm[:, 0]))
    span_in = float(np.ptp(mm[keep, 0])) if keep.sum() >= 2 else 0.0
    mm = mm[keep]
    res = mm[:, 1] - (a * mm[:, 0] + b)
    rms = float(np.sqrt(np.mean(res ** 2)))
    if keep.sum() < s.min_inlier_fraction * n_all:
        return R.VisionResult.refuse(meth, R.NO_WHEEL, f"boundary not straight ({keep.sum()}/{n_all} points "
                                     "on a line)")
    if span_in < s.min_inlier_span_fraction * span_all:
        return R.VisionResult.refuse(meth, R.NO_WHEEL, f"the straight part of the boundary spans {span_in:.0f} of "
                                     f"{span_all:.0f} mm")
    if rms > s.max_line_rms_mm:
        return R.VisionResult.refuse(meth, R.NO_WHEEL, f"boundary not straight (rms {rms:.1f} mm)")
    contrast = _contrast_across(luv, h_work, a, b, mm[0, 0], mm[-1, 0], s.edge_margin_mm + 1.0)
    ref_contrast = float(np.linalg.norm(refs[0] - refs[1]))
    if ref_contrast > 0 and contrast < s.min_contrast_fraction * ref_contrast:
        # no step in colour across the line: the segmentation ran into the tyre, there is no boundary
        # on the tyre; the soil only touches the wheel (zero sinkage) when the line is near its bottom
        return R.VisionResult.refuse(meth, R.NO_WHEEL, f"no colour step across the boundary ({contrast:.1f})")
    if meth == "ncut" and s.refine_band_px > 0:
        fine = refine_rows(luv, pts, s.refine_band_px, refs)
        mm = cv2.perspectiveTransform(fine.reshape(-1, 1, 2), hinv).reshape(-1, 2)
        mm = mm[np.argsort(mm[:, 0])]
        a, b, keep = _robust_line(mm, s.inlier_mm)
        mm = mm[keep]
        rms = float(np.sqrt(np.mean((mm[:, 1] - (a * mm[:, 0] + b)) ** 2)))
    hdist = abs(b) / math.hypot(a, 1.0)
    sink = cal.wheel_radius_mm - hdist if b < 0 else cal.wheel_radius_mm + hdist
    # interface angles at the two ends of the boundary (entry on the side of travel): the end of
    # the boundary is extrapolated along its last 25 mm to the tyre's outline (the margin left out),
    # or along the fitted line when that end stretch does not reach the outline (the segmentation
    # stopped short of the tyre there)
    left = _end_on_rim(mm[mm[:, 0] <= mm[0, 0] + 25.0], cal.wheel_radius_mm, mm[0], -1.0, (a, b))
    right = _end_on_rim(mm[mm[:, 0] >= mm[-1, 0] - 25.0], cal.wheel_radius_mm, mm[-1], +1.0, (a, b))

    def tia(p: np.ndarray) -> float:
        return math.degrees(math.acos(max(-1.0, min(1.0, -p[1] / math.hypot(p[0], p[1])))))

    entry, exit_ = (right, left) if cal.forward == "right" else (left, right)
    q = max(0.0, min(1.0, 1.0 - rms / s.max_line_rms_mm)) * min(1.0, mm.shape[0] / max(1, 0.5 * wheel_cols.size))
    return R.VisionResult(meth, max(0.0, float(sink)), round(q, 3), None, tia(entry), tia(exit_),
                          extra={"line_rms_mm": round(rms, 3), "boundary_points": int(mm.shape[0]),
                                 "past_rim": bool(hdist < cal.rim_radius_mm and b < 0)})


def _bottom_is_tyre(luv: np.ndarray, h_work: np.ndarray, radius_mm: float,
                    refs: tuple[np.ndarray, np.ndarray]) -> bool:
    """Whether the bottom of the tyre (within 25 deg of straight down, just inside the outline) looks
    like tyre, not soil: then nothing covers it."""
    ang = np.radians(np.linspace(-115.0, -65.0, 31))
    pts = np.column_stack([radius_mm * np.cos(ang), radius_mm * np.sin(ang)])
    q = cv2.perspectiveTransform(pts.reshape(-1, 1, 2), h_work).reshape(-1, 2)
    h, w = luv.shape[:2]
    if not (np.all(q >= 0) and np.all(q[:, 0] < w) and np.all(q[:, 1] < h)):
        return False
    col = cv2.remap(luv, q[:, 0:1].astype(np.float32), q[:, 1:2].astype(np.float32), cv2.INTER_LINEAR).reshape(-1, 3)
    d_soil = np.linalg.norm(col - refs[0], axis=1)
    d_tyre = np.linalg.norm(col - refs[1], axis=1)
    return float(np.mean(d_tyre < d_soil)) > 0.7


def _contrast_across(luv: np.ndarray, h_work: np.ndarray, a: float, b: float, x0: float, x1: float,
                     offset_mm: float) -> float:
    """|mean colour above - mean colour below| along the line y = a x + b (wheel plane), offset_mm each side."""
    xs = np.linspace(x0, x1, 40)
    n = np.array([-a, 1.0]) / math.hypot(a, 1.0)  # unit normal pointing up
    pts = np.column_stack([xs, a * xs + b])
    side = []
    for sign in (1.0, -1.0):
        q = cv2.perspectiveTransform((pts + sign * offset_mm * n).reshape(-1, 1, 2), h_work).reshape(-1, 2)
        vals = cv2.remap(luv, q[:, 0:1].astype(np.float32), q[:, 1:2].astype(np.float32), cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE).reshape(-1, 3)
        side.append(vals.mean(axis=0))
    return float(np.linalg.norm(side[0] - side[1]))


def _robust_line(mm: np.ndarray, inlier_mm: float) -> tuple[float, float, np.ndarray]:
    """y = a x + b through the boundary points, robust to stretches the segmentation got wrong (a
    shadowed bit of soil left out, soil grown into the tyre): the line with the most points within
    inlier_mm over deterministic pairs of points (RANSAC-like), then least squares on those points."""
    n = mm.shape[0]
    idx = np.linspace(0, n - 1, min(n, 24)).astype(int)
    # all candidate pairs at once, in the order (i, j) of a double loop; the first with the most inliers
    i, j = np.repeat(idx, idx.size), np.tile(idx, idx.size)
    dx = mm[j, 0] - mm[i, 0]
    ok = dx >= 20.0
    best_keep = np.ones(n, bool)
    if ok.any():
        i, j, dx = i[ok], j[ok], dx[ok]
        a = (mm[j, 1] - mm[i, 1]) / dx
        b = mm[i, 1] - a * mm[i, 0]
        inl = np.abs(mm[None, :, 1] - (a[:, None] * mm[None, :, 0] + b[:, None])) <= 2.0 * inlier_mm
        best_keep = inl[int(np.argmax(inl.sum(axis=1)))]
    a, b = np.polyfit(mm[best_keep, 0], mm[best_keep, 1], 1)
    keep = np.abs(mm[:, 1] - (a * mm[:, 0] + b)) <= 2.0 * inlier_mm  # the inliers of the refined line
    if keep.sum() >= 3:
        a, b = np.polyfit(mm[keep, 0], mm[keep, 1], 1)
    return float(a), float(b), keep


def _circle_x(a: float, b: float, radius: float, side: float) -> float | None:
    """x where the line y = a x + b meets x^2 + y^2 = radius^2 on the given side (-1 left, +1 right)."""
    qa, qb, qc = 1 + a * a, 2 * a * b, b * b - radius * radius
    disc = qb * qb - 4 * qa * qc
    if disc < 0:
        return None
    return (-qb + side * math.sqrt(disc)) / (2 * qa)


def _end_on_rim(pts: np.ndarray, radius: float, fallback: np.ndarray, side: float,
                line: tuple[float, float]) -> np.ndarray:
    """Where the boundary meets the circle of the wheel radius: the line through its end stretch
    (pts) extended, when that lands within 20 mm of the end point; else the fitted line `line` (a, b)
    extended (an end stretch far from the outline: the segmentation stopped short there); the end
    point itself when neither meets the circle."""
    if pts.shape[0] >= 4 and np.ptp(pts[:, 0]) >= 3.0:
        a, b = np.polyfit(pts[:, 0], pts[:, 1], 1)
        x = _circle_x(a, b, radius, side)
        if x is not None and abs(x - fallback[0]) <= 20.0:
            return np.array([x, a * x + b])
    a, b = line
    x = _circle_x(a, b, radius, side)
    return fallback if x is None else np.array([x, a * x + b])


# ----------------------------------------------------------------------------------- calibration
def calibrate(method: str, image_size_px: tuple[int, int], wheel_radius_mm: float, rim_radius_mm: float,
              points_px: np.ndarray, points_mm: np.ndarray, intrinsics: dict | None = None,
              forward: str = "right") -> RimmedCalibration:
    from host.vision.camera_calibration import homography

    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}")
    if not (wheel_radius_mm > 0 and 0 < rim_radius_mm < wheel_radius_mm):
        raise ValueError("need 0 < rim radius < wheel radius")
    k = dist = None
    if intrinsics:
        k = np.array(intrinsics["intrinsics"], np.float64)
        dist = np.array(intrinsics["dist_coeffs"], np.float64)
    hm, err = homography(points_px, points_mm, k, dist)
    return RimmedCalibration(method, image_size_px, float(wheel_radius_mm), float(rim_radius_mm), hm, round(err, 4),
                             k, dist, forward, None if not intrinsics else intrinsics["reprojection_rms_px"])


def calibrate_command(a: argparse.Namespace) -> int:
    from host.vision import camera_calibration as CC

    def fail(msg: str) -> int:
        print(f"wheelsink vision: {msg}", file=sys.stderr)
        return 2

    if a.wheel_radius_mm is None or a.rim_radius_mm is None or not a.points:
        return fail("calibrate --method ncut|otsu|kmeans needs --wheel-radius-mm, --rim-radius-mm and --points")
    try:
        px, mm = CC.read_points(a.points)
        intr = CC.intrinsics_from_checkerboards(a.checkerboard, CC.parse_board(a.board)) if a.checkerboard else None
    except CC.CameraCalibrationError as e:
        return fail(str(e))
    # The image size lets measure refuse frames of another camera: from a sample image given after the
    # options, else from the checkerboard images; without either it stays unknown (null).
    size = None if intr is None else tuple(intr["image_size_px"])
    if a.images:
        from host.vision.image_checks import read_image

        img, why = read_image(a.images[0])
        if img is None:
            return fail(f"{a.images[0]}: {why}")
        size = (img.shape[1], img.shape[0])
    try:
        cal = calibrate(a.method, size, a.wheel_radius_mm, a.rim_radius_mm, px, mm, intr, a.forward)
    except (ValueError, CC.CameraCalibrationError) as e:
        return fail(str(e))
    C.save(cal.to_json(), a.out)
    print(f"wrote {a.out}: homography from {len(px)} point pairs, reprojection rms {cal.homography_rms_px:.3f} px"
          + (f"; intrinsics rms {cal.intrinsics_rms_px:.3f} px" if intr else "; no lens distortion"),
          file=sys.stderr)
    return 0


def file_measurer(doc: dict[str, Any], where: str):
    from host.vision.image_checks import read_image

    cal = RimmedCalibration.from_json(doc, where)

    def one(f: str, _ang: float | None, _pitch: float, dbg: dict | None) -> R.VisionResult:
        img, why = read_image(f)
        if img is None:
            return R.VisionResult.refuse(cal.method, why or R.UNREADABLE)
        return measure(img, cal, debug=dbg)

    return one
