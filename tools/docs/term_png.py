"""Render a `tmux capture-pane -e -p` capture to PNG, cell by cell on a fixed
grid (so box drawing and braille line up, which a browser's font fallback
does not): `python3 tools/docs/term_png.py CAPTURE OUT.png COLS ROWS`.
Needs pyte and Pillow (PyPI) and the DejaVu fonts (Debian fonts-dejavu-core).
Made docs/img/monitor.png; see docs/monitor.md "The screenshot"."""
import sys
import pyte
from PIL import Image, ImageDraw, ImageFont

src, dst, cols, rows = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
screen = pyte.Screen(cols, rows)
stream = pyte.Stream(screen)
text = open(src, encoding="utf-8").read().replace("\n", "\r\n")
stream.feed(text)
mono = ImageFont.truetype("/usr/share/fonts/truetype/dejavu/DejaVuSansMono.ttf", 14)
bold = ImageFont.truetype("/usr/share/fonts/truetype/dejavu/DejaVuSansMono-Bold.ttf", 14)
wide = ImageFont.truetype("/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf", 14)
cw, ch = 8.5, 17
img = Image.new("RGB", (int(cols * cw) + 8, rows * ch + 8), (24, 24, 24))
d = ImageDraw.Draw(img)
named = {"default": (220, 220, 220), "black": (0, 0, 0), "red": (220, 80, 80), "green": (110, 200, 110),
         "brown": (220, 200, 90), "yellow": (230, 210, 90), "blue": (100, 140, 230), "magenta": (210, 110, 210),
         "cyan": (90, 200, 210), "white": (240, 240, 240)}
def color(c, default):
    if c == "default":
        return default
    if c in named:
        return named[c]
    try:
        return tuple(int(c[i:i + 2], 16) for i in (0, 2, 4))
    except Exception:
        return default
for y in range(rows):
    line = screen.buffer[y]
    for x in range(cols):
        cell = line[x]
        fg = color(cell.fg, (220, 220, 220))
        bg = color(cell.bg, (24, 24, 24))
        if cell.reverse:
            fg, bg = bg, fg
        px, py = 4 + x * cw, 4 + y * ch
        if bg != (24, 24, 24):
            d.rectangle([px, py, px + cw, py + ch], fill=bg)
        c = cell.data
        if not c.strip():
            continue
        f = bold if cell.bold else mono
        if 0x2800 <= ord(c) <= 0x28FF:
            f = wide
        d.text((px, py), c, font=f, fill=fg)
img.save(dst, optimize=True)
