"""Pictures for the docs: the add-on's panel, and Cycles renders of baked demo scenes.

    .venv/bin/python tools/docs_pictures.py [--only panels|scenes] [--resolution 400]
                                            [--samples 32] [--out docs]

Writes into docs/:

- ``panel.png`` — Properties › Render › Radiosity Baker after a real bake of the Cornell box
  (the last-report box at the bottom), sub-panels collapsed;
- ``panel_subpanels.png`` — the same with Quality, Lightmap and Solver open, output Lightmap;
- ``scene_cornell.png``, ``scene_shadow_room.png`` (+ ``scene_shadow_room_elements.png``, the
  same with the elements' edges), ``scene_lightmap_room.png``, ``scene_bright_room.png`` — each
  baked by the add-on (``material_hookup=True``) and rendered by Cycles showing only the baked
  light (camera rays, no bounces).

Headless Blender (the bpy module) has no window, so it cannot screenshot its UI. The panel
pictures are drawn with Pillow from what the panels' draw functions lay out — recorded by
``tests/layout_recorder.py`` — in the colours of Blender's default theme read from
``bpy.context.preferences``; sizes and spacing approximate Blender's (20 px rows at Resolution
Scale 1, 40 % label column under ``use_property_split``), pictures are at scale 2. Pillow is a
dependency of this tool only (``tools/docs-pictures`` installs it into .venv).
"""
import argparse
import json
import math
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests"))     # layout_recorder lives with the tests

import bpy  # noqa: E402  (Blender as a Python module)
import numpy as np  # noqa: E402
from mathutils import Vector  # noqa: E402

try:
    from PIL import Image, ImageDraw, ImageFont
except ImportError:  # a docs-tool dependency only
    sys.exit("docs_pictures: Pillow is missing: .venv/bin/pip install pillow (or run "
             "tools/docs-pictures)")

import radiosity_baker  # noqa: E402
from radiosity_baker.core import demo_scenes  # noqa: E402
from radiosity_baker.operators import demo  # noqa: E402
from layout_recorder import Label, Layout, Operator, Prop, Separator, record_panel  # noqa: E402

CAPTION = ("Drawn from the panel's layout code (tests/layout_recorder.py, tools/docs_pictures.py): "
           "headless Blender cannot screenshot its UI.")


# =============================================================================================
# The panel picture
# =============================================================================================
S = 2                       # picture pixels per Blender UI pixel (Resolution Scale 2)
UNIT = 20 * S               # UI_UNIT_X / UI_UNIT_Y
SPACE_Y = 2 * S             # style buttonspacey: between items of a column
SPACE_X = 5 * S             # between items of a row that is not aligned
TEMPLATE_SPACE = 5 * S      # between the layouts of a panel's root
BOX_SPACE = 5 * S           # a box's padding
PANEL_PAD = 8 * S           # left/right padding of a panel's content
SUB_PAD = 12 * S            # the same inside a sub-panel
PANEL_HEADER = 24 * S
PANEL_MARGIN = 5 * S        # region edge to panel, panel to panel
SPLIT = 0.4                 # the label column's share under use_property_split
PANEL_W = 340 * S           # UI_PANEL_WIDTH: a Properties editor's default panel width
SIDEBAR_W = 280 * S         # UI_SIDEBAR_PANEL_WIDTH (Blender 5; 220 before)


def _rgb(c):
    return tuple(round(v * 255) for v in c[:3])


def _rgba(c):
    return tuple(round(v * 255) for v in c[:4])


def _over(base, rgba):
    """``rgba`` composited over the opaque colour ``base``."""
    a = rgba[3] / 255.0
    return tuple(round(b * (1 - a) + c * a) for b, c in zip(base, rgba[:3]))


class Theme:
    """Colours of Blender's default theme (read from bpy, so they follow the version)."""

    def __init__(self):
        t = bpy.context.preferences.themes[0]
        ui = t.user_interface
        self.region = _rgb(t.properties.space.back)
        self.panel = _over(self.region, _rgba(ui.panel_back))
        self.header = _over(self.region, _rgba(ui.panel_header))
        self.sub = _over(self.panel, _rgba(ui.panel_sub_back))
        self.outline = _over(self.region, _rgba(ui.panel_outline))
        self.title = _rgb(ui.panel_title)
        self.text = _rgb(ui.panel_text)
        self.emboss = _rgba(ui.widget_emboss)
        self.round = ui.wcol_tool.roundness
        self.w = {name: getattr(ui, "wcol_" + name) for name in
                  ("tool", "text", "option", "num", "menu", "box", "regular")}
        self.warning = (240, 170, 60)
        self.info = (200, 200, 200)


def _font(size):
    """Blender's UI font (Inter, shipped with bpy), else DejaVu Sans."""
    fonts = os.path.join(bpy.utils.system_resource("DATAFILES"), "fonts")
    for path in (os.path.join(fonts, "Inter.woff2"),
                 "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf"):
        try:
            return ImageFont.truetype(path, size)
        except OSError:
            continue
    return ImageFont.load_default(size)


class Painter:
    """Lays out a recorded panel tree and draws it. ``place(...)`` returns the height used
    and, when ``draw`` is on, paints; run once to size the picture, once to paint it."""

    def __init__(self, theme):
        self.t = theme
        self.font = _font(11 * S)             # the widget style's 11 points
        self.small = _font(round(9.5 * S))
        self.draw = None
        self.clipped = []          # texts that did not fit (reported: labels too long)

    # -- primitives ----------------------------------------------------------------------------
    def text_w(self, text, font=None):
        return (font or self.font).getlength(text)

    def fit(self, text, width, where="middle"):
        """``text`` clipped to ``width`` with an ellipsis as Blender does (labels in the
        middle, number fields at the right)."""
        if self.text_w(text) <= width or not text:
            return text
        self.clipped.append(text)
        if where == "right":
            while text and self.text_w(text + "…") > width:
                text = text[:-1]
            return text + "…"
        left, right = text[: len(text) // 2], text[len(text) // 2:]
        while (left or right) and self.text_w(left + "…" + right) > width:
            if len(left) >= len(right):
                left = left[:-1]
            else:
                right = right[1:]
        return left + "…" + right

    def fade(self, color, active, bg=None):
        if active:
            return color
        bg = bg or self.t.panel
        return tuple(round(0.5 * c + 0.5 * b) for c, b in zip(color, bg))

    def put_text(self, x, y, text, color, anchor="lm", font=None):
        if self.draw is not None and text:
            self.draw.text((x, y), text, fill=color, anchor=anchor, font=font or self.font)

    def widget(self, box, wcol, active, corners=(True, True, True, True), selected=False):
        """A button's body: inner colour, outline, the emboss line under it."""
        if self.draw is None:
            return
        x0, y0, x1, y1 = box
        inner = _over(self.t.panel, _rgba(wcol.inner_sel if selected else wcol.inner))
        outline = _over(self.t.panel, _rgba(wcol.outline))
        r = max(1, round(self.t.round * (y1 - y0) * 0.5)) if any(corners) else 0
        self.draw.rounded_rectangle((x0, y0 + S, x1, y1 + S), radius=r,
                                    fill=_over(self.t.panel, self.t.emboss), corners=corners)
        self.draw.rounded_rectangle(box, radius=r, fill=self.fade(inner, active),
                                    outline=self.fade(outline, active), width=max(1, S // 2),
                                    corners=corners)

    def icon(self, name, cx, cy, color):
        """Simple stand-ins for Blender's icons (which are compiled into Blender)."""
        if self.draw is None or name in (None, "NONE"):
            return
        d, r = self.draw, 6 * S
        if name == "LIGHT_SUN":
            d.ellipse((cx - 3 * S, cy - 3 * S, cx + 3 * S, cy + 3 * S), outline=color, width=S)
            for k in range(8):
                a = k * math.pi / 4
                d.line((cx + 4.5 * S * math.cos(a), cy + 4.5 * S * math.sin(a),
                        cx + 6.5 * S * math.cos(a), cy + 6.5 * S * math.sin(a)), fill=color,
                       width=S)
        elif name == "X":
            d.line((cx - 4 * S, cy - 4 * S, cx + 4 * S, cy + 4 * S), fill=color, width=S + 1)
            d.line((cx - 4 * S, cy + 4 * S, cx + 4 * S, cy - 4 * S), fill=color, width=S + 1)
        elif name == "INFO":
            d.ellipse((cx - r, cy - r, cx + r, cy + r), outline=color, width=S)
            self.put_text(cx, cy + S // 2, "i", color, anchor="mm", font=self.small)
        elif name == "ERROR":
            c = self.t.warning
            d.polygon([(cx, cy - r), (cx + r, cy + r * 0.8), (cx - r, cy + r * 0.8)], outline=c,
                      width=S)
            self.put_text(cx, cy + S, "!", c, anchor="mm", font=self.small)
        elif name == "IMAGE_DATA":
            d.rectangle((cx - r, cy - r * 0.75, cx + r, cy + r * 0.75), outline=color, width=S)
            d.line((cx - r + S, cy + r * 0.5, cx - S, cy - S, cx + 2 * S, cy + 2 * S,
                    cx + r - S, cy), fill=color, width=S)
        elif name in ("DOWNARROW_HLT", "DISCLOSURE_TRI_DOWN"):
            d.polygon([(cx - 4 * S, cy - 2 * S), (cx + 4 * S, cy - 2 * S), (cx, cy + 3 * S)],
                      fill=color)
        elif name == "DISCLOSURE_TRI_RIGHT":
            d.polygon([(cx - 2 * S, cy - 4 * S), (cx - 2 * S, cy + 4 * S), (cx + 3 * S, cy)],
                      fill=color)
        else:   # an icon this tool has no picture for: a small square
            d.rectangle((cx - 4 * S, cy - 4 * S, cx + 4 * S, cy + 4 * S), outline=color, width=S)

    def chevron(self, cx, cy, color):
        if self.draw is not None:
            self.draw.line((cx - 3 * S, cy - 1.5 * S, cx, cy + 1.5 * S, cx + 3 * S, cy - 1.5 * S),
                           fill=color, width=S)

    def checkbox(self, x, cy, on, active):
        size = 14 * S
        box = (x, cy - size // 2, x + size, cy + size // 2)
        wcol = self.t.w["option"]
        self.widget(box, wcol, active, selected=on)
        if on and self.draw is not None:
            c = self.fade(_rgb(wcol.item), active)
            self.draw.line((x + 3 * S, cy, x + 6 * S, cy + 3 * S, x + 11 * S, cy - 3 * S),
                           fill=c, width=S + 1)
        return size

    # -- estimating widths (a row's items share its width in proportion, like Blender) ----------
    def estimate(self, item):
        """(width, fixed): icon-only buttons are fixed at one unit."""
        if isinstance(item, Operator):
            if item.label == "" and item.icon != "NONE":
                return UNIT, True
            return self.text_w(item.label) + (UNIT if item.icon != "NONE" else 0) + UNIT, False
        if isinstance(item, Label):
            return self.text_w(item.text) + (UNIT if item.icon != "NONE" else 0) + S * 4, False
        if isinstance(item, Prop):
            return self.text_w(item.label) + 4 * UNIT, False
        if isinstance(item, Separator):
            return 0.3 * UNIT, True
        if isinstance(item, Layout):
            if item.kind == "row":
                return sum(self.estimate(i)[0] for i in item.items), False
            return max((self.estimate(i)[0] for i in item.items), default=0), False
        return UNIT, False

    # -- layout --------------------------------------------------------------------------------
    def place(self, node, x, y, w):
        """Lay out (and paint) ``node`` at (x, y) in width ``w``; returns its height."""
        if isinstance(node, Layout):
            if node.kind == "box":
                return self.place_box(node, x, y, w)
            if node.kind in ("row", "split") and node.items:
                return self.place_row(node, x, y, w)
            return self.place_column(node, x, y, w)
        h = round(UNIT * node.scale_y)
        if isinstance(node, Separator):
            return round(0.3 * UNIT * node.factor)
        if isinstance(node, Prop):
            if node.heading and not node.use_property_split:   # the heading as a label above
                self.put_text(x + 2 * S, y + UNIT / 2, node.heading,
                              self.fade(self.t.text, node.active))
                y += UNIT + SPACE_Y
                self.paint_prop(node, x, y, w, h)
                return h + UNIT + SPACE_Y
            self.paint_prop(node, x, y, w, h)
        elif isinstance(node, Operator):
            self.paint_operator(node, (x, y, x + w, y + h))
        elif isinstance(node, Label):
            self.paint_label(node, x, y, w, h)
        return h

    def place_column(self, node, x, y, w):
        gap = 0 if node.align else (TEMPLATE_SPACE if node.kind == "root" else SPACE_Y)
        y0 = y
        n = len(node.items)
        for k, item in enumerate(node.items):
            self._corners = self._align_corners(node, k, n, vertical=True)
            y += self.place(item, x, y, w)
            if k < n - 1:
                y += gap
        return y - y0

    def place_row(self, node, x, y, w):
        gap = 0 if node.align else SPACE_X
        items = node.items
        est = [self.estimate(i) for i in items]
        free = w - gap * (len(items) - 1) - sum(e for e, fixed in est if fixed)
        flex = sum(e for e, fixed in est if not fixed) or 1.0
        if node.kind == "split" and node.options.get("factor"):
            f = node.options["factor"]
            widths = [w * f] + [(w * (1 - f)) / max(1, len(items) - 1)] * (len(items) - 1)
        else:
            widths = [e if fixed else free * e / flex for e, fixed in est]
        h, cx = 0, x
        for k, (item, iw) in enumerate(zip(items, widths)):
            self._corners = self._align_corners(node, k, len(items), vertical=False)
            x1 = round(cx + iw) if k < len(items) - 1 else x + w
            h = max(h, self.place(item, round(cx), y, x1 - round(cx)))
            cx = x1 + gap
        return h

    _corners = (True, True, True, True)

    @staticmethod
    def _align_corners(node, k, n, vertical):
        """Rounded corners (tl, tr, br, bl) of the k-th of n joined buttons."""
        if not node.align or n == 1:
            return (True, True, True, True)
        first, last = k == 0, k == n - 1
        if vertical:
            return (first, first, last, last)
        return (first, last, last, first)

    def place_box(self, node, x, y, w):
        inner_h = self._measure(node, x + BOX_SPACE, w - 2 * BOX_SPACE)
        h = inner_h + 2 * BOX_SPACE
        if self.draw is not None:
            wcol = self.t.w["box"]
            r = round(self.t.round * UNIT * 0.5)
            self.draw.rounded_rectangle((x, y, x + w, y + h), radius=r,
                                        fill=_over(self.t.panel, _rgba(wcol.inner)),
                                        outline=_over(self.t.panel, _rgba(wcol.outline)),
                                        width=max(1, S // 2))
        self.place_column(node, x + BOX_SPACE, y + BOX_SPACE, w - 2 * BOX_SPACE)
        return h

    def _measure(self, node, x, w):
        saved, self.draw = self.draw, None
        try:
            return self.place_column(node, x, 0, w)
        finally:
            self.draw = saved

    # -- items ---------------------------------------------------------------------------------
    def paint_label(self, item, x, y, w, h, right_align=False):
        cy = y + h / 2
        color = self.fade(self.t.text, item.active)
        tx = x + 2 * S
        if item.icon != "NONE":
            self.icon(item.icon, x + UNIT / 2, cy, self.fade(self.t.info, item.active))
            tx = x + UNIT + S
        self.put_text(tx, cy, self.fit(item.text, x + w - tx), color)

    def paint_operator(self, item, box):
        x0, y0, x1, y1 = box
        cy = (y0 + y1) / 2
        self.widget(box, self.t.w["tool"], item.active, self._corners)
        color = self.fade(_rgb(self.t.w["tool"].text), item.active)
        text = item.label
        if not text:
            self.icon(item.icon, (x0 + x1) / 2, cy, color)
            return
        icon_w = UNIT if item.icon != "NONE" else 0
        text = self.fit(text, x1 - x0 - icon_w - 2 * S * 4)
        total = self.text_w(text) + icon_w
        sx = (x0 + x1 - total) / 2
        if icon_w:
            self.icon(item.icon, sx + UNIT / 2 - 2 * S, cy, color)
        self.put_text(sx + icon_w, cy, text, color)

    def paint_prop(self, item, x, y, w, h):
        cy = y + h / 2
        active = item.active
        text = self.fade(self.t.text, active)
        if item.use_property_split:
            split = round(x + w * SPLIT)
            left = item.heading if (item.type == "BOOLEAN" or not item.label) else item.label
            pad = 5 * S
            self.put_text(split - pad, cy, self.fit(left, split - x - pad), text, anchor="rm")
            x, w = split, x + w - split
            if item.type == "BOOLEAN":
                size = self.checkbox(x, cy, bool(item.value), active)
                self.put_text(x + size + 5 * S, cy, self.fit(item.label, w - size - 5 * S), text)
                return
            self.paint_field(item, (x, y, x + w, y + h), None)
            return
        if item.type == "BOOLEAN":
            size = self.checkbox(x, cy, bool(item.value), active)
            self.put_text(x + size + 5 * S, cy, self.fit(item.label, w - size - 5 * S), text)
            return
        self.paint_field(item, (x, y, x + w, y + h), item.label)

    def paint_field(self, item, box, name):
        """The value's button: a dropdown for enums, a text field, a number field."""
        x0, y0, x1, y1 = box
        cy = (y0 + y1) / 2
        active = item.active
        if item.type == "ENUM":
            wcol = self.t.w["menu"]
            self.widget(box, wcol, active, self._corners)
            color = self.fade(_rgb(wcol.text), active)
            shown = item.display if name is None else f"{name}: {item.display}"
            self.put_text(x0 + 6 * S, cy, self.fit(shown, x1 - x0 - 6 * S - UNIT), color)
            self.chevron(x1 - UNIT / 2, cy, color)
        elif item.type == "STRING":
            wcol = self.t.w["text"]
            self.widget(box, wcol, active, self._corners)
            color = self.fade(_rgb(wcol.text), active)
            self.put_text(x0 + 6 * S, cy, self.fit(item.display, x1 - x0 - 12 * S, "right"), color)
        else:
            wcol = self.t.w["num"]
            self.widget(box, wcol, active, self._corners)
            color = self.fade(_rgb(wcol.text), active)
            if name is None:    # split: the value alone, centred
                self.put_text((x0 + x1) / 2, cy, self.fit(item.display, x1 - x0 - 8 * S, "right"),
                              color, anchor="mm")
            else:
                self.put_text(x0 + 6 * S, cy, name, color)
                self.put_text(x1 - 6 * S, cy, item.display, color, anchor="rm")

    # -- panels --------------------------------------------------------------------------------
    def panel_header(self, x, y, w, label, open_, sub):
        if self.draw is not None:
            fill = self.t.sub if sub else self.t.header
            r = round(self.t.round * UNIT * 0.5)
            self.draw.rounded_rectangle((x, y, x + w, y + PANEL_HEADER), radius=r, fill=fill,
                                        corners=(True, True, not open_, not open_))
            self.icon("DISCLOSURE_TRI_DOWN" if open_ else "DISCLOSURE_TRI_RIGHT",
                      x + 12 * S, y + PANEL_HEADER / 2, self.t.title)
            self.put_text(x + 22 * S, y + PANEL_HEADER / 2, label, self.t.title)
            if not sub:   # the drag handle
                for i in range(3):
                    for j in range(2):
                        cx, cy = x + w - 14 * S + j * 4 * S, y + PANEL_HEADER / 2 + (i - 1) * 4 * S
                        self.draw.ellipse((cx - S, cy - S, cx + S, cy + S),
                                          fill=self.fade(self.t.title, False, self.t.header))
        return PANEL_HEADER

    def place_panel(self, panel, x, y, w, open_children=()):
        """The main panel (open), its content, then its sub-panels (open if in
        ``open_children``); returns the height."""
        root = record_panel(panel["cls"])
        body = self._measure(root, x + PANEL_PAD, w - 2 * PANEL_PAD)
        subs = []
        for child in panel["children"]:
            croot = record_panel(child["cls"]) if child["label"] in open_children else None
            ch = (self._measure(croot, x + SUB_PAD, w - 2 * SUB_PAD) + 2 * TEMPLATE_SPACE
                  if croot is not None else 0)
            subs.append((child, croot, ch))
        total = (PANEL_HEADER + TEMPLATE_SPACE + body + TEMPLATE_SPACE
                 + sum(PANEL_HEADER + ch + TEMPLATE_SPACE for _, _, ch in subs) + TEMPLATE_SPACE)
        if self.draw is not None:
            r = round(self.t.round * UNIT * 0.5)
            self.draw.rounded_rectangle((x, y, x + w, y + total), radius=r, fill=self.t.panel,
                                        outline=self.t.outline, width=max(1, S // 2))
        self.panel_header(x, y, w, panel["label"], True, False)
        cy = y + PANEL_HEADER + TEMPLATE_SPACE
        self.place_column(root, x + PANEL_PAD, cy, w - 2 * PANEL_PAD)
        cy += body + TEMPLATE_SPACE
        sx, sw = x + PANEL_PAD // 2, w - PANEL_PAD
        for child, croot, ch in subs:
            if self.draw is not None and croot is not None:
                self.draw.rectangle((sx, cy + PANEL_HEADER, sx + sw, cy + PANEL_HEADER + ch),
                                    fill=self.t.sub)
            self.panel_header(sx, cy, sw, child["label"], croot is not None, True)
            cy += PANEL_HEADER
            if croot is not None:
                self.place_column(croot, x + SUB_PAD, cy + TEMPLATE_SPACE, w - 2 * SUB_PAD)
                cy += ch
            cy += TEMPLATE_SPACE
        return total


def panel_tree(prefix="RADIOSITY_PT_render"):
    """The registered panel classes of one place: the main panel and its children in
    registration order."""
    from radiosity_baker.addon import panels
    main = next(c for c in panels.classes if c.bl_idname == prefix)
    children = [c for c in panels.classes if getattr(c, "bl_parent_id", "") == prefix]
    return {"cls": main, "label": main.bl_label,
            "children": [{"cls": c, "label": c.bl_label} for c in children]}


def clipped_texts(prefix, width, open_children=("Quality", "Lightmap", "Solver")):
    """The texts of the panels at ``prefix`` that would not fit at panel ``width``."""
    p = Painter(Theme())
    p.place_panel(panel_tree(prefix), 0, 0, width, open_children)
    return sorted(set(p.clipped))


def draw_panel_png(path, open_children=(), title="Properties › Render"):
    """Draw the Render panel (and its sub-panels) as Blender would into ``path``."""
    theme = Theme()
    p = Painter(theme)
    tree = panel_tree()
    w = PANEL_W
    region_w = PANEL_W + 2 * PANEL_MARGIN
    top = round(UNIT * 1.2)                     # a strip naming the editor
    h = p.place_panel(tree, PANEL_MARGIN, 0, w, open_children)
    words, lines, line = CAPTION.split(), [], ""
    for word in words:           # wrap the caption
        if p.text_w(line + " " + word, p.small) > region_w - 3 * PANEL_MARGIN and line:
            lines.append(line)
            line = word
        else:
            line = (line + " " + word).strip()
    lines.append(line)
    line_h = 12 * S
    caption_h = line_h * len(lines) + 2 * PANEL_MARGIN
    img = Image.new("RGB", (region_w, top + h + 2 * PANEL_MARGIN + caption_h), theme.region)
    p.draw = ImageDraw.Draw(img)
    p.draw.rectangle((0, 0, region_w, top), fill=_over(theme.region, (0, 0, 0, 40)))
    p.put_text(PANEL_MARGIN + 4 * S, top / 2, title, theme.text)
    p.place_panel(tree, PANEL_MARGIN, top + PANEL_MARGIN, w, open_children)
    cy = top + h + 2 * PANEL_MARGIN
    p.draw.rectangle((0, cy, region_w, img.height), fill=(24, 24, 24))
    for k, text in enumerate(lines):
        p.put_text(PANEL_MARGIN + 2 * S, cy + PANEL_MARGIN + (k + 0.5) * line_h, text,
                   (170, 170, 170), font=p.small)
    img.save(path)
    return sorted(set(p.clipped))


# =============================================================================================
# Baked scenes rendered with Cycles
# =============================================================================================
def look_at(obj, target):
    """Point a camera object at ``target`` (x, y, z)."""
    direction = Vector(target) - obj.location
    obj.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()


def add_camera(scene, location, target, lens=18.0):
    data = bpy.data.cameras.new("Camera")
    data.lens = lens
    cam = bpy.data.objects.new("Camera", data)
    cam.location = location
    scene.collection.objects.link(cam)
    look_at(cam, target)
    scene.camera = cam
    return cam


def baked_luminance(objects, name="Radiosity"):
    """Luminance of every corner of the baked colour attribute on ``objects``."""
    values = []
    for obj in objects:
        attr = obj.data.color_attributes.get(name)
        if attr is None:
            continue
        rgba = np.zeros(len(attr.data) * 4, np.float32)
        attr.data.foreach_get("color", rgba)
        values.append(rgba.reshape(-1, 4)[:, :3] @ np.array([0.2126, 0.7152, 0.0722]))
    return np.concatenate(values) if values else np.zeros(1)


def lightmap_luminance(report):
    """Luminance of every baked texel of the report's lightmap images."""
    values = []
    for name in report.lightmaps:
        img = bpy.data.images[name]
        px = np.zeros(img.size[0] * img.size[1] * img.channels, np.float32)
        img.pixels.foreach_get(px)
        px = px.reshape(-1, img.channels)
        values.append(px[:, :3] @ np.array([0.2126, 0.7152, 0.0722]))
    return np.concatenate(values) if values else np.zeros(1)


def auto_exposure(scene, luminance, percentile=50, target=0.25):
    """Set the exposure (stops) that maps the ``percentile`` of the surfaces' radiance to
    ``target`` (display-linear, Standard view transform: what ends above 1 clips, so lamps
    and their hot spots stay white); returns it."""
    lit = luminance[luminance > 0]
    level = float(np.percentile(lit, percentile)) if len(lit) else 1.0
    scene.view_settings.exposure = math.log2(target / level)
    return scene.view_settings.exposure


def room_scene(specs, materials):
    """Replace the file's content with a room of core specs, a black world, Cycles CPU."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    objects = demo.build_specs(specs, materials)
    demo.black_world(scene)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    return scene, objects


def bake(scene, name, **kwargs):
    t = time.perf_counter()
    report = radiosity_baker.bake(scene, material_hookup=True, **kwargs)
    print(f"docs_pictures: {name}: bake {time.perf_counter() - t:.1f} s — {report.summary()}")
    for w in report.warnings:
        print(f"docs_pictures: {name}: warning: {w}")
    return report


def render(scene, path, args):
    t = time.perf_counter()
    demo.render_png(scene, path, resolution=args.resolution, samples=args.samples)
    print(f"docs_pictures: {os.path.basename(path)}: render {time.perf_counter() - t:.1f} s "
          f"({args.resolution} px, {args.samples} samples, exposure "
          f"{scene.view_settings.exposure:+.2f})")


def scene_cornell(args, out):
    """The Cornell box, colour attributes, default (Medium) quality; returns its scene for
    the panel picture (its last report)."""
    objects = demo.cornell_scene()
    scene = bpy.context.scene
    bake(scene, "cornell")
    auto_exposure(scene, baked_luminance([o for o in objects if o.name != "Light"]), 95, 0.85)
    render(scene, os.path.join(out, "scene_cornell.png"), args)
    return scene


def _hide_originals(scene, objects):
    for obj in objects:
        obj.hide_render = True


def _wireframe(materials):
    """Darken the element edges in the display nodes the bake added (a 1 px Wireframe node;
    Cycles triangulates, so n-gons show their diagonals too)."""
    from radiosity_baker.operators.adapter import NODE_PREFIX
    for mat in materials:
        tree = mat.node_tree
        emit = next((n for n in tree.nodes if n.bl_idname == "ShaderNodeEmission"
                     and n.name.startswith(NODE_PREFIX)), None)
        if emit is None or not emit.inputs["Color"].is_linked:
            continue
        source = emit.inputs["Color"].links[0].from_socket
        wire = tree.nodes.new("ShaderNodeWireframe")
        wire.use_pixel_size = True
        wire.inputs["Size"].default_value = 1.0
        mix = tree.nodes.new("ShaderNodeMix")
        mix.data_type = "RGBA"
        mix.blend_type = "MULTIPLY"
        inputs = {s.identifier: s for s in mix.inputs}   # several sockets are named "A"
        tree.links.new(wire.outputs["Fac"], inputs["Factor_Float"])
        tree.links.new(source, inputs["A_Color"])
        inputs["B_Color"].default_value = (0.45, 0.45, 0.45, 1.0)
        result = next(s for s in mix.outputs if s.identifier == "Result_Color")
        tree.links.new(result, emit.inputs["Color"])


#: A camera in a corner of the 3 × 3 × 2.4 m rooms, high up, looking at the boxes.
ROOM_CAMERA = dict(location=(2.6, 0.4, 2.1), target=(1.3, 1.75, 0.35), lens=18.0)


def scene_shadow_room(args, out):
    """Two boxes under a small lamp; refined copies (colour attributes at element resolution)
    so the adaptive subdivision along the shadows shows; a second picture draws the elements'
    edges."""
    specs, materials = demo_scenes.shadow_room(4, 4)
    scene, objects = room_scene(specs, materials)
    add_camera(scene, **ROOM_CAMERA)
    report = bake(scene, "shadow room", output="REFINED_COPY", max_depth=args.shadow_depth)
    print(f"docs_pictures: shadow room: elements per level {report.element_levels}")
    _hide_originals(scene, objects)
    copies = [scene.objects[n] for n in report.objects]
    auto_exposure(scene, baked_luminance([o for o in copies if not o.name.startswith("Lamp")]))
    render(scene, os.path.join(out, "scene_shadow_room.png"), args)
    _wireframe([m for m in bpy.data.materials if m.name != "Lamp"])
    render(scene, os.path.join(out, "scene_shadow_room_elements.png"), args)


def scene_lightmap_room(args, out):
    """The lightmap demo room (every wall one quad, an area light; its own camera):
    lightmaps."""
    demo.lightmap_room_scene()
    scene = bpy.context.scene
    report = bake(scene, "lightmap room", output="LIGHTMAP")
    auto_exposure(scene, lightmap_luminance(report))
    render(scene, os.path.join(out, "scene_lightmap_room.png"), args)


def scene_bright_room(args, out):
    """The shadow room with every surface at ρ = 0.9: light that takes many bounces, with
    overshooting (colour attributes on 8 × 8 grids)."""
    specs, materials = demo_scenes.bright_room(0.9, 8)
    scene, objects = room_scene(specs, materials)
    add_camera(scene, **ROOM_CAMERA)
    bake(scene, "bright room")
    auto_exposure(scene, baked_luminance([o for o in objects if o.name != "Lamp"]))
    render(scene, os.path.join(out, "scene_bright_room.png"), args)


def panels(scene, out):
    """panel.png (after the Cornell bake: its report) and panel_subpanels.png."""
    props = scene.radiosity
    report_text = props.last_report
    clipped = draw_panel_png(os.path.join(out, "panel.png"))
    print(f"docs_pictures: panel.png (report: {json.loads(props.last_report or '{}').get('total_seconds', 0):.2f} s bake)")
    props.output = "LIGHTMAP"
    props.last_report = ""
    clipped += draw_panel_png(os.path.join(out, "panel_subpanels.png"),
                              open_children=("Quality", "Lightmap", "Solver"))
    print("docs_pictures: panel_subpanels.png")
    for text in sorted(set(clipped)):
        print(f"docs_pictures: text clipped in the Render panel (too long): {text!r}")
    sidebar = set()
    for report in (report_text, ""):       # the sidebar at its default width
        props.last_report = report
        for output in ("ATTRIBUTE", "LIGHTMAP"):
            props.output = output
            sidebar |= set(clipped_texts("RADIOSITY_PT_sidebar", SIDEBAR_W - 2 * PANEL_MARGIN))
    for text in sorted(sidebar):
        print(f"docs_pictures: text clipped in the 3D View sidebar at its default width "
              f"({SIDEBAR_W // S} px): {text!r}")


def scene_progressive(args, out, marks=(1.0, 0.2, 0.05)):
    """progressive.png: what the live preview shows as the Cornell box converges — the
    partial result when the unshot fraction first falls below each of ``marks``, and the
    final bake — all at one exposure (the final result's)."""
    from radiosity_baker.operators import adapter, api
    objects = demo.cornell_scene()
    scene = bpy.context.scene
    bake(scene, "progressive (for the exposure)")
    exposure = auto_exposure(scene, baked_luminance([o for o in objects if o.name != "Light"]),
                             95, 0.85)
    radiosity_baker.clear(scene)
    scene.view_settings.exposure = exposure
    res = max(160, args.resolution // 2)
    job = api.BakeJob(scene, solver="PROGRESSIVE")
    frames, hooked, t = [], False, time.perf_counter()
    pending = list(marks)

    def frame(label):
        path = os.path.join(out, f"_progressive_{len(frames)}.png")
        demo.render_png(scene, path, resolution=res, samples=args.samples)
        frames.append((path, label))

    while job.step():
        u = job.unshot_fraction
        if pending and u is not None and u <= pending[0]:
            while pending and u <= pending[0]:
                pending.pop(0)
            job.preview()
            if not hooked:
                adapter.hook_materials([o for o in objects], "Radiosity")
                hooked = True
            shots = job.message.split(",")[0].split()[1]      # "shot 104 patches, …"
            frame(f"{shots} shots, {u:.0%} unshot")
    report = job.finish()
    frame(f"final: {report.shots} shots, {report.unshot_fraction:.0%}")
    print(f"docs_pictures: progressive: {len(frames)} frames in {time.perf_counter() - t:.1f} s")
    images = [Image.open(p).convert("RGB") for p, _ in frames]
    w, h = images[0].size
    pad, text_h = 8, 28
    sheet = Image.new("RGB", (len(images) * (w + pad) + pad, h + text_h + 2 * pad), (40, 40, 40))
    draw = ImageDraw.Draw(sheet)
    font = _font(13)
    for k, (img, (_, label)) in enumerate(zip(images, frames)):
        x = pad + k * (w + pad)
        sheet.paste(img, (x, pad))
        draw.text((x + 4, pad + h + 6), label, fill=(230, 230, 230), font=font)
    sheet.save(os.path.join(out, "progressive.png"))
    for p, _ in frames:
        os.remove(p)
    print("docs_pictures: progressive.png")


def _trapped_room():
    """A 3 × 3 × 2.4 m room with a luminaire box flush with its ceiling (its bottom the
    emitting panel, its back lighting the closed box) and a panel hung 1 mm in front of a wall:
    both light what they are pressed against as well as the room."""
    from radiosity_baker.core.demo_scenes import grid_quad, room_walls
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    demo.black_world(scene)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    wall = demo.new_material("Wall", (0.6, 0.6, 0.6))
    lamp = demo.new_material("Lamp", (0.0, 0.0, 0.0), emission=(1.0, 0.95, 0.85), strength=12.0)
    housing = demo.new_material("Housing", (0.75, 0.75, 0.75))
    for name, corners in room_walls((3.0, 3.0, 2.4)).items():
        demo.mesh_object(name, *grid_quad(np.asarray(corners, float), 6, 6), wall)
    x0, x1, y0, y1, z0, z1 = 1.1, 1.9, 1.1, 1.9, 2.34, 2.4
    verts = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0),
             (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)]
    faces = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    box = demo.mesh_object("Luminaire", np.array(verts), np.array(faces), housing)
    box.data.materials.append(lamp)
    box.data.polygons[0].material_index = 1
    x = 3.0 - 0.001
    demo.mesh_object("Panel", np.array([(x, 1.0, 0.9), (x, 1.0, 1.6), (x, 2.0, 1.6), (x, 2.0, 0.9)]),
                     np.array([[0, 1, 2, 3]]), lamp)
    add_camera(scene, location=(0.25, 0.3, 1.5), target=(2.6, 1.9, 1.3), lens=16.0)
    return scene


def scene_trapped(args, out):
    """trapped_light.png: the trapped-light room baked to colour attributes and to lightmaps
    (shown by the display hookup) beside Cycles' own path-traced render of the same file, at
    one exposure."""
    scene = _trapped_room()
    bake(scene, "trapped light")
    walls = [o for o in scene.objects if o.type == "MESH" and o.name not in ("Panel", "Luminaire")]
    auto_exposure(scene, baked_luminance(walls))
    ours = os.path.join(out, "_trapped_ours.png")
    render(scene, ours, args)
    radiosity_baker.clear(scene)
    bake(scene, "trapped light (lightmaps)", output="LIGHTMAP")
    lightmap = os.path.join(out, "_trapped_lightmap.png")
    render(scene, lightmap, args)
    radiosity_baker.clear(scene)             # the user's own materials again: Cycles' render
    theirs = os.path.join(out, "_trapped_cycles.png")
    t = time.perf_counter()
    c = scene.cycles
    c.samples, c.max_bounces, c.diffuse_bounces, c.use_denoising = 4 * args.samples, 16, 16, True
    scene.render.filepath = theirs
    bpy.ops.render.render(write_still=True, scene=scene.name)
    print(f"docs_pictures: Cycles render {time.perf_counter() - t:.1f} s ({c.samples} samples, "
          "16 bounces, denoised)")
    images = [Image.open(p).convert("RGB") for p in (ours, lightmap, theirs)]
    w, h = images[0].size
    pad, text_h = 8, 28
    sheet = Image.new("RGB", (3 * (w + pad) + pad, h + text_h + 2 * pad), (40, 40, 40))
    draw = ImageDraw.Draw(sheet)
    font = _font(13)
    for k, (img, label) in enumerate(zip(images, ("Radiosity Baker: colour attributes",
                                                  "Radiosity Baker: lightmaps",
                                                  "Cycles render"))):
        x = pad + k * (w + pad)
        sheet.paste(img, (x, pad))
        draw.text((x + 4, pad + h + 6), label, fill=(230, 230, 230), font=font)
    sheet.save(os.path.join(out, "trapped_light.png"))
    for p in (ours, lightmap, theirs):
        os.remove(p)
    print("docs_pictures: trapped_light.png")


SCENES = {"shadow": scene_shadow_room, "lightmap": scene_lightmap_room,
          "bright": scene_bright_room, "progressive": scene_progressive,
          "trapped": scene_trapped}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--only", choices=["panels", "scenes", "cornell", *SCENES],
                   help="some of the pictures: the panels, the renders, or one render")
    p.add_argument("--resolution", type=int, default=400, help="render size in pixels")
    p.add_argument("--samples", type=int, default=32, help="Cycles samples per pixel")
    p.add_argument("--shadow-depth", type=int, default=4,
                   help="subdivision depth of the shadow room (3: coarser shadows, a third of the time)")
    p.add_argument("--out", default=os.path.join(ROOT, "docs"), help="folder to write into")
    args = p.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    radiosity_baker.register()
    try:
        if args.only in (None, "panels", "scenes", "cornell"):
            if args.only == "panels":      # the report only: no render
                demo.cornell_scene()
                scene = bpy.context.scene
                bake(scene, "cornell (for the panel's report)")
            else:
                scene = scene_cornell(args, args.out)
            if args.only in (None, "panels"):
                panels(scene, args.out)
        for name, make in SCENES.items():
            if args.only in (None, "scenes", name):
                make(args, args.out)
    finally:
        radiosity_baker.unregister()
    print(f"docs_pictures: done in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
