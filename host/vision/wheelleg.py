"""Wheel-leg sinkage from the leg's stripes ([WL] §2.3, Eq. 5): VBDS (both sides) and VBSS (one side).

The paper's pipeline, kept stage for stage: Gaussian blur -> Canny (Table 1: 300 / 450) -> morphological
merging (close, 3x3 ellipse, 6 iterations; here on the 2x2-pooled edges with 3, the same reach) -> closed
external contours -> the two largest leg-side contours (VBDS) or the largest (VBSS), one when the second
is under a minimum area -> leg-soil interface rows (measured at full resolution) -> Eq. 5:

    sinkage_mm = (y0_px(theta_L) - (row_L + row_R) / 2) / cos(pitch) * mm_per_px

What is added for accuracy (the paper takes the lowest pixel of each contour, which gravel and
shadows touching the leg end move by several pixels):

- Contours are only candidates. A candidate is a leg side when it is elongated and the image along
  its axis carries the calibrated stripe period: the relative amplitude of that frequency
  (`stripe_modulation`) is high on stripes and low on gravel, rocks and shadow edges. Sides pair
  into legs (parallel, at the calibrated spacing); the stance leg is the one nearest to straight
  down (gravity, with the pitch). A cascade lowers the Canny thresholds when no leg is found
  (back-light and dark scenes halve the stripe contrast).
- The interface is found on the image, not on the contour: lines parallel to the leg axis across
  each striped band are sampled (bilinear) and demodulated at the stripe period; where the relative
  stripe amplitude falls to half of its value just above (a multiplicative shadow does not change
  it), the stripes end: the soil. A straight line through those end points across the band gives
  the band's lowest visible point at sub-pixel precision (the lowest of its two edges).
- Zero-occlusion calibration from soil-free frames: every visible leg of every frame is a pose
  (image angle, centreline end). With two or more poses the hub and the leg's end radius are fitted,
  so y0_px(theta) = hub_row + end_radius * cos(theta) for any angle; with one pose, that pose is used.

Angles: the image angle of a leg is measured like theta_L in docs/CONVENTIONS.md for a camera whose
image plane is parallel to the leg plane (column = body +X, row = body -Z): from image-down, positive
towards image-left. Calibrations given with `leg_angles` keep the offset between both.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from host.units import wrap_half
from host.vision import calibration as C
from host.vision import result as R
from host.vision.image_checks import check_frame, to_gray

METHODS = ("vbds", "vbss")
STRIPE_MM = 1.0  # [WL]: 1 mm black / white stripes (prior for the period search only)
BAND_MM = 5.0  # [WL]-like striped band width (prior for the candidate filter only)


@dataclass(frozen=True)
class WheelLegSettings:
    blur_kernel_px: int = 3  # [WL] "small" Gaussian kernel
    canny_lower: float = 300.0  # [WL] Table 1
    canny_upper: float = 450.0
    morph_kernel_px: int = 3  # [WL] Table 1: 3x3 ellipse, 6 iterations
    morph_iterations: int = 6
    threshold_cascade: tuple[float, ...] = (1.0, 0.5, 0.25, 0.15)  # Canny thresholds x these until a leg is found
    min_second_area_frac: float = 0.25  # VBDS keeps one side when the second is smaller than this x the first
    min_stripe_modulation: float = 0.18  # relative stripe amplitude of a leg side (stripes ~0.5, soil < 0.1)
    end_fraction: float = 0.5  # the stripes end where their amplitude falls to this x the value above
    min_side_length_px: float = 24.0


DEFAULT_SETTINGS = WheelLegSettings()


# ------------------------------------------------------------------------------------ geometry
@dataclass
class Side:
    """One striped band (a leg side) in the image: axis point p0, unit direction d (away from the hub),
    lateral unit normal n = (cos theta, sin theta); rho along d from p0, lambda along n."""

    p0: np.ndarray
    d: np.ndarray
    n: np.ndarray
    rho_range: tuple[float, float]
    area_px: float
    modulation: float
    contour: np.ndarray
    lat_edges: tuple[float, float] = (0.0, 0.0)  # band edges (lambda) found on the image
    end_rho: float | None = None  # where the stripes end, at the band centre
    interface_px: tuple[float, float] | None = None  # lowest visible point of the band (u, v)
    fit_rms_px: float = 0.0
    reaches_end: bool = False
    visible_area_px: float = 0.0  # band width x the length from the contour's start to the stripe end

    @property
    def angle_rad(self) -> float:
        return math.atan2(-self.d[0], self.d[1])

    def point(self, rho: float, lam: float) -> np.ndarray:
        return self.p0 + rho * self.d + lam * self.n


@dataclass
class Leg:
    sides: list[Side]

    @property
    def angle_rad(self) -> float:
        d = sum(s.d for s in self.sides)
        return math.atan2(-d[0], d[1])

    @property
    def area_px(self) -> float:
        return sum(s.area_px for s in self.sides)


@dataclass
class Detection:
    """Everything one frame's detection found (for measurement, calibration and debug pictures)."""

    edges: np.ndarray
    merged: np.ndarray
    contours: list[np.ndarray]
    sides: list[Side]
    legs: list[Leg]
    threshold_scale: float
    gray: GrayImage = field(repr=False, default=None)  # type: ignore[assignment]  # FrameGray with a roi


def _med(a: np.ndarray) -> float:
    """Median of a 1-D array (the upper one for an even count): np.partition, a fraction of np.median's
    cost on the short profiles of this module."""
    if a.size == 0:
        return 0.0
    k = a.size // 2
    return float(np.partition(a, k)[k])


def _row_means(a: np.ndarray) -> np.ndarray:
    """a.mean(axis=1), the same sum and division (np.mean adds with np.add.reduce in a's dtype and
    divides by the count), without np.mean's Python-level overhead on these short rows."""
    return np.add.reduce(a, axis=1) / a.shape[1]


def _wrap(a: float) -> float:
    return wrap_half(a, 2 * math.pi)


# --------------------------------------------------------------------------- stripe demodulation
# Along-axis sample step: fine where the stripe end is located (sub-pixel interface), coarser where only
# the stripes' presence across a band or a spoke is scored (several samples per period still).
FINE_STEP_PX = 0.5
SEARCH_STEP_PX = 1.0
# Across a band (band edges, centres): the lateral stripe amplitude is smooth over a pixel or two, and
# its half-level crossings are interpolated.
LATERAL_STEP_PX = 1.0


def _odd_samples(period_px: float, step_px: float = FINE_STEP_PX) -> tuple[int, float]:
    m = max(3, int(round(period_px / step_px)))
    if m % 2 == 0:
        m += 1
    return m, period_px / m


class FrameGray:
    """A colour frame's grey image, converted where it is used: a box (the stance region and a margin)
    first, the whole frame the first time a sample reaches outside the box. The conversion is per pixel
    (the box converted alone equals that part of the whole frame's grey) and writes into one frame-sized
    image; a sample is read from it before the whole frame is converted only when all its bilinear taps
    lie inside the box: every sample is the one the whole frame's grey gives."""

    __slots__ = ("_img", "box", "image", "_whole")

    def __init__(self, img: np.ndarray, box: tuple[int, int, int, int]):
        x0, y0, x1, y1 = box
        self._img = img
        self.box = box
        self.image = np.empty(img.shape[:2], np.uint8)  # grey inside the box (all of it once _whole)
        cv2.cvtColor(img[y0:y1, x0:x1], _GRAY_CODES[img.shape[2]], dst=self.image[y0:y1, x0:x1])
        self._whole = False

    def whole(self) -> np.ndarray:
        if not self._whole:
            cv2.cvtColor(self._img, _GRAY_CODES[self._img.shape[2]], dst=self.image)
            self._whole = True
        return self.image

    def sample(self, pts_u: np.ndarray, pts_v: np.ndarray) -> np.ndarray:
        u = pts_u.astype(np.float32, copy=False)
        v = pts_v.astype(np.float32, copy=False)
        x0, y0, x1, y1 = self.box
        # (NaN fails these comparisons: the whole frame then.)
        inside = self._whole or (u.size > 0 and u.min() >= x0 and u.max() <= x1 - 2 and v.min() >= y0
                                 and v.max() <= y1 - 2)
        return _remap(self.image if inside else self.whole(), u, v)


_GRAY_CODES = {3: cv2.COLOR_BGR2GRAY, 4: cv2.COLOR_BGRA2GRAY}  # as image_checks.to_gray


GrayImage = np.ndarray | FrameGray


def _remap(gray: np.ndarray, pts_u: np.ndarray, pts_v: np.ndarray) -> np.ndarray:
    return cv2.remap(gray, pts_u.astype(np.float32, copy=False), pts_v.astype(np.float32, copy=False),
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0).astype(np.float32)


def _sample(gray: GrayImage, pts_u: np.ndarray, pts_v: np.ndarray) -> np.ndarray:
    if isinstance(gray, FrameGray):
        return gray.sample(pts_u, pts_v)
    return _remap(gray, pts_u, pts_v)


def _line_points(u0: np.ndarray, v0: np.ndarray, du: float, dv: float,
                 rho: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sample points (u0 + rho du, v0 + rho dv) of lines starting at (u0, v0) (columns), rho along the
    rows; built in float32 (what remap takes; its sub-pixel grid is 1/32 px)."""
    r = rho.astype(np.float32, copy=False)
    return (u0.astype(np.float32)[:, None] + r * np.float32(du), v0.astype(np.float32)[:, None] + r * np.float32(dv))


@functools.lru_cache(maxsize=64)
def _demod_kernels(period_px: float, step_px: float, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """cos / sin of the stripe frequency over one period of samples, centred, / m (a box mean), and the
    box mean itself (filter2D: several times faster than cv2.blur on these short float rows)."""
    k = (np.arange(m) - m // 2) * step_px * (2 * math.pi / period_px)
    return ((np.cos(k) / m).astype(np.float32)[None, :], (np.sin(k) / m).astype(np.float32)[None, :],
            np.full((1, m), 1.0 / m, np.float32))


def _modulation(prof: np.ndarray, period_px: float, step_px: float, m: int) -> np.ndarray:
    """Relative amplitude of the stripe frequency along axis 1 (one-period box window, centred).

    |sum_k p[i+k] e^(-jw(i+k))| = |sum_k p[i+k] e^(-jwk)|: the demodulation is a correlation with one
    fixed complex kernel (rows are independent: the kernels are one row high)."""
    kc, ks, kb = _demod_kernels(period_px, step_px, m)
    re = cv2.filter2D(prof, -1, kc, borderType=cv2.BORDER_REPLICATE)
    im = cv2.filter2D(prof, -1, ks, borderType=cv2.BORDER_REPLICATE)
    mean = cv2.filter2D(prof, -1, kb, borderType=cv2.BORDER_REPLICATE)
    return cv2.divide(cv2.magnitude(re, im), np.maximum(mean, np.float32(8.0)), scale=2.0)


def _axis_profile(gray: GrayImage, side: Side, lams: np.ndarray, rho0: float, rho1: float,
                  step: float) -> np.ndarray:
    rho = np.arange(rho0, rho1, step)
    pu, pv = _line_points(side.p0[0] + lams * side.n[0], side.p0[1] + lams * side.n[1], side.d[0], side.d[1],
                          rho[None, :])
    return _sample(gray, pu, pv)


def stripe_modulation(gray: GrayImage, side: Side, period_px: float) -> float:
    m, step = _odd_samples(period_px)
    r0, r1 = side.rho_range
    prof = _axis_profile(gray, side, np.array([0.0]), r0 + 2, max(r0 + 2 + 3 * period_px, r1 - 2), step)
    mod = _modulation(prof, period_px, step, m)[0]
    return _med(mod[m:-m]) if mod.size > 2 * m + 2 else 0.0


def _falling_crossings(r: np.ndarray, start: int, frac: float, guard: int, ref_end: int | None = None) -> np.ndarray:
    """Per row of r, the sub-sample index where r falls below frac x its local level above (nan if it
    never does, or if no stripe-free stretch inside the profile follows the fall). The level is first
    taken over r[start:ref_end] (default: the first half), then just above the fall. The
    searches run on all rows at once; only that local level is a per-row median."""
    rows, n = r.shape
    out = np.empty(rows)
    out.fill(np.nan)
    if n - start < 3:
        return out
    top = ref_end if ref_end is not None else start + (n - start) // 2
    seg = r[:, start:max(start + 3, min(n, top))]
    ref_all = np.partition(seg, seg.shape[1] // 2, axis=1)[:, seg.shape[1] // 2].astype(np.float64)
    cols = np.arange(n)
    # (Thresholds in float32, as a float32 array compares with a Python float.)
    entered = r[:, start:] >= (0.7 * ref_all).astype(np.float32)[:, None]
    st = start + entered.argmax(axis=1)
    below = (r < (frac * ref_all).astype(np.float32)[:, None]) & (cols >= st[:, None])
    ok = (ref_all > 0) & entered.any(axis=1) & below.any(axis=1)
    k = below.argmax(axis=1)
    idx = ok.nonzero()[0]
    if idx.size == 0:
        return out
    lo = np.maximum(st[idx], k[idx] - 6 * guard)
    hi = np.maximum(lo + 1, k[idx] - guard)
    width = hi - lo
    if (width == width[0]).all():  # the usual case: one window width, one gather and one partition
        w = int(width[0])
        win = r[idx[:, None], lo[:, None] + np.arange(w)]
        thr = frac * np.partition(win, w // 2, axis=1)[:, w // 2].astype(np.float64)
    else:
        thr = np.array([frac * _med(r[i, a:b]) for i, a, b in zip(idx.tolist(), lo.tolist(), hi.tolist(), strict=True)])
    j0 = np.maximum(st[idx] + 1, k[idx] - 2 * guard)
    fall = (r[idx] < thr.astype(np.float32)[:, None]) & (cols >= j0[:, None])
    has = fall.any(axis=1)
    j = fall.argmax(axis=1)
    # The soil must follow the fall: the samples one to three windows past it are inside the profile
    # (its last half window is demodulated across the replicated border: the amplitude drops there
    # whatever the image shows, so a profile that ends on stripes would "end" them there) and carry no
    # stripes (their median stays under the threshold; stripes that resume were a dip, not the soil).
    has &= j + 3 * guard <= n - guard // 2
    sel = has.nonzero()[0]
    if sel.size:
        after = r[idx[sel][:, None], j[sel][:, None] + guard + np.arange(2 * guard)]
        has[sel] = np.partition(after, guard, axis=1)[:, guard] < thr[sel]
    a = r[idx, j - 1].astype(np.float64)
    b = r[idx, j].astype(np.float64)
    step_down = a != b
    f = np.where(step_down, (a - thr) / np.where(step_down, a - b, 1.0), 0.0)
    out[idx[has]] = ((j - 1) + f)[has]
    return out


# ------------------------------------------------------------------------------------- detection
def _gradients(gray: np.ndarray, s: WheelLegSettings) -> tuple[np.ndarray, np.ndarray]:
    """Blur and the Sobel gradients Canny uses (computed once for the whole threshold cascade)."""
    k = s.blur_kernel_px
    blur = cv2.GaussianBlur(gray, (k, k), 0) if k > 1 else gray
    dx = cv2.Sobel(blur, cv2.CV_16S, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    dy = cv2.Sobel(blur, cv2.CV_16S, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    return dx, dy


# The morphological merging and the contours run on a pooled edge map at half resolution: the close
# bridges gaps of a few pixels and the contours only propose candidates (the bands, their axes and the
# interface are measured on the full-resolution image afterwards). A pooled pixel is an edge when at
# least 2 of its 2x2 pixels are, and the close keeps its reach (half the iterations at twice the pixel
# size): of the pooling rules tried this is closest to pooling the full-resolution close (any-of-4
# fattens the blobs, and gravel then merges with the leg). The grey image itself is not downscaled:
# the stripes' period is a few pixels and would alias away, and Canny needs the stripes.
MERGE_POOL = 2
# The threshold cascade stops once the merged edges cover this much of the region: a faint leg (glare,
# dark) leaves the merged map sparse (a few %); clutter fills it, and lower thresholds add only clutter.
CLUTTER_FRACTION = 0.15


def _merge(grad: tuple[np.ndarray, np.ndarray], s: WheelLegSettings, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Canny (on the precomputed gradients: the same edges as cv2.Canny on the blurred image) and the
    morphological merging at 1 / MERGE_POOL resolution (see above)."""
    edges = cv2.Canny(grad[0], grad[1], s.canny_lower * scale, s.canny_upper * scale)
    k = MERGE_POOL
    h, w = edges.shape[0] // k, edges.shape[1] // k
    pooled = cv2.resize(edges[:h * k, :w * k], (w, h), interpolation=cv2.INTER_AREA)
    _, pooled = cv2.threshold(pooled, 255 * 1.5 / (k * k), 255, cv2.THRESH_BINARY)  # >= 2 edge pixels
    kern = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (s.morph_kernel_px, s.morph_kernel_px))
    merged = cv2.morphologyEx(pooled, cv2.MORPH_CLOSE, kern, iterations=max(1, round(s.morph_iterations / k)))
    return edges, merged


def _cut_hub(merged: np.ndarray, hub_px: tuple[float, float] | None, hub_cut_px: float | None,
             band_px: float) -> np.ndarray:
    """Separate the leg sides from the hub (they touch it after merging)."""
    out = merged.copy()
    if hub_px is not None and hub_cut_px:
        cv2.circle(out, (int(round(hub_px[0])), int(round(hub_px[1]))), int(round(hub_cut_px)), 0, -1)
        return out
    # No calibrated hub: remove fat blobs (the hub), whatever is wider than a whole leg.
    dist = cv2.distanceTransform(out, cv2.DIST_L2, 3)
    t = max(4.0, 2.2 * band_px)
    fat = (dist > t).astype(np.uint8)
    if fat.any():
        r = int(math.ceil(t)) + 3
        fat = cv2.dilate(fat, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
        out[fat > 0] = 0
    return out


def _blob_axis(cp: np.ndarray, scale: float, offset: np.ndarray, hub_px: tuple[float, float] | None,
               band_px: float, s: WheelLegSettings, down_rad: float | None = None,
               max_from_down_rad: float = math.pi) -> Side | None:
    """An elongated merged-edge blob (one leg side, or a whole leg whose sides merged) as an axis;
    None for a blob too small, not elongated, or (with `down_rad`) further than `max_from_down_rad`
    from straight down. `cp`: the contour in pooled pixels, full-resolution pixels = cp * scale +
    offset (the line fit, the rectangle and the area are equivariant: computed on cp). The cheap tests
    come first (the contour's area, its fitted line's angle)."""
    area = float(cv2.contourArea(cp)) * scale * scale
    if area < 0.5 * band_px * s.min_side_length_px:
        return None
    vx, vy, x0, y0 = cv2.fitLine(cp, cv2.DIST_L2, 0, 0.01, 0.01).ravel().tolist()
    u0, v0 = x0 * scale + float(offset[0]), y0 * scale + float(offset[1])
    # Oriented away from the hub (without one: down), on plain floats (most blobs stop at the angle).
    if (vx * (u0 - hub_px[0]) + vy * (v0 - hub_px[1]) < 0) if hub_px is not None else vy < 0:
        vx, vy = -vx, -vy
    theta = math.atan2(-vx, vy)
    if down_rad is not None and abs(_wrap(theta - down_rad)) > max_from_down_rad:
        return None
    d = np.array([vx, vy], np.float64)
    p0 = np.array([u0, v0], np.float64)
    _, (w, h), _ = cv2.minAreaRect(cp)
    long_, short = scale * max(w, h), scale * min(w, h)
    if long_ < s.min_side_length_px or short < 0.3 * band_px or short > 7.0 * band_px or long_ < 2.5 * short:
        return None
    c = cp.astype(np.float32) * scale + offset  # in full-resolution pixels
    ct, st = math.cos(theta), math.sin(theta)
    n = np.array([ct, st])
    rl = (c.reshape(-1, 2) - p0) @ np.array([[vx, ct], [vy, st]])  # columns d, n
    rho, lam = rl[:, 0], rl[:, 1]
    sd = Side(p0, d, n, (float(rho.min()), float(rho.max())), area, 0.0, c)
    sd.lat_edges = (float(lam.min()), float(lam.max()))
    return sd


def _may_hold_spoke_side(blob: Side, hub_px: tuple[float, float], separation_px: float, band_px: float) -> bool:
    """Whether a band inside the blob can be a leg side, i.e. run at half the side spacing from the
    calibrated hub (the filter applied to the bands after splitting), with room for the axis
    refinement's re-aiming (<= 8 deg about a point of the blob) and a band width of slack. Blobs that
    fail it (soil texture, rocks off the spokes) are skipped before any per-blob sampling."""
    rel = np.asarray(hub_px, np.float64) - blob.p0
    h = float(rel @ blob.n)
    lo, hi = blob.lat_edges
    a, b = h - hi - 0.5 * band_px, h - lo + 0.5 * band_px  # the hub's offsets from any band centre
    reach_px = abs(float(rel @ blob.d)) + blob.rho_range[1] - blob.rho_range[0]
    slack = 2.0 * band_px + math.tan(math.radians(8)) * reach_px
    return any(max(0.0, a - t, t - b) <= slack for t in (0.5 * separation_px, -0.5 * separation_px))


def _split_bands(gray: GrayImage, blob: Side, period_px: float, band_px: float,
                 s: WheelLegSettings) -> list[Side]:
    """The striped bands inside a blob, found on the image: runs of high stripe amplitude across it.

    Each band becomes a Side whose axis runs along the band's centre, with its edges (sub-pixel). The
    lateral profile reaches as far along the blob as the axis refinement's stretches, which are then
    read from it (no second sampling)."""
    lo, hi = blob.lat_edges
    lams = np.arange(lo - 0.5 * band_px, hi + 0.5 * band_px + 1e-6, LATERAL_STEP_PX)
    m, step = _odd_samples(period_px, SEARCH_STEP_PX)
    r0, r1 = blob.rho_range
    top0 = r0 + period_px
    top1 = r0 + max(3 * period_px, 0.6 * (r1 - r0))
    n_top = np.arange(top0, top1, step).size
    win = _refine_windows(blob, period_px)  # the same for every band of the blob (same rho range)
    rho_end = top1 if win is None else max(top1, win[1] + win[2] + 2 * step)
    mod = _modulation(_axis_profile(gray, blob, lams, top0, rho_end, step), period_px, step, m)
    top = mod[:, :n_top]
    lat = _row_means(top[:, m:-m] if n_top > 2 * m + 2 else top)
    if lat.size < 3:
        return []
    peak = float(lat.max())
    if peak < s.min_stripe_modulation:
        return []
    thr = 0.5 * peak
    # Runs of lat >= thr: [starts[q], ends[q]] inclusive.
    above = np.concatenate(([False], lat >= thr, [False]))
    flips = np.flatnonzero(above[1:] != above[:-1])
    out = []
    for i, j in zip(flips[0::2].tolist(), (flips[1::2] - 1).tolist(), strict=True):
        if i == 0 or j == lat.size - 1:  # the band runs off the sampled range: not measurable
            continue

        def cross(a: int, b: int) -> float:
            fa, fb = float(lat[a]), float(lat[b])
            f = (fa - thr) / (fa - fb) if fa != fb else 0.5
            return float(lams[a] + f * (lams[b] - lams[a]))

        e0, e1 = cross(i, i - 1), cross(j, j + 1)
        band_mod = float(_row_means(lat[None, i:j + 1])[0])
        if e1 - e0 >= max(2.0, 0.3 * band_px) and band_mod >= s.min_stripe_modulation:
            c = 0.5 * (e0 + e1)
            sd = Side(blob.p0 + c * blob.n, blob.d, blob.n, blob.rho_range,
                      (e1 - e0) * (blob.rho_range[1] - blob.rho_range[0]), band_mod, blob.contour)
            sd.lat_edges = (e0 - c, e1 - c)
            if win is None:
                out.append(sd)
                continue
            ra, rb, half = win
            rows = np.abs(lams - c) <= 1.2 * band_px + 1e-6
            cs = []
            for rc in (ra, rb):
                j0 = int(math.ceil((rc - half - top0) / step - 1e-9))
                nw = np.arange(rc - half, rc + half, step).size
                if j0 < 0 or j0 + nw > mod.shape[1]:
                    break
                w = mod[rows, j0:j0 + nw]
                cs.append(_band_edges(_row_means(w[:, m:-m] if nw > 2 * m + 2 else w), lams[rows] - c))
            if len(cs) < 2 or cs[0] is None or cs[1] is None:  # read off the blob's range: sample the band
                cs = _band_centres(gray, sd, (ra, rb), half, period_px, band_px)
            if _reaim(sd, ra, rb, cs[0], cs[1]):
                out.append(sd)
    return out


def _band_centres(gray: GrayImage, sd: Side, rho_cs: tuple[float, ...], half_len: float, period_px: float,
                  band_px: float) -> list[tuple[float, float] | None]:
    """Band centre and width (lambda) from short stretches of the band around each of rho_cs (sampled
    and demodulated together: the rows do not mix)."""
    m, step = _odd_samples(period_px, SEARCH_STEP_PX)
    lams = np.arange(-1.2 * band_px, 1.2 * band_px + 1e-6, 0.5)
    rhos = [np.arange(rc - half_len, rc + half_len, step) for rc in rho_cs]
    nl = lams.size
    if len({r.size for r in rhos}) == 1:
        rho = np.concatenate([np.broadcast_to(r, (nl, r.size)) for r in rhos])
        lam = np.tile(lams, len(rhos))
        pu, pv = _line_points(sd.p0[0] + lam * sd.n[0], sd.p0[1] + lam * sd.n[1], sd.d[0], sd.d[1], rho)
        mods = np.split(_modulation(_sample(gray, pu, pv), period_px, step, m), len(rhos))
    else:  # float rounding gave the stretches different lengths
        mods = [_modulation(_axis_profile(gray, sd, lams, r[0], r[-1] + 0.5 * step, step), period_px, step, m)
                for r in rhos]
    return [_band_edges(_row_means(mod[:, m:-m] if mod.shape[1] > 2 * m + 2 else mod), lams)
            for mod in mods]


def _band_edges(lat_a: np.ndarray, lams_a: np.ndarray) -> tuple[float, float] | None:
    # The walk on plain floats (lat is float32: 0.5 x a float32 is exact in float32, so the comparisons
    # are the same as on the array's elements).
    lat, lams = lat_a.tolist(), lams_a.tolist()
    k = int(np.argmax(lat_a))
    thr = 0.5 * lat[k]
    i0, i1 = k, k
    while i0 > 0 and lat[i0 - 1] >= thr:
        i0 -= 1
    while i1 < len(lat) - 1 and lat[i1 + 1] >= thr:
        i1 += 1
    if i0 == 0 or i1 == len(lat) - 1:
        return None

    def cross(a: int, b: int) -> float:
        fa, fb = lat[a], lat[b]
        f = (fa - thr) / (fa - fb) if fa != fb else 0.5
        return lams[a] + f * (lams[b] - lams[a])

    e0, e1 = cross(i0, i0 - 1), cross(i1, i1 + 1)
    return 0.5 * (e0 + e1), e1 - e0


def _refine_windows(sd: Side, period_px: float) -> tuple[float, float, float] | None:
    """Where the axis refinement measures the band centre: (rho_a, rho_b, half length), None for a side
    too short to refine."""
    r0, r1 = sd.rho_range
    length = r1 - r0
    if length < 6 * period_px:
        return None
    half = max(3 * period_px, 0.12 * length)
    return r0 + half + period_px, r0 + max(0.6 * length, 2 * half + 2 * period_px), half


def _refine_axis(gray: GrayImage, sd: Side, period_px: float, band_px: float) -> bool:
    """Re-aim the side's axis through the band centres measured at two places in its upper part (a
    contour merged with gravel or a neighbour tilts its fitted line by degrees)."""
    win = _refine_windows(sd, period_px)
    if win is None:
        return True
    ra, rb, half = win
    ca, cb = _band_centres(gray, sd, (ra, rb), half, period_px, band_px)
    return _reaim(sd, ra, rb, ca, cb)


def _reaim(sd: Side, ra: float, rb: float, ca: tuple[float, float] | None, cb: tuple[float, float] | None) -> bool:
    """The axis through the band centres (ca, cb: lambda and width at rho ra, rb); False if either is
    missing or the new axis turns by more than 8 deg."""
    if ca is None or cb is None:
        return False
    r0, r1 = sd.rho_range
    pa = sd.point(ra, ca[0])
    pb = sd.point(rb, cb[0])
    d = (pb - pa) / float(np.hypot(*(pb - pa)))
    if float(d @ sd.d) < math.cos(math.radians(8)):
        return False
    theta = math.atan2(-d[0], d[1])
    n = np.array([math.cos(theta), math.sin(theta)])
    shift = float((pa - sd.p0) @ sd.d)
    sd.p0, sd.d, sd.n = pa, d, n
    sd.rho_range = (r0 - shift, r1 - shift)
    w = 0.5 * (ca[1] + cb[1])
    sd.lat_edges = (-0.5 * w, 0.5 * w)
    return True


def detect(img: np.ndarray, period_px: float, band_px: float, hub_px: tuple[float, float] | None = None,
           hub_cut_px: float | None = None, separation_px: float | None = None,
           settings: WheelLegSettings = DEFAULT_SETTINGS, keep_images: bool = False,
           down_rad: float | None = None, max_from_down_rad: float = math.radians(42),
           roi: tuple[int, int, int, int] | None = None) -> Detection:
    """Find the leg sides and legs of one frame (grey or BGR). With `down_rad` (the image angle of
    straight down, i.e. the pitch), only blobs within `max_from_down_rad` (+5 deg) of it are analysed
    and the threshold cascade goes on until such a leg is found: a shadowed stance leg must not lose
    to a lit swing leg. `roi` (x0, y0, x1, y1): the edge stages run on that part of the image only."""
    if roi is not None and img.ndim == 3 and img.shape[2] in _GRAY_CODES:
        # Colour frame and a stance region: grey where it is used (FrameGray), the box a band wider.
        pad = int(math.ceil(band_px))
        h, w = img.shape[:2]
        box = (max(0, roi[0] - pad), max(0, roi[1] - pad), min(w, roi[2] + pad), min(h, roi[3] + pad))
        gray: GrayImage = FrameGray(img, box)
        x0, y0, x1, y1 = roi
        sub = gray.image[y0:y1, x0:x1]
    else:
        gray = to_gray(img)
        x0, y0, x1, y1 = roi if roi is not None else (0, 0, gray.shape[1], gray.shape[0])
        sub = gray[y0:y1, x0:x1]
    k = MERGE_POOL
    pool_offset = np.array([x0 + 0.5 * (k - 1), y0 + 0.5 * (k - 1)], np.float32)
    hub_pool = None if hub_px is None else ((hub_px[0] - pool_offset[0]) / k, (hub_px[1] - pool_offset[1]) / k)
    last: Detection | None = None
    min_points = math.sqrt(2.0) * settings.min_side_length_px / k  # in pooled pixels
    min_area = 0.5 * band_px * settings.min_side_length_px / (k * k)
    grad = _gradients(sub, settings)
    for scale in settings.threshold_cascade:
        edges, merged = _merge(grad, settings, scale)
        cut = _cut_hub(merged, hub_pool, None if hub_cut_px is None else hub_cut_px / k, band_px / k)
        pooled_contours, _ = cv2.findContours(cut, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        contours = []
        sides = []
        for cp in pooled_contours:
            if keep_images:
                contours.append(cp.astype(np.float32) * k + pool_offset)  # pooled pixel centres, full-res px
            # A blob whose long side reaches min_side_length_px has a closed 8-connected outline of at
            # least 2 x that / sqrt(2) points, and a leg side has an area of at least half a band width
            # times that: shorter or smaller contours (gravel, specks) cannot be leg sides.
            if len(cp) < min_points or cv2.contourArea(cp) < min_area:
                continue
            blob = _blob_axis(cp, k, pool_offset, hub_px, band_px, settings, down_rad,
                              max_from_down_rad + math.radians(5))
            if blob is None:
                continue
            if hub_px is not None and separation_px and not _may_hold_spoke_side(blob, hub_px, separation_px, band_px):
                continue
            sides.extend(_split_bands(gray, blob, period_px, band_px, settings))
        if hub_px is not None and separation_px:
            # A leg side's axis runs at half the side spacing from the hub (the legs are spokes).
            hub = np.asarray(hub_px)
            sides = [sd for sd in sides
                     if abs(abs(float((hub - sd.p0) @ sd.n)) - 0.5 * separation_px) <= 0.6 * band_px]
        sides = _join_collinear(sides, band_px)
        legs = _pair(sides, band_px, separation_px)
        if keep_images:
            merged = cv2.resize(merged, (merged.shape[1] * k, merged.shape[0] * k), interpolation=cv2.INTER_NEAREST)
        last = Detection(edges if keep_images else np.empty(0), merged if keep_images else np.empty(0),
                         contours, sides, legs, scale, gray)
        if legs and (down_rad is None or any(abs(_wrap(lg.angle_rad - down_rad)) <= max_from_down_rad
                                             for lg in legs)):
            return last
        if cv2.countNonZero(merged) > CLUTTER_FRACTION * merged.size:
            break  # lower thresholds would only add clutter (gravel, rocks), not a faint leg
    assert last is not None
    return last


SPOKE_COARSE_DEG = 1.0
SPOKE_FINE_DEG = 0.1
SPOKE_FINE_HALF_DEG = 1.2


def _row_medians(a: np.ndarray) -> np.ndarray:
    """np.median(a, axis=1) (the mean of the two middle values for an even count), by one partition."""
    n = a.shape[1]
    h = n // 2
    if n % 2:
        return np.partition(a, h, axis=1)[:, h]
    p = np.partition(a, h, axis=1)  # the lower middle value is the largest of the h below it
    return 0.5 * (p[:, :h].max(axis=1) + p[:, h])


def spoke_search(gray: GrayImage, hub_px: tuple[float, float], separation_px: float, band_px: float,
                 period_px: float, rho_px: tuple[float, float], down_rad: float, half_range_rad: float,
                 min_modulation: float) -> Leg | None:
    """The stance leg found from its stripes alone: the leg is a spoke of the calibrated hub, so its two
    bands run at +-separation/2 from the hub at some angle; the angle whose two band lines carry the
    strongest stripe modulation over rho_px (a stretch that stays visible at any sinkage) wins.
    Gravel, rocks and shadow edges cannot merge into this: it never looks at contours."""
    m, step = _odd_samples(period_px, SEARCH_STEP_PX)
    hub = np.asarray(hub_px, np.float64)
    rho = np.arange(rho_px[0], rho_px[1], step)

    band_lines = np.array([-0.5 * separation_px, 0.5 * separation_px])

    def scores(thetas: np.ndarray) -> np.ndarray:
        # Both band lines of every angle in one sampling and one demodulation (rows: line, angle).
        c, s_ = np.tile(np.cos(thetas), 2), np.tile(np.sin(thetas), 2)
        lr = np.repeat(band_lines, thetas.size)
        r = rho.astype(np.float32)[None, :]
        pu = (hub[0] + lr * c).astype(np.float32)[:, None] - r * s_.astype(np.float32)[:, None]
        pv = (hub[1] + lr * s_).astype(np.float32)[:, None] + r * c.astype(np.float32)[:, None]
        mod = _modulation(_sample(gray, pu, pv), period_px, step, m)
        med = _row_medians(mod[:, m:-m])
        return np.minimum(med[:thetas.size], med[thetas.size:])

    # Coarse angles every degree, then +-1.2 deg around the chosen peak every 0.1 deg, sub-step by a
    # parabola. (Two legs can stand almost symmetric about straight down: a coarser grid picks the
    # wrong one of them.)
    coarse = down_rad + np.arange(-half_range_rad, half_range_rad + 1e-9, math.radians(SPOKE_COARSE_DEG))
    sc = scores(coarse)
    best = float(sc.max())
    if best < min_modulation:
        return None
    # Two legs can both be near +-alpha/2: of the clear peaks, the one nearest to straight down.
    thr = max(min_modulation, 0.6 * best)
    peaks = [i for i in range(sc.size) if sc[i] >= thr and (i == 0 or sc[i] >= sc[i - 1])
             and (i == sc.size - 1 or sc[i] >= sc[i + 1])]
    # Two legs almost symmetric about straight down: their coarse angles differ in distance to down by
    # less than the grid step can tell, so every peak within a step of the nearest one is refined and
    # the refined angle nearest to down wins.
    dist = [abs(float(coarse[i]) - down_rad) for i in peaks]
    near = [i for i, dd in zip(peaks, dist, strict=True) if dd <= min(dist) + math.radians(1.5 * SPOKE_COARSE_DEG)]
    fine_step = SPOKE_FINE_DEG
    best_fit: tuple[float, float, float] | None = None  # (distance to down, theta, score)
    for k in near:
        fine = coarse[k] + np.radians(np.arange(-SPOKE_FINE_HALF_DEG, SPOKE_FINE_HALF_DEG + 0.01, fine_step))
        sf = scores(fine)
        j = int(np.argmax(sf))
        th = float(fine[j])
        if 0 < j < sf.size - 1:
            den = sf[j - 1] - 2 * sf[j] + sf[j + 1]
            if den < 0:
                th += 0.5 * (sf[j - 1] - sf[j + 1]) / den * math.radians(fine_step)
        if best_fit is None or abs(th - down_rad) < best_fit[0]:
            best_fit = (abs(th - down_rad), th, float(sf[j]))
    assert best_fit is not None
    _, theta, score = best_fit
    d = np.array([-math.sin(theta), math.cos(theta)])
    n = np.array([math.cos(theta), math.sin(theta)])
    sides = []
    for lam in (-0.5 * separation_px, 0.5 * separation_px):
        sd = Side(hub + lam * n, d.copy(), n.copy(), (rho_px[0], rho_px[1]), band_px * (rho_px[1] - rho_px[0]),
                  score, np.empty((0, 1, 2), np.float32))
        sd.lat_edges = (-0.5 * band_px, 0.5 * band_px)
        if _refine_axis(gray, sd, period_px, band_px):
            sides.append(sd)
    return Leg(sides) if sides else None


def _join_collinear(sides: list[Side], band_px: float) -> list[Side]:
    """Pieces of one band (merging can pinch a band into several contours) become one side."""
    out: list[Side] = []
    for sd in sorted(sides, key=lambda x: -x.area_px):
        for big in out:
            if abs(_wrap(big.angle_rad - sd.angle_rad)) > math.radians(3):
                continue
            off = sd.p0 - big.p0
            if abs(float(off @ big.n)) > 0.5 * band_px:
                continue
            t = float(off @ big.d)
            big.rho_range = (min(big.rho_range[0], sd.rho_range[0] + t), max(big.rho_range[1], sd.rho_range[1] + t))
            big.area_px += sd.area_px
            big.contour = np.concatenate([big.contour, sd.contour])
            break
        else:
            out.append(sd)
    return out


def _pair(sides: list[Side], band_px: float, separation_px: float | None) -> list[Leg]:
    """Group sides into legs: parallel (< 4 deg), laterally at the leg's side spacing, overlapping."""
    order = sorted(range(len(sides)), key=lambda i: -sides[i].area_px)
    used: set[int] = set()
    legs = []
    lo, hi = (0.7 * separation_px, 1.3 * separation_px) if separation_px else (1.0 * band_px, 6.0 * band_px)
    for i in order:
        if i in used:
            continue
        a = sides[i]
        best, best_cost = None, math.inf
        for j in order:
            if j == i or j in used:
                continue
            b = sides[j]
            dang = abs(_wrap(a.angle_rad - b.angle_rad))
            if dang > math.radians(4):
                continue
            off = b.p0 - a.p0
            lat = abs(float(off @ a.n))
            if not lo <= lat <= hi:
                continue
            rb = (b.rho_range[0] + float(off @ a.d), b.rho_range[1] + float(off @ a.d))
            overlap = min(a.rho_range[1], rb[1]) - max(a.rho_range[0], rb[0])
            if overlap < 0.3 * min(a.rho_range[1] - a.rho_range[0], rb[1] - rb[0]):
                continue
            cost = dang * 50 + abs(lat - (separation_px or lat))
            if cost < best_cost:
                best, best_cost = j, cost
        used.add(i)
        if best is not None:
            used.add(best)
            legs.append(Leg([a, sides[best]]))
        else:
            legs.append(Leg([a]))
    return legs


# ---------------------------------------------------------------------------- interface per side
def _line_fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares line y = a x + b, (a, b) as np.polyfit(x, y, 1) gives them (closed form: a few points)."""
    xm, ym = float(x.sum()) / x.size, float(y.sum()) / y.size
    dx = x - xm
    a = float(dx @ (y - ym)) / float(dx @ dx)
    return a, ym - a * xm


def locate_side(gray: GrayImage, side: Side, period_px: float, band_px: float, reach_px: float,
                settings: WheelLegSettings = DEFAULT_SETTINGS) -> bool:
    """Band edges, stripe end at the band centre, and the lowest visible band point (sub-pixel).

    reach_px: how far past the contour's end to look for the end of the stripes."""
    m, step = _odd_samples(period_px)
    r0, r1 = side.rho_range
    top0 = r0 + period_px
    e_lo, e_hi = side.lat_edges
    if e_hi - e_lo < 2.0:
        return False
    # Stripe ends along lines inside the band.
    margin = min(1.0, 0.2 * (e_hi - e_lo))
    nl = 7
    lines = e_lo + margin + np.arange(nl) * ((e_hi - e_lo - 2 * margin) / (nl - 1))
    prof = _axis_profile(gray, side, lines, top0, r1 + reach_px, step)
    ref_end = int((r1 - top0) / step) if reach_px > (r1 - r0) else None
    mod = _modulation(prof, period_px, step, m)
    xs = _falling_crossings(mod, m, settings.end_fraction, m, ref_end)
    found = ~np.isnan(xs)
    if found.sum() < 3:
        return False
    lam_a, rho_a = lines[found], top0 + xs[found] * step
    ka, kb = _line_fit(lam_a, rho_a)
    res = rho_a - (ka * lam_a + kb)
    keep = np.abs(res) <= max(1.0, 2.5 * _med(np.abs(res)) + 0.3)
    if keep.sum() >= 3 and not keep.all():
        ka, kb = _line_fit(lam_a[keep], rho_a[keep])
        res = rho_a[keep] - (ka * lam_a[keep] + kb)
    side.fit_rms_px = math.sqrt(float(res @ res) / res.size)
    mid = 0.5 * (e_lo + e_hi)
    side.end_rho = ka * mid + kb
    side.visible_area_px = max(0.0, side.end_rho - r0) * (e_hi - e_lo)
    # The band's lowest visible point: the end line at the band edge that lies lower in the image.
    u0, v0 = float(side.p0[0]), float(side.p0[1])
    du, dv, nu, nv = float(side.d[0]), float(side.d[1]), float(side.n[0]), float(side.n[1])
    pts = [(u0 + (ka * e + kb) * du + e * nu, v0 + (ka * e + kb) * dv + e * nv) for e in (e_lo, e_hi)]
    side.interface_px = max(pts, key=lambda p: p[1])
    return True


# -------------------------------------------------------------------------------- calibration
@dataclass
class Pose:
    image_angle_deg: float
    leg_angle_deg: float  # as given (--leg-angles) or = the image angle
    y0_px: float  # row of the leg's centreline end at zero occlusion
    end_px: tuple[float, float]
    source: str


@dataclass
class WheelLegCalibration:
    """Fields of a wheel-leg calibration file (JSON); see the module docstring and README.md."""

    method: str
    image_size_px: tuple[int, int]
    mm_per_px: float
    stripe_period_px: float
    band_width_px: float
    side_separation_px: float | None  # between the two bands' centre lines
    hub_px: tuple[float, float] | None
    end_radius_px: float | None  # hub to the centreline end
    hub_cut_px: float | None  # radius cleared around the hub before the contours
    fit_rms_px: float | None
    angle_offset_deg: float  # given leg angle - image angle
    poses: list[Pose]
    settings: WheelLegSettings = DEFAULT_SETTINGS
    leg_spacing_deg: float | None = None  # angle between neighbouring legs (360 / number of legs)

    def stance_roi(self, pitch_rad: float) -> tuple[int, int, int, int] | None:
        """Bounding box (x0, y0, x1, y1) of the sector the stance leg can occupy: from the hub cut to a
        band width past the leg end, within max_from_down_rad of down, widened by the leg's half width
        and a band (the edge stages need the leg's blob, not the soil around it: the interface is
        sampled on the whole frame)."""
        if self.hub_px is None or self.end_radius_px is None:
            return None
        w, h = self.image_size_px
        band = self.band_width_px
        margin = 0.5 * (self.side_separation_px or 2 * band) + 1.5 * band
        r_in = max(0.0, (self.hub_cut_px or 0.0) - band)
        r_out = self.end_radius_px + band
        half = self.max_from_down_rad
        a = [pitch_rad - half + 2 * half * i / 8 for i in range(9)]
        us = [self.hub_px[0] - r * math.sin(t) for r in (r_in, r_out) for t in a]
        vs = [self.hub_px[1] + r * math.cos(t) for r in (r_in, r_out) for t in a]
        x0, x1 = int(max(0, min(us) - margin)), int(min(w, max(us) + margin + 1))
        y0, y1 = int(max(0, min(vs) - margin)), int(min(h, max(vs) + margin + 1))
        return (x0, y0, x1, y1) if x1 - x0 > 16 and y1 - y0 > 16 else None

    @property
    def max_from_down_rad(self) -> float:
        """How far from straight down the stance leg can be: half the leg spacing and a margin."""
        return math.radians((self.leg_spacing_deg or 84.0) / 2 + 6.0)

    def y0_px(self, image_angle_rad: float) -> tuple[float, float]:
        """(y0, distance in degrees to the nearest calibrated pose)."""
        dist = min(abs(math.degrees(_wrap(image_angle_rad - math.radians(p.image_angle_deg)))) for p in self.poses)
        if self.hub_px is not None and self.end_radius_px is not None:
            return self.hub_px[1] + self.end_radius_px * math.cos(image_angle_rad), dist
        p = min(self.poses, key=lambda q: abs(_wrap(image_angle_rad - math.radians(q.image_angle_deg))))
        return p.y0_px, dist

    def to_json(self) -> dict[str, Any]:
        d = {"kind": "wheelleg", "method": self.method, "image_size_px": list(self.image_size_px),
             "mm_per_px": self.mm_per_px, "stripe_period_px": self.stripe_period_px,
             "band_width_px": self.band_width_px, "side_separation_px": self.side_separation_px,
             "hub_px": list(self.hub_px) if self.hub_px else None, "end_radius_px": self.end_radius_px,
             "hub_cut_px": self.hub_cut_px, "fit_rms_px": self.fit_rms_px,
             "angle_offset_deg": self.angle_offset_deg, "leg_spacing_deg": self.leg_spacing_deg,
             "poses": [asdict(p) for p in self.poses],
             "settings": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self.settings).items()}}
        return d

    @classmethod
    def from_json(cls, doc: dict[str, Any], where: str = "calibration") -> WheelLegCalibration:
        doc = C.check(doc, where)
        if doc["kind"] != "wheelleg":
            raise C.CalibrationError(f"{where}: a {doc['kind']} calibration, not a wheel-leg one")
        try:
            poses = [Pose(float(p["image_angle_deg"]), float(p["leg_angle_deg"]), float(p["y0_px"]),
                          (float(p["end_px"][0]), float(p["end_px"][1])), str(p.get("source", "")))
                     for p in doc["poses"]]
        except (KeyError, TypeError, ValueError, IndexError) as e:
            raise C.CalibrationError(f"{where}: bad poses: {e}") from None
        if not poses:
            raise C.CalibrationError(f"{where}: no poses")
        st = doc.get("settings") or {}
        try:
            settings = WheelLegSettings(**{k: tuple(v) if isinstance(v, list) else v for k, v in st.items()})
        except TypeError as e:
            raise C.CalibrationError(f"{where}: bad settings: {e}") from None
        hub = doc.get("hub_px")

        def opt(name: str) -> float | None:
            return None if doc.get(name) is None else C.require(doc, name, where, positive=True)

        return cls(doc["method"], tuple(doc["image_size_px"]), C.require(doc, "mm_per_px", where, True),
                   C.require(doc, "stripe_period_px", where, True), C.require(doc, "band_width_px", where, True),
                   opt("side_separation_px"), (float(hub[0]), float(hub[1])) if hub else None,
                   opt("end_radius_px"), opt("hub_cut_px"),
                   None if doc.get("fit_rms_px") is None else float(doc["fit_rms_px"]),
                   float(doc.get("angle_offset_deg", 0.0)), poses, settings,
                   None if doc.get("leg_spacing_deg") is None else C.require(doc, "leg_spacing_deg", where, True))


class CalibrationFailed(ValueError):
    pass


def _estimate_period(gray: np.ndarray, side: Side) -> tuple[float, float]:
    """Stripe period along a side: the strongest frequency of the whole visible profile (0.02 px steps)."""
    r0, r1 = side.rho_range
    prof = _axis_profile(gray, side, np.array([0.0]), r0 + 2, r1 - 2, 0.25)[0].astype(np.float64)
    if prof.size < 32:
        return 0.0, 0.0
    prof = (prof - prof.mean()) * np.hanning(prof.size)

    n = 1 << int(math.ceil(math.log2(prof.size * 16)))  # zero-padded FFT: 1/16-bin frequency steps
    spec = np.abs(np.fft.rfft(prof, n))
    freq = np.fft.rfftfreq(n, d=0.25)  # cycles per px
    ok = (freq >= 1 / 16.0) & (freq <= 1 / 2.5)
    if not ok.any():
        return 0.0, 0.0
    k = int(np.nonzero(ok)[0][np.argmax(spec[ok])])
    f = freq[k]
    if 0 < k < spec.size - 1:
        den = spec[k - 1] - 2 * spec[k] + spec[k + 1]
        if den < 0:
            f += 0.5 * (spec[k - 1] - spec[k + 1]) / den * (freq[1] - freq[0])
    best = (float(1.0 / f), 1.0)
    return best[0], stripe_modulation(gray, side, best[0]) if best[0] else 0.0


def _leg_end(gray: np.ndarray, leg: Leg, period: float, band: float) -> tuple[np.ndarray, float] | None:
    """Centreline end point of an unoccluded leg and the angle of its axis."""
    ends = []
    for sd in leg.sides:
        if not locate_side(gray, sd, period, band, reach_px=4 * band):
            return None
        assert sd.end_rho is not None
        mid = 0.5 * (sd.lat_edges[0] + sd.lat_edges[1])
        ends.append(sd.point(sd.end_rho, mid))
    end = np.mean(ends, axis=0)
    if len(leg.sides) == 2:
        # The stripes' own end depends on the phase of the last, partial stripe; the leg's plain
        # middle strip ends in a clean step at the leg end: take that when it has contrast.
        a, b = leg.sides
        c = 0.5 * (a.p0 + b.p0)
        d = a.d + b.d
        d /= float(np.hypot(*d))
        widths = (a.lat_edges[1] - a.lat_edges[0]) + (b.lat_edges[1] - b.lat_edges[0])
        gap = abs(float((b.p0 - a.p0) @ a.n)) - 0.5 * widths
        rho0 = float((end - c) @ d)
        if gap >= 3.0:
            n = np.array([-d[1], d[0]])
            lams = np.linspace(-0.25 * gap, 0.25 * gap, 5)
            rho = np.arange(rho0 - 3 * period, rho0 + 3 * period, 0.25)
            pu = c[0] + rho[None, :] * d[0] + lams[:, None] * n[0]
            pv = c[1] + rho[None, :] * d[1] + lams[:, None] * n[1]
            prof = _sample(gray, pu, pv).mean(axis=0)
            prof = np.convolve(prof, np.ones(3) / 3, mode="same")
            g = np.gradient(prof)
            g[:2] = g[-2:] = 0
            k = int(np.argmax(np.abs(g)))
            noise = float(np.median(np.abs(g))) + 1e-6
            if abs(g[k]) > 8 * noise and 0 < k < g.size - 1:
                y0_, y1_, y2_ = abs(g[k - 1]), abs(g[k]), abs(g[k + 1])
                den = y0_ - 2 * y1_ + y2_
                off = 0.5 * (y0_ - y2_) / den if den != 0 else 0.0
                end = c + (rho[k] + 0.25 * off) * d
    return end, leg.angle_rad


def calibrate(images: list[tuple[str, np.ndarray]], method: str, mm_per_px: float,
              leg_angles_deg: list[float] | None = None, settings: WheelLegSettings = DEFAULT_SETTINGS
              ) -> WheelLegCalibration:
    """Zero-occlusion calibration from soil-free (or zero-sinkage) frames; see the module docstring."""
    if method not in METHODS:
        raise CalibrationFailed(f"method must be one of {METHODS}, not {method!r}")
    if not mm_per_px > 0:
        raise CalibrationFailed("mm_per_px must be > 0")
    if not images:
        raise CalibrationFailed("no images")
    if leg_angles_deg is not None and len(leg_angles_deg) != len(images):
        raise CalibrationFailed(f"{len(leg_angles_deg)} leg angles for {len(images)} images")
    size = None
    band0 = BAND_MM / mm_per_px
    period0 = 2 * STRIPE_MM / mm_per_px
    periods, bands, seps = [], [], []
    found: list[tuple[str, Detection, int]] = []
    for idx, (name, img) in enumerate(images):
        why = check_frame(img, size)
        if why:
            raise CalibrationFailed(f"{name}: {why}")
        h, w = img.shape[:2]
        size = size or (w, h)
        det = detect(img, period0, band0, settings=settings)
        if not det.sides:
            raise CalibrationFailed(f"{name}: {R.NO_LEG}")
        for sd in sorted(det.sides, key=lambda x: -x.area_px)[:6]:
            p, v = _estimate_period(det.gray, sd)
            if v >= settings.min_stripe_modulation:
                periods.append(p)
        found.append((name, det, idx))
    if not periods:
        raise CalibrationFailed("no striped leg side found in any image")
    period = float(np.median(periods))
    # Second pass with the measured period: the hub, where the legs' centre lines meet.
    lines = []
    for _name, _det, idx in found:
        det = detect(images[idx][1], period, band0, settings=settings)
        for leg in det.legs:
            if len(leg.sides) == 2:
                lines.append((0.5 * (leg.sides[0].p0 + leg.sides[1].p0), leg.sides[0].d))
    hub_guess = _intersect(lines)
    # Third pass, sides oriented away from the hub: band widths, side spacing, poses.
    legs_all: list[tuple[str, int, Detection, Leg]] = []
    for name, _det, idx in found:
        det = detect(images[idx][1], period, band0, hub_px=hub_guess, settings=settings)
        for leg in det.legs:
            for sd in leg.sides:
                bands.append(sd.lat_edges[1] - sd.lat_edges[0])
            if len(leg.sides) == 2:
                seps.append(abs(float((leg.sides[1].p0 - leg.sides[0].p0) @ leg.sides[0].n)))
            legs_all.append((name, idx, det, leg))
    if not bands:
        raise CalibrationFailed("no leg side could be measured")
    band = float(np.median(bands))
    sep = float(np.median(seps)) if seps else None
    poses: list[Pose] = []
    offsets = []
    for name, idx, det, leg in legs_all:
        if len(leg.sides) != 2:
            continue
        e = _leg_end(det.gray, leg, period, band)
        if e is None:
            continue
        end, ang = e
        h, w = images[idx][1].shape[:2]
        edge_gap = 2 * band
        if not (edge_gap <= end[0] <= w - 1 - edge_gap and edge_gap <= end[1] <= h - 1 - edge_gap):
            continue  # the leg runs out of the image: its end is not seen
        # The image's stance leg (nearest to straight down) is the pose a given leg angle labels.
        stance = max(det.legs, key=lambda lg: math.cos(lg.angle_rad)) is leg
        given = math.degrees(ang)
        if leg_angles_deg is not None:
            if not stance:
                continue
            given = float(leg_angles_deg[idx])
            offsets.append(given - math.degrees(ang))
        poses.append(Pose(round(math.degrees(ang), 4), round(given, 4), round(float(end[1]), 3),
                          (round(float(end[0]), 3), round(float(end[1]), 3)), name))
    if not poses:
        raise CalibrationFailed("no leg with both sides and a visible end in any image")
    hub, radius, rms = _fit_hub(poses)
    cut = None
    if hub is not None:
        # Clear the hub up to where the sides start once the hub blob is removed (the nearest contour
        # point of the sides), so that merged hub edges cannot join the legs into one contour.
        starts = [float(np.min(np.hypot(*(sd.contour.reshape(-1, 2) - np.asarray(hub)).T)))
                  for _, _, _, leg in legs_all for sd in leg.sides]
        if starts and radius:
            cut = min(float(np.median(starts)) + 2.0, 0.45 * radius)
    offset = float(np.mean(offsets)) if offsets else 0.0
    gaps = []
    for _n, _i, det, _leg in legs_all:
        angs = sorted(math.degrees(lg.angle_rad) % 360 for lg in det.legs)
        gaps += [b - a for a, b in zip(angs, angs[1:], strict=False) if b - a > 20]
    spacing = None
    if gaps:
        g0 = min(gaps)
        spacing = round(float(np.median([g for g in gaps if g < 1.5 * g0])), 3)
    assert size is not None
    return WheelLegCalibration(method, size, float(mm_per_px), round(period, 4), round(band, 3),
                               round(sep, 3) if sep else None, hub, radius, cut, rms, round(offset, 4), poses,
                               settings, spacing)


def _intersect(lines: list[tuple[np.ndarray, np.ndarray]]) -> tuple[float, float] | None:
    """Least-squares meeting point of lines (point, unit direction); None if they are near parallel."""
    if len(lines) < 2:
        return None
    a = np.zeros((2, 2))
    b = np.zeros(2)
    for p, d in lines:
        m = np.eye(2) - np.outer(d, d)
        a += m
        b += m @ p
    if np.linalg.cond(a) > 1e6:
        return None
    x = np.linalg.solve(a, b)
    return float(x[0]), float(x[1])


def _fit_hub(poses: list[Pose]) -> tuple[tuple[float, float] | None, float | None, float | None]:
    """Least-squares hub (u0, v0) and end radius rho: u = u0 - rho sin(theta), v = v0 + rho cos(theta)."""
    angs = [math.radians(p.image_angle_deg) for p in poses]
    if len(poses) < 2 or max(angs) - min(angs) < math.radians(10):
        return None, None, None
    a, b = [], []
    for p, t in zip(poses, angs, strict=True):
        a.append([1.0, 0.0, -math.sin(t)])
        b.append(p.end_px[0])
        a.append([0.0, 1.0, math.cos(t)])
        b.append(p.end_px[1])
    am, bm = np.array(a), np.array(b)
    n = len(poses)
    best_keep = np.ones(n, bool)
    best_count = -1
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)][:4000]
    for i, j in pairs:  # RANSAC over pose pairs: ends within 2 px of the model are inliers
        if abs(angs[i] - angs[j]) < math.radians(10):
            continue
        rows = [2 * i, 2 * i + 1, 2 * j, 2 * j + 1]
        x, *_ = np.linalg.lstsq(am[rows], bm[rows], rcond=None)
        r = bm - am @ x
        inl = np.hypot(r[0::2], r[1::2]) <= 2.0
        if inl.sum() > best_count:
            best_count, best_keep = int(inl.sum()), inl
    keep = np.repeat(best_keep, 2)
    x, *_ = np.linalg.lstsq(am[keep], bm[keep], rcond=None)
    res = bm - am @ x
    for k, p in enumerate(poses):
        p.source = p.source if best_keep[k] else p.source + " (outlier)"
    rms = float(np.sqrt(np.mean(res[keep] ** 2)))
    return (round(float(x[0]), 3), round(float(x[1]), 3)), round(float(x[2]), 3), round(rms, 4)


def load_calibration(path: str | Path) -> WheelLegCalibration:
    return WheelLegCalibration.from_json(C.load(path), str(path))


# -------------------------------------------------------------------------------- measurement
# Two legs almost equally near straight down: which one the wheel stands on (the one the image's
# interface belongs to) is decided by the body pitch, and the STATE pitch is off by up to ~0.7 deg in
# the simulated runs (flat-loose-ssc3, slope-ssc3), which moves the two legs' distances to down by twice
# that in opposite directions. Within this margin the leg may be the wrong one (the two legs' interfaces
# differ by mm): the result keeps its value, with a quality under the fusion's threshold.
STANCE_TIE_DEG = 1.5
TIED_STANCE_QUALITY = 0.4


def _stance_tie_deg(from_down_rad: float, leg_spacing_deg: float | None) -> float | None:
    """How much nearer to straight down the leg at `from_down_rad` is than its nearest neighbour (the legs
    are leg_spacing_deg apart), in degrees; None without a calibrated spacing."""
    if not leg_spacing_deg:
        return None
    a = abs(math.degrees(_wrap(from_down_rad)))
    return min(abs(math.degrees(_wrap(from_down_rad + math.radians(k * leg_spacing_deg)))) for k in (-1, 1)) - a


# The two sides' interface rows: both lie on the soil surface where it crosses the leg's outer edges, so
# they differ by the leg's width (horizontally: / cos of its angle) times the surface's slope in the
# image. Up to SURFACE_SLOPE_DEG (terrain, body pitch, rut and bulge) and a pixel each for the fits;
# more than that and one of the stripe ends is not the soil (a dip, a piece of another leg), and which
# one cannot be told: the result gets a quality under the fusion's threshold.
SURFACE_SLOPE_DEG = 25.0
DISAGREEING_SIDES_QUALITY = 0.4


def _max_side_row_gap_px(cal: WheelLegCalibration, from_down_rad: float) -> float:
    width = (cal.side_separation_px or 2 * cal.band_width_px) + cal.band_width_px
    return width / max(0.5, math.cos(from_down_rad)) * math.tan(math.radians(SURFACE_SLOPE_DEG)) + 2.0


def measure(img: np.ndarray | None, cal: WheelLegCalibration | None, leg_angle_deg: float | None = None,
            pitch_rad: float = 0.0, method: str | None = None, debug: dict[str, np.ndarray] | None = None
            ) -> R.VisionResult:
    """Sinkage of the stance leg in one frame. `leg_angle_deg` (the calibration's leg angle) picks
    y0; without it the leg's own image angle does. `debug`, if a dict, receives the debug pictures."""
    meth = method or (cal.method if cal else "vbds")
    if cal is None:
        return R.VisionResult.refuse(meth, R.NO_CALIBRATION)
    if meth not in METHODS:
        return R.VisionResult.refuse(meth, R.BAD_CALIBRATION, f"method {meth!r} is not a wheel-leg method")
    why = check_frame(img, cal.image_size_px)
    if why:
        return R.VisionResult.refuse(meth, why)
    assert img is not None
    if not math.isfinite(pitch_rad) or abs(pitch_rad) > math.radians(60):
        return R.VisionResult.refuse(meth, "bad pitch", f"{pitch_rad!r} rad")
    det = detect(img, cal.stripe_period_px, cal.band_width_px, cal.hub_px, cal.hub_cut_px,
                 cal.side_separation_px, cal.settings, keep_images=debug is not None, down_rad=pitch_rad,
                 max_from_down_rad=cal.max_from_down_rad, roi=cal.stance_roi(pitch_rad))
    if debug is not None:
        _debug_pictures(debug, img, det, None)
    # Stance leg: nearest to straight down in the world (image angle less the pitch).
    down = [lg for lg in det.legs if abs(_wrap(lg.angle_rad - pitch_rad)) <= cal.max_from_down_rad]
    leg = min(down, key=lambda lg: abs(_wrap(lg.angle_rad - pitch_rad))) if down else None
    source = "contours"
    reach = 4 * cal.band_width_px
    ambiguous = leg is None or len(leg.sides) < 2 or abs(_wrap(leg.angle_rad - pitch_rad)) > (
        cal.max_from_down_rad - math.radians(14))
    if ambiguous and cal.hub_px and cal.side_separation_px and cal.end_radius_px:
        # The contours gave no two-sided stance leg (gravel or a rock merged with it, a shadow hid
        # an edge): find it from its stripes as a spoke of the calibrated hub.
        r0 = (cal.hub_cut_px or 0.2 * cal.end_radius_px) + 2 * cal.stripe_period_px
        r1 = max(r0 + 8 * cal.stripe_period_px, 0.55 * cal.end_radius_px)
        spoke = spoke_search(det.gray, cal.hub_px, cal.side_separation_px, cal.band_width_px, cal.stripe_period_px,
                             (r0, r1), pitch_rad, cal.max_from_down_rad, cal.settings.min_stripe_modulation)
        if spoke is not None and (leg is None or len(leg.sides) < 2 or abs(_wrap(spoke.angle_rad - pitch_rad))
                                  < abs(_wrap(leg.angle_rad - pitch_rad))):
            leg, source = spoke, "spoke search"
            reach = cal.end_radius_px - r1 + 4 * cal.band_width_px
    if leg is None:
        return R.VisionResult.refuse(meth, R.NO_LEG, "no leg points down" if det.legs else None)
    located = [sd for sd in leg.sides if _locate_to_leg_end(det.gray, sd, cal, reach)]
    if not located:
        return R.VisionResult.refuse(meth, R.NO_LEG, "stripe end not found")
    # [WL] contour selection: the two largest sides (VBDS) or the largest (VBSS); one when the second
    # is under the minimum area. Areas are the visible striped areas, up to the interface.
    located.sort(key=lambda sd: -sd.visible_area_px)
    if meth == "vbss" or (len(located) == 2 and located[1].visible_area_px
                          < cal.settings.min_second_area_frac * located[0].visible_area_px):
        located = located[:1]
    rows = [sd.interface_px[1] for sd in located if sd.interface_px is not None]
    row = sum(rows) / len(rows)
    img_angle = leg.angle_rad
    if leg_angle_deg is not None:
        img_angle = math.radians(leg_angle_deg - cal.angle_offset_deg)
    y0, pose_dist = cal.y0_px(img_angle)
    raw = (y0 - row) / math.cos(pitch_rad) * cal.mm_per_px
    # Quality: stripe evidence, straightness of the interface fit, both sides, nearness of a pose.
    mod = min(sd.modulation for sd in located)
    q = min(1.0, mod / 0.35) * math.exp(-max(sd.fit_rms_px for sd in located) / 1.5)
    if len(located) == 1:
        q *= 0.8
    if cal.hub_px is None and pose_dist > 2.0:
        q *= max(0.2, 1.0 - pose_dist / 20.0)
    tie = _stance_tie_deg(leg.angle_rad - pitch_rad, cal.leg_spacing_deg)
    if tie is not None and tie < STANCE_TIE_DEG:
        q = min(q, TIED_STANCE_QUALITY)
    disagree = len(rows) == 2 and abs(rows[0] - rows[1]) > _max_side_row_gap_px(cal, leg.angle_rad - pitch_rad)
    if disagree:
        q = min(q, DISAGREEING_SIDES_QUALITY)
    if debug is not None:
        _debug_pictures(debug, img, det, (leg, located, y0, row))
    extra = {"rows_px": [round(r, 3) for r in rows], "y0_px": round(y0, 3),
             "image_angle_deg": round(math.degrees(leg.angle_rad), 3), "sides": len(located),
             "raw_sinkage_mm": round(raw, 3), "canny_scale": det.threshold_scale, "leg_from": source}
    if tie is not None and tie < STANCE_TIE_DEG:
        extra["stance_tie_deg"] = round(tie, 3)
    if disagree:
        extra["sides_disagree"] = True
    return R.VisionResult(meth, max(0.0, raw), round(q, 3), None, extra=extra)


def _locate_to_leg_end(gray: GrayImage, sd: Side, cal: WheelLegCalibration, reach_px: float) -> bool:
    """locate_side past the side's contour by reach_px, and when no stripe end is found there, on to the
    calibrated leg end: merging can break a side's blob into pieces (its stripes' edges are sparse when
    they line up with the pixel grid), and the stripes go on past the piece that became the side."""
    if locate_side(gray, sd, cal.stripe_period_px, cal.band_width_px, reach_px, cal.settings):
        return True
    if cal.hub_px is None or cal.end_radius_px is None:
        return False
    rho_end = float((np.asarray(cal.hub_px) - sd.p0) @ sd.d) + cal.end_radius_px
    far = rho_end + 4 * cal.band_width_px - sd.rho_range[1]
    return far > reach_px + cal.stripe_period_px and locate_side(gray, sd, cal.stripe_period_px, cal.band_width_px,
                                                                  far, cal.settings)


def _int_contour(c: np.ndarray) -> np.ndarray:
    return np.round(c).astype(np.int32).reshape(-1, 1, 2)


def _debug_pictures(out: dict[str, np.ndarray], img: np.ndarray, det: Detection, sel: Any) -> None:
    if sel is None:
        out["edges"] = det.edges
        out["merged"] = det.merged
        vis = img.copy() if img.ndim == 3 else cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        cv2.drawContours(vis, [_int_contour(c) for c in det.contours], -1, (0, 200, 255), 1)
        for sd in det.sides:
            cv2.drawContours(vis, [_int_contour(sd.contour)], -1, (0, 255, 0), 2)
        out["contours"] = vis
        return
    leg, located, y0, row = sel
    vis = img.copy() if img.ndim == 3 else cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    w = vis.shape[1]
    for sd in leg.sides:
        cv2.drawContours(vis, [_int_contour(sd.contour)], -1, (0, 255, 0), 1)
    for sd in located:
        if sd.interface_px:
            u, v = sd.interface_px
            cv2.circle(vis, (int(round(u)), int(round(v))), 4, (0, 0, 255), 1)
    cv2.line(vis, (0, int(round(row))), (w - 1, int(round(row))), (0, 0, 255), 1)
    cv2.line(vis, (0, int(round(y0))), (w - 1, int(round(y0))), (255, 255, 0), 1)
    out["interface"] = vis
