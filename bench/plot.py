"""Log-log scatter panels as PNG without matplotlib (a 3×5 pixel font, lines, an 8-bit PNG
writer): the benchmark pictures in docs/."""
import numpy as np

import struct
import zlib

_FONT = {  # 3×5 glyphs, rows top to bottom, bits left to right
    "0": "111101101101111", "1": "010110010010111", "2": "111001111100111", "3": "111001111001111",
    "4": "101101111001001", "5": "111100111001111", "6": "111100111101111", "7": "111001001001001",
    "8": "111101111101111", "9": "111101111001111", "-": "000000111000000", ".": "000000000000010",
    "=": "000111000111000", " ": "000000000000000", "(": "001010010010001", ")": "100010010010100",
    "A": "010101111101101", "B": "110101110101110", "C": "011100100100011", "D": "110101101101110",
    "E": "111100110100111", "H": "101101111101101", "I": "111010010010111", "K": "101110100110101",
    "L": "100100100100111", "M": "101111111101101", "N": "110101101101101", "O": "010101101101010",
    "P": "110101110100100", "R": "110101110101101", "S": "011100010001110", "T": "111010010010010",
    "U": "101101101101111", "V": "101101101101010", "X": "101101010101101", "Y": "101101010010010",
    "/": "001001010100100",
}
# Letters added later.
_FONT.update({"F": "111100110100100", "G": "111100101101111", "W": "101101101111101",
              "J": "001001001101111", "Q": "111101101111001", "Z": "111001010100111"})


def _text(img, x, y, s, colour=(0, 0, 0), scale=2):
    for ch in s.upper():
        glyph = _FONT.get(ch, _FONT[" "])
        for k, bit in enumerate(glyph):
            if bit == "1":
                r, c = divmod(k, 3)
                img[y + r * scale:y + (r + 1) * scale, x + c * scale:x + (c + 1) * scale] = colour
        x += 4 * scale


def _line(img, x0, y0, x1, y1, colour):
    n = int(max(abs(x1 - x0), abs(y1 - y0))) + 1
    xs = np.round(np.linspace(x0, x1, n)).astype(int)
    ys = np.round(np.linspace(y0, y1, n)).astype(int)
    ok = (xs >= 0) & (xs < img.shape[1]) & (ys >= 0) & (ys < img.shape[0])
    img[ys[ok], xs[ok]] = colour


def write_png(path, img):
    """Write an (h, w, 3) uint8 image as an 8-bit RGB PNG."""
    h, w, _ = img.shape
    raw = b"".join(b"\x00" + img[r].tobytes() for r in range(h))

    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
                + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))


PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
           (140, 86, 75)]


def log_axes(img, ox, oy, pw, ph, tx, ey):
    """A log-log panel at (ox, oy) of pw × ph pixels over decades ``tx`` (x) and ``ey`` (y):
    grey decade lines with "1E<d>" labels and a black frame. Returns px(x, y) → pixel (float)."""
    def px(x, y):
        u = (np.log10(x) - tx[0]) / (tx[1] - tx[0])
        v = (np.log10(max(abs(y), 1e-12)) - ey[0]) / (ey[1] - ey[0])
        return ox + u * pw, oy + (1 - v) * ph
    for d in range(int(tx[0]), int(tx[1]) + 1):
        x, _ = px(10.0 ** d, 1.0)
        _line(img, x, oy, x, oy + ph, (225, 225, 225))
        _text(img, int(x) - 12, oy + ph + 6, f"1E{d}")
    for d in range(int(ey[0]), int(ey[1]) + 1):
        _, y = px(1.0, 10.0 ** d)
        _line(img, ox, y, ox + pw, y, (225, 225, 225))
        _text(img, ox - 44 if d < 0 else ox - 36, int(y) - 5, f"1E{d}")
    for a, b, c, d in ((0, 0, pw, 0), (0, ph, pw, ph), (0, 0, 0, ph), (pw, 0, pw, ph)):
        _line(img, ox + a, oy + b, ox + c, oy + d, (0, 0, 0))
    return px


def loglog_panels(path, panels, xlabel, ylabel="REL. ERROR"):
    """panels: [(title, {series name: [(x, y), ...]})] → one PNG, panels side by side."""
    names = []
    for _, series in panels:
        names += [n for n in series if n not in names]
    colour = {n: PALETTE[k % len(PALETTE)] for k, n in enumerate(names)}
    pw, ph, ml, mt, mb, mr = 420, 300, 70, 30, 44, 20
    width = len(panels) * (pw + ml + mr)
    per_row = max(1, width // 250)
    legend_h = 30 + 16 * (-(-len(names) // per_row))
    img = np.full((legend_h + ph + mt + mb, width, 3), 255, np.uint8)
    for s, (title, series) in enumerate(panels):
        xs = np.array([p[0] for pts in series.values() for p in pts], float)
        ys = np.maximum(np.array([p[1] for pts in series.values() for p in pts], float), 1e-12)
        tx = (np.floor(np.log10(xs.min())), np.ceil(np.log10(xs.max())))
        ey = (np.floor(np.log10(ys.min())), np.ceil(np.log10(ys.max())))
        if ey[1] - ey[0] < 1:
            ey = (ey[0], ey[0] + 1)
        if tx[1] - tx[0] < 1:
            tx = (tx[0], tx[0] + 1)
        ox, oy = s * (pw + ml + mr) + ml, legend_h + mt
        _text(img, ox, oy - 20, title)
        px = log_axes(img, ox, oy, pw, ph, tx, ey)
        _text(img, ox + pw - 8 * len(xlabel), oy + ph + 24, xlabel)
        for name, pts in series.items():
            q = [px(x, y) for x, y in pts]
            for (x0, y0), (x1, y1) in zip(q[:-1], q[1:]):
                _line(img, x0, y0, x1, y1, colour[name])
            for x, y in q:
                xi, yi = int(round(x)), int(round(y))
                img[max(yi - 3, 0):yi + 4, max(xi - 3, 0):xi + 4] = colour[name]
    _text(img, 20, 10, ylabel + " VS " + xlabel + " - LOG SCALES")
    for k, name in enumerate(names):
        x, y = 20 + (k % per_row) * 250, 28 + 16 * (k // per_row)
        img[y:y + 10, x:x + 10] = colour[name]
        _text(img, x + 16, y, name)
    write_png(path, img)
