"""Wheel-leg camera ([WL] §2.3-2.4): a side view of the striped wheel-leg sinking into textured soil.

Camera model: host/camera_models/wheelleg.py (the leg plane maps to the image by a similarity at
`mm_per_px`; Eq. 5 calibration `y0_px` and the exact inverse `sinkage_from_rows`).

Scene. Five legs (180 mm x 16 mm) at shaft angles theta + i*alpha (docs/CONVENTIONS.md: angle from
body -Z, positive towards -X), each with 1 mm black / white stripes perpendicular to the centreline
in a 5 mm band along both edges (the middle 6 mm of the leg is blue, like the legs of [WL] Fig. 8).
Behind the legs: far soil. In front: the near soil, whose edge in the leg plane occludes the legs.
The stance leg is the one whose centreline end is lowest in the world; the undisturbed surface
passes `sinkage_mm` above that end point, i.e. sinkage is the depth of the leg's centreline end
point below the undisturbed surface, as in hil_sim/world.py and [WL] Eq. 3 (the flat end's lower
corner can be up to (w/2)·sin|theta_W| = 4.7 mm deeper). Around the foot the surface has a bulge
ahead and a rut behind plus a shallow depression, and world-fixed roughness: the visible occlusion of
each leg side therefore differs from the sinkage, as on real soil ([WL] Fig. 17); the truth gives
both.

Conditions ([WL] §2.3, §4.1): `normal`; `dark-led` (dark scene, a LED spot focused on the stance
region, the LED's hard leg shadow on the soil); `glare` (back-light: a saturated source near the top
edge, veiling glare, back-lit legs); `rocks-gravel` (rocks in the background, gravel of stripe-like
size and contrast on all soil); `shadow` (a soft cast shadow across leg and soil, plus the legs' own
shadows).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from hil_sim.cameras.common import (
    NoiseBank,
    SoilLook,
    check_condition,
    frame_index_for,
    gain_to_u8,
    gaussian_spot,
    sand_texture,
    scatter_pebbles,
    soil_look,
    vignette,
)
from host.camera_models.wheelleg import WheelLegCameraParams
from host.units import wrap_half

CONDITIONS: tuple[str, ...] = ("normal", "dark-led", "glare", "rocks-gravel", "shadow")
SPRITE_MM_PER_PX = 0.25  # legs are drawn once at twice the image resolution, then warped down
_SPRITE_MARGIN_PX = 4
_GAIN_SCALE = 128.0  # uint8 gain maps: value / 128


@dataclass(frozen=True)
class WheelLegSoilShape:
    """Surface shape around the stance foot (world horizontal s, mm, positive ahead of the foot).

    Profiles (`SOIL_SHAPES`, chosen by name with `--camera wheelleg:COND:shape=NAME`):

    - `bulge-rut` (default): the foot moving forward through the soil pushes it up ahead of itself and
      leaves a rut behind, an antisymmetric bump q·exp((1 − q²)/2), q = s / bulge_scale_mm, plus a
      shallow symmetric depression ([WL] Fig. 17: the interface is higher on one side of the leg).
    - `heave`: a foot punched vertically into loose soil displaces it to both sides alike: a rim around
      the footprint (the heave of a footing's general shear failure) peaking bulge_scale_mm from the
      foot centre, heave_width_mm wide, and no rut. A different world for the vision-gap procedure
      (host/fusion/README.md), not a variant of the default's numbers.
    """

    bulge_per_mm_sinkage: float = 0.06  # bulge ahead / rut behind (heave: rim height) amplitude = this * sinkage
    depression_per_mm_sinkage: float = 0.02  # symmetric depression depth = this * sinkage
    bulge_scale_mm: float = 14.0  # the bulge (heave: the rim) peaks this far from the foot centre
    depression_scale_mm: float = 20.0
    roughness_mm: float = 0.5  # RMS of the world-fixed surface undulation
    profile: str = "bulge-rut"  # "bulge-rut" or "heave"
    heave_width_mm: float = 6.0  # heave: the rim's Gaussian width

    def __post_init__(self) -> None:
        if self.profile not in ("bulge-rut", "heave"):
            raise ValueError(f"unknown soil shape profile {self.profile!r}; known: bulge-rut, heave")

    def delta_mm(self, s_mm: np.ndarray, bulge_mm: float, depr_mm: float) -> np.ndarray:
        """Height of the disturbed surface above the undisturbed one at s_mm from the foot centre."""
        depression = depr_mm * np.exp(-0.5 * (s_mm / self.depression_scale_mm) ** 2)
        if self.profile == "heave":
            return bulge_mm * np.exp(-0.5 * ((np.abs(s_mm) - self.bulge_scale_mm) / self.heave_width_mm) ** 2) \
                - depression
        q = s_mm / self.bulge_scale_mm
        return bulge_mm * q * np.exp(0.5 * (1 - q * q)) - depression


SOIL_SHAPES: dict[str, WheelLegSoilShape] = {
    "bulge-rut": WheelLegSoilShape(),
    "heave": WheelLegSoilShape(bulge_per_mm_sinkage=0.14, depression_per_mm_sinkage=0.0, bulge_scale_mm=13.0,
                               profile="heave"),
}


def soil_shape(name: str) -> WheelLegSoilShape:
    if name not in SOIL_SHAPES:
        raise ValueError(f"unknown wheel-leg soil shape {name!r}; known: {', '.join(SOIL_SHAPES)}")
    return SOIL_SHAPES[name]


@dataclass(frozen=True)
class WheelLegState:
    """What the world tells the camera at the capture instant."""

    time_s: float  # capture time (simulation clock)
    shaft_angle_rad: float  # theta: body angle of leg 0; leg i is at theta + i*alpha
    pitch_rad: float  # body pitch psi_R, nose-up positive
    sinkage_mm: float  # true sinkage of the stance leg: depth of its end below the undisturbed surface
    # (negative: the leg end is that far above the surface, e.g. for a zero-occlusion calibration)
    ground_x_mm: float = 0.0  # distance travelled: world-fixed soil texture and roughness move with it
    terrain_pitch_rad: float = 0.0  # psi_T: the undisturbed surface rises towards +X by tan(psi_T)
    bulge_mm: float | None = None  # override WheelLegSoilShape's bulge for this frame
    depression_mm: float | None = None


@dataclass(frozen=True)
class WheelLegTruth:
    capture_time_s: float
    condition: str
    sinkage_mm: float  # the input: true sinkage below the undisturbed surface
    visible_sinkage_mm: float  # leg-end depth below the straight line through the outer-edge crossings
    eq5_sinkage_mm: float  # [WL] Eq. 5 applied to the exact (band-lowest) interface rows
    stance_leg: int
    theta_l_rad: float  # body angle of the stance leg
    theta_w_rad: float  # stance leg angle w.r.t. gravity, wrapped into [-alpha/2, alpha/2)
    pitch_rad: float
    terrain_pitch_rad: float
    y0_px: float  # ypx,0(theta_L) of the stance leg: row of its centreline end
    y0_px_by_leg: tuple[float, ...]  # the same for every leg (rows may lie outside the image)
    leg_visible: tuple[bool, ...]  # whether any part of each leg is in the image above the soil
    tip_px: tuple[float, float]  # (u, v) of the stance leg's centreline end
    hub_px: tuple[float, float]
    interface_row_left_px: float  # lowest visible pixel row of the rear (-X, image-left) stripe band
    interface_row_right_px: float  # the same for the front (+X, image-right) band
    interface_left_px: tuple[float, float]  # (u, v)
    interface_right_px: tuple[float, float]
    occluded_left: bool  # False if that edge reaches its end above the soil (no interface)
    occluded_right: bool
    edge_row_left_px: float  # row where the outer edge line itself meets the surface (rear side)
    edge_row_right_px: float  # ... (front side); `sinkage_from_rows` is exact on these two
    surface_polyline_px: tuple[tuple[float, float], ...]  # the soil edge in the image, every ~8 px
    ground_x_mm: float
    mm_per_px: float


@dataclass
class WheelLegFrame:
    image: np.ndarray  # uint8 BGR, (height, width, 3)
    truth: WheelLegTruth


# ------------------------------------------------------------------------------------------ sprites
@lru_cache(maxsize=8)
def _leg_sprite(p: WheelLegCameraParams, backlit: bool) -> np.ndarray:
    """Premultiplied BGRA uint8 sprite of one leg pointing down (+rows), hub centre at row margin.

    Built at 4x the sprite resolution, box-averaged down (exact coverage anti-aliasing), then low-
    passed for the 2:1 warp into the image so the 2 px stripes do not alias.
    """
    ss = 4
    half_w = p.leg_width_mm / 2
    w_px = int(round(p.leg_width_mm / SPRITE_MM_PER_PX)) + 2 * _SPRITE_MARGIN_PX
    h_px = int(round(p.leg_length_mm / SPRITE_MM_PER_PX)) + 2 * _SPRITE_MARGIN_PX
    c0 = (w_px - 1) / 2  # sprite column of the centreline (pixel-centre coordinates)
    cols = (np.arange(w_px * ss) + 0.5) / ss - 0.5  # sprite pixel-centre coordinates of sub-samples
    rows = (np.arange(h_px * ss) + 0.5) / ss - 0.5
    lat = (cols - c0) * SPRITE_MM_PER_PX  # mm across the leg
    rad = (rows - _SPRITE_MARGIN_PX) * SPRITE_MM_PER_PX  # mm from the rotation centre
    lat2, rad2 = np.meshgrid(lat, rad)
    inside = (np.abs(lat2) <= half_w) & (rad2 >= 0) & (rad2 <= p.leg_length_mm)
    band = (np.abs(lat2) >= half_w - p.stripe_band_mm) & (rad2 >= p.stripe_start_mm)
    black = np.floor((rad2 - p.stripe_start_mm) / p.stripe_mm).astype(np.int64) % 2 == 0
    blue = np.array([168, 92, 36], np.float32)
    shade = (1.05 - 0.12 * (lat2 / half_w) ** 2).astype(np.float32)
    rgb = np.empty(lat2.shape + (3,), np.float32)
    for c in range(3):
        rgb[..., c] = blue[c] * shade
    rgb[band & black] = 14.0
    rgb[band & ~black] = 246.0
    if backlit:
        rgb *= 0.62
    alpha = inside.astype(np.float32)
    pm = rgb * alpha[..., None]
    small = cv2.resize(np.dstack([pm, alpha * 255.0]), (w_px, h_px), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), 0.55)
    return np.clip(np.rint(small), 0, 255).astype(np.uint8)


# ------------------------------------------------------------------------------------------- camera
class WheelLegCamera:
    """Renders 800x600 wheel-leg frames with exact truth; see the module docstring for the model."""

    kind = "wheelleg"

    def __init__(self, condition: str = "normal", seed: int = 0, soil: str | SoilLook = "ssc3",
                 params: WheelLegCameraParams | None = None, shape: WheelLegSoilShape | None = None):
        self.condition = check_condition(condition, CONDITIONS, "wheel-leg")
        self.seed = int(seed)
        self.soil = soil_look(soil)
        self.p = params or WheelLegCameraParams()
        self.shape = shape or WheelLegSoilShape()
        p = self.p
        h, w = p.height_px, p.width_px
        self._textures = _soil_textures(self.soil, self.seed, h, w, self.condition == "rocks-gravel")
        self._sprite = _leg_sprite(p, self.condition == "glare")
        rng = np.random.default_rng([self.seed, 0x1E6])
        lam = np.array([37.0, 61.0, 113.0, 197.0])
        amp = rng.uniform(0.5, 1.0, 4)
        amp *= self.shape.roughness_mm * math.sqrt(2) / math.sqrt(float((amp ** 2).sum()))
        self._rough = (2 * math.pi / lam, amp, rng.uniform(0, 2 * math.pi, 4))
        self._gain, self._add, noise_dn, self._leg_shadow = _lighting(self.condition, p, self.seed)
        self._noise = NoiseBank((h, w, 3), noise_dn, self.seed)

    # -- calibration (the camera model: host/camera_models/wheelleg.py) ----------------------
    def y0_px(self, theta_l_rad: float) -> float:
        """ypx,0(theta_L): image row of the centreline end of a leg at body angle theta_L."""
        return self.p.y0_px(theta_l_rad)

    def sinkage_eq5(self, row_left_px: float, row_right_px: float, theta_l_rad: float,
                    pitch_rad: float) -> float:
        """[WL] Eq. 5 with this camera's calibration."""
        return self.p.sinkage_eq5(row_left_px, row_right_px, theta_l_rad, pitch_rad)

    def sinkage_from_rows(self, row_left_px: float, row_right_px: float, theta_l_rad: float,
                          pitch_rad: float) -> float:
        """Exact inverse of the camera model for a straight surface line (see the camera model)."""
        return self.p.sinkage_from_rows(row_left_px, row_right_px, theta_l_rad, pitch_rad)

    def calibration(self) -> dict:
        """Everything a vision pipeline needs from this camera, JSON-friendly."""
        return self.p.calibration()

    # -- geometry ---------------------------------------------------------------------------
    def _roughness(self, xg_mm: np.ndarray) -> np.ndarray:
        k, a, ph = self._rough
        return (a[None, :] * np.sin(xg_mm[:, None] * k[None, :] + ph[None, :])).sum(axis=1)

    def _surface_z(self, xw: np.ndarray, st: WheelLegState, x_tip: float, z_tip: float,
                   bulge_mm: float, depr_mm: float) -> np.ndarray:
        """Soil height (world z from the hub, mm) at world-horizontal positions xw (from the hub)."""
        s = xw - x_tip
        delta = self.shape.delta_mm(s, bulge_mm, depr_mm)
        rough = self._roughness(st.ground_x_mm + xw) - self._roughness(np.array([st.ground_x_mm + x_tip]))
        return z_tip + st.sinkage_mm + s * math.tan(st.terrain_pitch_rad) + rough + delta

    def _to_image(self, xw: np.ndarray, zw: np.ndarray, pitch: float) -> tuple[np.ndarray, np.ndarray]:
        c, s = math.cos(pitch), math.sin(pitch)
        xb = xw * c + zw * s
        zb = -xw * s + zw * c
        return self.p.hub_col_px + xb / self.p.mm_per_px, self.p.hub_row_px - zb / self.p.mm_per_px

    def _stance(self, st: WheelLegState) -> tuple[int, float, float]:
        a = self.p.alpha_rad
        best = None
        for i in range(self.p.n_legs):
            th = st.shaft_angle_rad + i * a
            tw = wrap_half(th - st.pitch_rad, 2 * math.pi)
            depth = math.cos(tw)
            if best is None or depth > best[0]:
                best = (depth, i, th, tw)
        assert best is not None
        _, i, th, tw = best
        return i, th, tw

    def _interface(self, st: WheelLegState, theta_w: float, x_tip: float, z_tip: float, side: float,
                   bulge: float, depr: float) -> tuple[float, float, bool, float, float]:
        """World (x, z) of the lowest visible point of one edge's stripe band, whether it is occluded,
        and the world (x, z) where the outer edge line itself meets the surface.

        Each line of the band parallel to the centreline is followed from the hub outwards to where
        it first goes below the surface; of those end points, the one lowest in the image is the
        band's interface (what the lowest pixel of that side's contour shows). Sampled every
        0.25 mm along the leg, then refined by linear interpolation.
        """
        p = self.p
        rho = np.arange(0.0, p.leg_length_mm + 1e-9, 0.25)
        offs = side * np.linspace(p.leg_width_mm / 2 - p.stripe_band_mm, p.leg_width_mm / 2, 11)
        dx, dz = -math.sin(theta_w), -math.cos(theta_w)
        nx, nz = math.cos(theta_w), -math.sin(theta_w)
        xq = rho[None, :] * dx + offs[:, None] * nx
        zq = rho[None, :] * dz + offs[:, None] * nz
        g = zq - self._surface_z(xq.ravel(), st, x_tip, z_tip, bulge, depr).reshape(xq.shape)
        best: tuple[float, float, float, bool] | None = None  # (image row, x, z, occluded)
        edge = (0.0, 0.0)
        c, s = math.cos(st.pitch_rad), math.sin(st.pitch_rad)
        for j in range(len(offs)):
            below = np.nonzero(g[j] <= 0)[0]
            if below.size == 0:
                x, z, occ = float(xq[j, -1]), float(zq[j, -1]), False
            elif below[0] == 0:
                x, z, occ = float(xq[j, 0]), float(zq[j, 0]), True
            else:
                k = int(below[0])
                f = g[j, k - 1] / (g[j, k - 1] - g[j, k])
                x = float(xq[j, k - 1] + f * (xq[j, k] - xq[j, k - 1]))
                z = float(zq[j, k - 1] + f * (zq[j, k] - zq[j, k - 1]))
                occ = True
            row = -(-x * s + z * c)  # image row grows with -Z_body
            if best is None or row > best[0]:
                best = (row, x, z, occ)
            if j == len(offs) - 1:
                edge = (x, z)
        assert best is not None
        return best[1], best[2], best[3], edge[0], edge[1]

    # -- rendering --------------------------------------------------------------------------
    def render(self, state: WheelLegState, frame_index: int | None = None) -> WheelLegFrame:
        p = self.p
        w = p.width_px
        if not (math.isfinite(state.sinkage_mm) and math.isfinite(state.shaft_angle_rad)
                and math.isfinite(state.pitch_rad)):
            raise ValueError(f"non-finite wheel-leg state: {state}")
        sh = self.shape
        bulge = sh.bulge_per_mm_sinkage * state.sinkage_mm if state.bulge_mm is None else state.bulge_mm
        depr = (sh.depression_per_mm_sinkage * state.sinkage_mm if state.depression_mm is None
                else state.depression_mm)
        stance, theta_l, theta_w = self._stance(state)
        l_mm = p.leg_length_mm
        x_tip, z_tip = -l_mm * math.sin(theta_w), -l_mm * math.cos(theta_w)

        # Soil edge across the image (1 mm steps in the world).
        half_span = (w / 2 + 60) * p.mm_per_px / max(0.5, math.cos(state.pitch_rad))
        x0 = (p.hub_col_px - w / 2) * p.mm_per_px
        xw = np.arange(x0 - half_span, x0 + half_span + 1.0, 1.0)
        zs = self._surface_z(xw, state, x_tip, z_tip, bulge, depr)
        su, sv = self._to_image(xw, zs, state.pitch_rad)

        img, leg_alpha = self._compose(state, su, sv)
        self._noise.apply(img, frame_index_for(state.time_s, frame_index))

        # Truth.
        xl, zl, occ_l, exl, ezl = self._interface(state, theta_w, x_tip, z_tip, -1.0, bulge, depr)
        xr, zr, occ_r, exr, ezr = self._interface(state, theta_w, x_tip, z_tip, +1.0, bulge, depr)
        (ul, vl), (ur, vr), (_, evl), (_, evr) = (
            self._to_image(np.array([x]), np.array([z]), state.pitch_rad)
            for x, z in ((xl, zl), (xr, zr), (exl, ezl), (exr, ezr)))
        if abs(exr - exl) > 1e-9:  # the straight line through the two outer-edge crossings
            z_line = ezl + (ezr - ezl) * (x_tip - exl) / (exr - exl)
        else:
            z_line = (ezl + ezr) / 2
        y0s = tuple(self.y0_px(state.shaft_angle_rad + i * p.alpha_rad) for i in range(p.n_legs))
        tu, tv = self._to_image(np.array([x_tip]), np.array([z_tip]), state.pitch_rad)
        step = max(1, int(round(8 * p.mm_per_px)))
        inside = (su >= -8) & (su <= w + 8)
        poly = tuple((float(u), float(v)) for u, v in zip(su[inside][::step], sv[inside][::step],
                                                           strict=True))
        truth = WheelLegTruth(
            capture_time_s=float(state.time_s), condition=self.condition,
            sinkage_mm=float(state.sinkage_mm), visible_sinkage_mm=float(z_line - z_tip),
            eq5_sinkage_mm=self.sinkage_eq5(float(vl[0]), float(vr[0]), theta_l, state.pitch_rad),
            stance_leg=stance, theta_l_rad=float(theta_l), theta_w_rad=float(theta_w),
            pitch_rad=float(state.pitch_rad), terrain_pitch_rad=float(state.terrain_pitch_rad),
            y0_px=float(y0s[stance]), y0_px_by_leg=y0s, leg_visible=leg_alpha,
            tip_px=(float(tu[0]), float(tv[0])), hub_px=(p.hub_col_px, p.hub_row_px),
            interface_row_left_px=float(vl[0]), interface_row_right_px=float(vr[0]),
            interface_left_px=(float(ul[0]), float(vl[0])), interface_right_px=(float(ur[0]), float(vr[0])),
            occluded_left=occ_l, occluded_right=occ_r, edge_row_left_px=float(evl[0]),
            edge_row_right_px=float(evr[0]), surface_polyline_px=poly,
            ground_x_mm=float(state.ground_x_mm), mm_per_px=p.mm_per_px,
        )
        return WheelLegFrame(img, truth)

    def _leg_patches(self, theta0: float) -> list[tuple[int, int, np.ndarray]]:
        """Warp the leg sprite for each leg into its bounding box: (x0, y0, BGRA patch)."""
        p = self.p
        h, w = p.height_px, p.width_px
        spr = self._sprite
        sh, sw = spr.shape[:2]
        c0 = (sw - 1) / 2
        k = SPRITE_MM_PER_PX / p.mm_per_px
        out = []
        for i in range(p.n_legs):
            th = theta0 + i * p.alpha_rad
            er = np.array([-math.sin(th), math.cos(th)]) * k  # image px per sprite row
            el = np.array([math.cos(th), math.sin(th)]) * k  # image px per sprite column
            hub = np.array([p.hub_col_px, p.hub_row_px])
            t = hub - c0 * el - _SPRITE_MARGIN_PX * er
            corners = np.array([t, t + (sw - 1) * el, t + (sh - 1) * er, t + (sw - 1) * el + (sh - 1) * er])
            x0 = max(0, int(math.floor(corners[:, 0].min())) - 1)
            y0 = max(0, int(math.floor(corners[:, 1].min())) - 1)
            x1 = min(w, int(math.ceil(corners[:, 0].max())) + 2)
            y1 = min(h, int(math.ceil(corners[:, 1].max())) + 2)
            if x1 <= x0 or y1 <= y0:
                continue
            m = np.array([[el[0], er[0], t[0] - x0], [el[1], er[1], t[1] - y0]])
            patch = cv2.warpAffine(spr, m, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR,
                                   borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0, 0))
            out.append((x0, y0, patch))
        return out

    def _compose(self, st: WheelLegState, su: np.ndarray, sv: np.ndarray) -> tuple[np.ndarray, tuple]:
        p = self.p
        h, w = p.height_px, p.width_px
        far, near = self._textures
        period = far.shape[1] - w
        fx = int(round(st.ground_x_mm / p.mm_per_px * 0.6)) % period  # far soil: parallax
        nx = int(round(st.ground_x_mm / p.mm_per_px)) % period
        img = far[:h, fx:fx + w].copy()

        patches = self._leg_patches(st.shaft_angle_rad)
        if self._leg_shadow is not None:
            (sdx, sdy), strength = self._leg_shadow
            mask = np.zeros((h, w), np.uint8)
            for x0, y0, patch in patches:
                a = patch[:, :, 3]
                ph, pw = a.shape
                xs, ys = x0 + sdx, y0 + sdy
                ax0, ay0 = max(0, -xs), max(0, -ys)
                bx0, by0 = max(0, xs), max(0, ys)
                bx1, by1 = min(w, xs + pw), min(h, ys + ph)
                if bx1 > bx0 and by1 > by0:
                    sub = mask[by0:by1, bx0:bx1]
                    cv2.max(sub, a[ay0:ay0 + by1 - by0, ax0:ax0 + bx1 - bx0], dst=sub)
            mask = cv2.blur(mask, (5, 5))
            shade = cv2.convertScaleAbs(mask, alpha=-strength * _GAIN_SCALE / 255.0, beta=_GAIN_SCALE)
            cv2.multiply(img, cv2.merge([shade, shade, shade]), dst=img, scale=1 / _GAIN_SCALE)

        visible = [False] * p.n_legs
        for x0, y0, patch in patches:
            ph, pw = patch.shape[:2]
            roi = img[y0:y0 + ph, x0:x0 + pw]
            inv = cv2.bitwise_not(patch[:, :, 3])
            cv2.multiply(roi, cv2.merge([inv, inv, inv]), dst=roi, scale=1 / 255.0)
            cv2.add(roi, patch[:, :, :3], dst=roi)
        self._draw_hub(img, st.shaft_angle_rad)

        # Near soil below the surface edge. The edge is a graph v_s(u); a pixel's coverage is the
        # part of its height below the edge (exact for a horizontal edge, sub-pixel anti-aliasing).
        # (cv2.fillPoly's LINE_AA puts a horizontal edge ~0.7 px too high, hence not used here.)
        vs = np.interp(np.arange(w, dtype=np.float64), su, sv)
        v_top = max(0, int(math.floor(float(vs.min()) - 0.5)))
        v_bot = min(h, int(math.ceil(float(vs.max()) + 0.5)) + 1)
        if v_top < h:
            soil = near[v_top:h, nx:nx + w]
            band = max(0, v_bot - v_top)
            if band:
                rows = np.arange(v_top, v_top + band, dtype=np.float64)[:, None]
                m = np.clip((rows + 0.5 - vs[None, :]) * 255.0, 0, 255).astype(np.uint8)
                roi = img[v_top:v_top + band]
                inv = cv2.bitwise_not(m)
                a = cv2.multiply(roi, cv2.merge([inv, inv, inv]), scale=1 / 255.0)
                b = cv2.multiply(soil[:band], cv2.merge([m, m, m]), scale=1 / 255.0)
                cv2.add(a, b, dst=roi)
            if v_bot < h:
                img[v_bot:h] = soil[band:]
        for i in range(p.n_legs):
            visible[i] = self._leg_in_view(st, i, su, sv)

        if self._gain is not None:
            cv2.multiply(img, self._gain, dst=img, scale=1 / _GAIN_SCALE)
        if self._add is not None:
            cv2.add(img, self._add, dst=img)
        return img, tuple(visible)

    def _leg_in_view(self, st: WheelLegState, i: int, su: np.ndarray, sv: np.ndarray) -> bool:
        p = self.p
        th = st.shaft_angle_rad + i * p.alpha_rad
        rho = np.linspace(p.hub_radius_mm, p.leg_length_mm, 40)
        u = p.hub_col_px - rho * math.sin(th) / p.mm_per_px
        v = p.hub_row_px + rho * math.cos(th) / p.mm_per_px
        inside = (u >= 0) & (u < p.width_px) & (v >= 0) & (v < p.height_px)
        if not inside.any():
            return False
        soil_v = np.interp(u[inside], su, sv)
        return bool((v[inside] < soil_v).any())

    def _draw_hub(self, img: np.ndarray, theta: float) -> None:
        p = self.p
        r = p.hub_radius_mm / p.mm_per_px
        c = (int(round(p.hub_col_px * 16)), int(round(p.hub_row_px * 16)))
        lt = cv2.LINE_AA
        k = 0.62 if self.condition == "glare" else 1.0  # back-lit

        def col(g: float) -> tuple[float, float, float]:
            return (g * k, g * k, (g + 4) * k)

        cv2.circle(img, c, int(round(r * 16)), col(58), -1, lt, 4)
        cv2.circle(img, c, int(round(r * 0.8 * 16)), col(104), -1, lt, 4)
        cv2.circle(img, c, int(round(r * 0.38 * 16)), col(80), -1, lt, 4)
        for i in range(p.n_legs):
            th = theta + i * p.alpha_rad
            bu = p.hub_col_px - 0.6 * r * math.sin(th)
            bv = p.hub_row_px + 0.6 * r * math.cos(th)
            cv2.circle(img, (int(round(bu * 16)), int(round(bv * 16))), int(round(0.09 * r * 16)),
                       col(36), -1, lt, 4)


# --------------------------------------------------------------------------------- precomputation
@lru_cache(maxsize=4)
def _soil_textures(look: SoilLook, seed: int, h: int, w: int, rocks: bool) -> tuple[np.ndarray, np.ndarray]:
    """Far (background) and near soil textures, uint8 BGR, periodic, extended by w columns."""
    rng = np.random.default_rng([seed, 0x501])
    tw = 2048
    far = sand_texture(look, (h, tw), rng, grain_px=1.0, patch_px=90.0)
    near = sand_texture(look, (h, tw), rng, grain_px=1.0, patch_px=140.0)
    # Light falls off towards the top of the view (farther soil, grazing angle); near and far soil
    # share the same gradient, so away from the leg their meeting line shows only in the texture.
    grad = np.linspace(0.86, 1.04, h, dtype=np.float32)[:, None, None]
    far *= grad
    near *= grad
    if rocks:
        pal = [(70, 72, 78), (40, 42, 46), (150, 150, 152), (210, 212, 214), (60, 80, 120), (110, 120, 135)]
        # Gravel: 1-3.5 px radius (0.5-1.75 mm), contrast like the stripes; everywhere on the soil.
        for tex, n in ((far, 9000), (near, 7000)):
            scatter_pebbles(tex, rng, n, (1.0, 3.5), pal, shade=False)
        # Rocks in the background, 6-40 px radius.
        scatter_pebbles(far, rng, 40, (6.0, 40.0), pal, shade=True)
    out = []
    for tex in (far, near):
        t8 = np.clip(np.rint(tex), 0, 255).astype(np.uint8)
        out.append(np.ascontiguousarray(np.concatenate([t8, t8[:, :w]], axis=1)))
    return out[0], out[1]


@lru_cache(maxsize=16)
def _lighting(condition: str, p: WheelLegCameraParams, seed: int):
    """Per-condition gain map (uint8 x/128, 3 channels), additive map, noise sigma, leg shadow."""
    h, w = p.height_px, p.width_px
    rng = np.random.default_rng([seed, 0x119])
    gain = vignette((h, w), 0.08)
    add = None
    noise_dn = 2.0
    leg_shadow = None
    if condition == "dark-led":
        # Ambient darkness; a LED beside the camera focused on the stance region ([WL] Fig. 8c, 16).
        centre = (p.hub_col_px + rng.uniform(-20, 20), p.hub_row_px + 0.8 * p.leg_length_mm / p.mm_per_px)
        spot = gaussian_spot((h, w), centre, (200.0, 150.0))
        gain = 0.06 + 1.30 * spot
        noise_dn = 4.0
        leg_shadow = ((14, 9), 0.75)
    elif condition == "glare":
        # Back-light: a source just inside the top edge, its veiling glare over everything.
        cu, cv = w * rng.uniform(0.68, 0.80), h * 0.05
        core = gaussian_spot((h, w), (cu, cv), (60.0, 60.0))
        veil = gaussian_spot((h, w), (cu, cv), (420.0, 420.0))
        a = np.clip(255 * 1.6 * core + 75 * veil, 0, 255)
        add = np.repeat(np.rint(a)[:, :, None], 3, axis=2).astype(np.uint8)
        gain = gain * (0.92 - 0.25 * core)
    elif condition == "shadow":
        # A cast shadow (rover body) with soft edges across leg and soil, and the legs' own shadows.
        band = np.zeros((h, w), np.float32)
        x_top = w * rng.uniform(0.15, 0.35)
        width = w * rng.uniform(0.22, 0.30)
        slope = rng.uniform(0.35, 0.6)
        poly = np.array([[x_top, -10], [x_top + width, -10], [x_top + width + slope * (h + 20), h + 10],
                         [x_top + slope * (h + 20), h + 10]], np.float32)
        cv2.fillPoly(band, [np.rint(poly).astype(np.int32)], 1.0, cv2.LINE_AA)
        band = cv2.GaussianBlur(band, (0, 0), 9.0)
        gain = gain * (1.0 - 0.62 * band)
        leg_shadow = ((-34, 16), 0.5)
    g8 = gain_to_u8(gain, _GAIN_SCALE)
    g3 = np.ascontiguousarray(np.repeat(g8[:, :, None], 3, axis=2))
    return g3, add, noise_dn, leg_shadow


__all__ = [
    "CONDITIONS", "SOIL_SHAPES", "WheelLegCamera", "WheelLegCameraParams", "WheelLegFrame", "WheelLegSoilShape",
    "WheelLegState", "WheelLegTruth",
]
