"""The side panel: t, and per joint |e1| against its barrier and |tau| against tau_d, as bars with
the peak so far."""


from __future__ import annotations

import numpy as np

#: The ghost's and the trails' colours (RGBA, 0..1), shown in the panel's legend.
GHOST_RGBA = (0.25, 0.9, 0.35, 0.35)
REF_TRAIL_RGBA = (0.25, 0.9, 0.35, 1.0)
TIP_TRAIL_RGBA = (1.0, 0.8, 0.2, 1.0)
_PANEL_BG = (28, 30, 34)
_TEXT = (235, 235, 235)
_DIM = (160, 165, 175)
_BAR_BG = (70, 74, 82)
_GREEN, _ORANGE, _RED = (80, 200, 100), (240, 160, 40), (230, 60, 50)


# ------------------------------------------------------------------------------- panel
class Panel:
    """The side panel: t, and per joint |e1| against its bound and |tau| against tau_d."""

    def __init__(self, width: int, height: int, title: str, joint_names: list[str],
                 e1_bound: np.ndarray, e1_bound_name: str, tau_d: np.ndarray):
        from PIL import ImageFont

        self.width, self.height = width, height
        self.title = title
        self.joint_names = joint_names
        self.e1_bound = np.asarray(e1_bound, dtype=float)
        self.e1_bound_name = e1_bound_name
        self.tau_d = np.asarray(tau_d, dtype=float)
        n = len(joint_names)
        lines = 6.4 + 3 * n  # title, t (larger), legend x2, header x2, then name + two bars per joint
        self.size = int(np.clip(min((height - 8) / (lines * 1.3), width / 13), 8, 18))
        self.line = int(self.size * 1.3)
        self.font = ImageFont.load_default(size=self.size)
        self.big = ImageFont.load_default(size=int(self.size * 1.25))
        self.pad = max(3, self.size // 3)
        # Bar geometry: label | bar | "value / bound"; the bar keeps at least a fifth of the width.
        self.bar_x0 = self.pad + int(self.font.getlength("tau "))
        text_w = int(self.font.getlength("0.000123 / 0.123"))  # widest "{:.3g} / {:.3g}"
        self.bar_x1 = max(self.width - 2 * self.pad - text_w, self.bar_x0 + self.width // 5)
        self.bar_h = max(3, int(self.size * 0.7))
        while len(self.title) > 4 and self.font.getlength(self.title) > self.width - 2 * self.pad:
            self.title = self.title[:-4] + "..."
        self.peak_e1 = np.zeros(n)
        self.peak_tau = np.zeros(n)

    def _bar(self, draw, y: int, label: str, value: float, bound: float, peak: float) -> None:
        x0, x1, h = self.bar_x0, self.bar_x1, self.bar_h
        yb = y + (self.line - h) // 2
        draw.text((self.pad, y), label, fill=_DIM, font=self.font)
        ratio = value / bound if bound > 0 else 0.0
        color = _GREEN if ratio < 0.8 else (_ORANGE if ratio < 1.0 else _RED)
        draw.rectangle([x0, yb, x1, yb + h], fill=_BAR_BG)
        xf = x0 + int(round(min(max(ratio, 0.0), 1.0) * (x1 - x0)))
        if xf > x0:
            draw.rectangle([x0, yb, xf, yb + h], fill=color)
        xp = x0 + int(round(min(max(peak / bound if bound > 0 else 0.0, 0.0), 1.0) * (x1 - x0)))
        draw.line([xp, yb - 2, xp, yb + h + 2], fill=_TEXT, width=1)
        draw.text((x1 + self.pad, y), f"{value:.3g} / {bound:.3g}", fill=_TEXT, font=self.font)

    def draw(self, t: float, e1: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The panel as an (height, width, 3) uint8 image."""
        from PIL import Image, ImageDraw

        a_e1, a_tau = np.abs(e1), np.abs(tau)
        np.maximum(self.peak_e1, a_e1, out=self.peak_e1)
        np.maximum(self.peak_tau, a_tau, out=self.peak_tau)
        img = Image.new("RGB", (self.width, self.height), _PANEL_BG)
        d = ImageDraw.Draw(img)
        pad = self.pad
        y = pad
        d.text((pad, y), self.title, fill=_TEXT, font=self.font)
        y += self.line
        d.text((pad, y), f"t = {t:8.3f} s", fill=_TEXT, font=self.big)
        y += int(self.line * 1.35)
        sq = self.size - 2
        for rgba, label in ((GHOST_RGBA, "ghost: reference y_d"), (TIP_TRAIL_RGBA, "trail: arm tip")):
            rgb = tuple(int(255 * c) for c in rgba[:3])
            d.rectangle([pad, y + 2, pad + sq, y + 2 + sq], fill=rgb)
            d.text((pad + sq + pad, y), label, fill=_DIM, font=self.font)
            y += self.line
        d.text((pad, y), f"e1: |e1| vs {self.e1_bound_name} (rad)", fill=_DIM, font=self.font)
        y += self.line
        d.text((pad, y), "tau: |tau| vs tau_d (N m)", fill=_DIM, font=self.font)
        y += self.line
        for i, name in enumerate(self.joint_names):
            if y + 3 * self.line > self.height:
                d.text((pad, y), f"... {len(self.joint_names) - i} more joints", fill=_DIM, font=self.font)
                break
            d.text((pad, y), name, fill=_TEXT, font=self.font)
            y += self.line
            self._bar(d, y, "e1", float(a_e1[i]), float(self.e1_bound[i]), float(self.peak_e1[i]))
            y += self.line
            self._bar(d, y, "tau", float(a_tau[i]), float(self.tau_d[i]), float(self.peak_tau[i]))
            y += self.line
        return np.asarray(img)
