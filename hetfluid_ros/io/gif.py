"""Animated GIF writing without an imaging library: an adaptive 256-colour palette and GIF LZW.

The palette is chosen once for the whole animation by median cut over the colours of all frames
(so the speed colours of the fluid, a few hundred at most, keep their own entries instead of
collapsing onto a fixed 3-3-2 grid: 248 speed shades became 13 there); each colour maps to its
nearest entry.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np


def adaptive_palette(frames, size: int = 256) -> np.ndarray:
    """(n <= size, 3) uint8: every colour if the frames hold no more than ``size``, else median
    cut: the box of colours with the widest channel range is split at that channel's
    pixel-weighted median until there are ``size`` boxes; each entry is its box's weighted mean."""
    colors, counts = _unique_colors(frames)
    if len(colors) <= size:
        return colors.astype(np.uint8)
    span = lambda b: np.ptp(colors[b], axis=0).max() if len(b) > 1 else -1  # noqa: E731
    boxes = [np.arange(len(colors))]
    spans = [span(boxes[0])]
    while len(boxes) < size:
        k = int(np.argmax(spans))
        if spans[k] <= 0:
            break
        box = boxes.pop(k)
        spans.pop(k)
        channel = int(np.argmax(np.ptp(colors[box], axis=0)))
        box = box[np.argsort(colors[box, channel], kind="stable")]
        cum = np.cumsum(counts[box])
        cut = int(np.clip(np.searchsorted(cum, cum[-1] / 2.0), 0, len(box) - 2)) + 1
        boxes += [box[:cut], box[cut:]]
        spans += [span(box[:cut]), span(box[cut:])]
    return np.array([np.average(colors[b], axis=0, weights=counts[b]) for b in boxes]).round().astype(np.uint8)


def _unique_colors(frames) -> tuple[np.ndarray, np.ndarray]:
    packed = np.concatenate([_pack(f).ravel() for f in frames])
    keys, counts = np.unique(packed, return_counts=True)
    return np.stack([keys >> 16, (keys >> 8) & 255, keys & 255], 1).astype(np.int64), counts


def _pack(rgb: np.ndarray) -> np.ndarray:
    rgb = rgb.astype(np.int64)
    return (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]


def quantize(rgb: np.ndarray, palette: np.ndarray) -> np.ndarray:
    """RGB -> indices of the nearest palette entry (squared RGB distance)."""
    keys, inverse = np.unique(_pack(rgb).ravel(), return_inverse=True)
    colors = np.stack([keys >> 16, (keys >> 8) & 255, keys & 255], 1).astype(np.int64)
    pal = palette.astype(np.int64)
    nearest = np.empty(len(colors), np.uint8)
    for i in range(0, len(colors), 4096):  # 4096 x 256 distances at a time
        d = ((colors[i:i + 4096, None, :] - pal[None, :, :]) ** 2).sum(axis=2)
        nearest[i:i + 4096] = np.argmin(d, axis=1)
    return nearest[inverse.ravel()].reshape(rgb.shape[:2])


def palette_332() -> np.ndarray:
    """The fixed 3-3-2 palette (8 reds x 8 greens x 4 blues): the old default, kept as a baseline."""
    i = np.arange(256)
    r, g, b = (i >> 5) & 7, (i >> 2) & 7, i & 3
    return np.stack([r * 255 // 7, g * 255 // 7, b * 255 // 3], 1).astype(np.uint8)


def write_gif(path, frames, delay_cs: int = 8, palette: np.ndarray | None = None) -> np.ndarray:
    """An animated, looping GIF89a with one global 256-entry colour table (default: the adaptive
    palette of all frames); returns the palette used."""
    if palette is None:
        palette = adaptive_palette(frames)
    table = np.zeros((256, 3), np.uint8)
    table[:len(palette)] = palette
    h, w, _ = frames[0].shape
    out = bytearray(b"GIF89a" + struct.pack("<HHBBB", w, h, 0xF7, 0, 0) + table.tobytes())
    out += b"\x21\xff\x0bNETSCAPE2.0\x03\x01\x00\x00\x00"  # loop forever
    for rgb in frames:
        out += b"\x21\xf9\x04" + struct.pack("<BHBB", 0, delay_cs, 0, 0)
        out += b"\x2c" + struct.pack("<HHHHB", 0, 0, w, h, 0)
        data = lzw_encode(quantize(rgb, palette).tobytes())
        out += b"\x08"
        for i in range(0, len(data), 255):
            block = data[i:i + 255]
            out += bytes([len(block)]) + block
        out += b"\x00"
    out += b"\x3b"
    Path(path).write_bytes(bytes(out))
    return palette


def lzw_encode(indices: bytes, min_code_size: int = 8) -> bytes:
    """GIF LZW (variable code width up to 12 bits, LSB-first packing)."""
    clear, end = 1 << min_code_size, (1 << min_code_size) + 1
    out = bytearray()
    bits = nbits = 0
    width = min_code_size + 1
    table: dict = {}
    next_code = end + 1

    def emit(code):
        nonlocal bits, nbits
        bits |= code << nbits
        nbits += width
        while nbits >= 8:
            out.append(bits & 0xFF)
            bits >>= 8
            nbits -= 8

    emit(clear)
    it = iter(indices)
    try:
        prefix = next(it)
    except StopIteration:
        emit(end)
        return bytes(out + (bytes([bits]) if nbits else b""))
    for px in it:
        key = (prefix << 8) | px
        code = table.get(key)
        if code is not None:
            prefix = code
            continue
        emit(prefix)
        if next_code < 4096:
            table[key] = next_code
            next_code += 1
            if next_code > (1 << width) and width < 12:
                width += 1
        else:
            emit(clear)
            table.clear()
            next_code = end + 1
            width = min_code_size + 1
        prefix = px
    emit(prefix)
    emit(end)
    if nbits:
        out.append(bits & 0xFF)
    return bytes(out)


def lzw_decode(data: bytes, min_code_size: int = 8) -> bytes:
    """Inverse of :func:`lzw_encode` (used by the tests to check GIF frames)."""
    clear, end = 1 << min_code_size, (1 << min_code_size) + 1
    pos = bits = nbits = 0
    width = min_code_size + 1
    table = [bytes([i]) for i in range(clear)] + [b"", b""]
    out = bytearray()
    prev = None
    while True:
        while nbits < width:
            bits |= data[pos] << nbits
            pos += 1
            nbits += 8
        code = bits & ((1 << width) - 1)
        bits >>= width
        nbits -= width
        if code == clear:
            table = table[:end + 1]
            width = min_code_size + 1
            prev = None
            continue
        if code == end:
            return bytes(out)
        if code < len(table):
            entry = table[code]
            if prev is not None:
                table.append(prev + entry[:1])
        else:
            entry = prev + prev[:1]
            table.append(entry)
        out += entry
        prev = entry
        if len(table) == (1 << width) and width < 12:
            width += 1
