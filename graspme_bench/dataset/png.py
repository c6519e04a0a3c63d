"""A minimal PNG encoder on the standard library's zlib.

Pillow's wheels bundle their own zlib build (zlib-ng in recent releases), whose compressed
bytes differ between versions; the official splits must be byte-identical from a fresh
install, so we write the PNGs ourselves: no filter, zlib level 1 (fast, and about the size of
Pillow's level 1). Any PNG reader decodes them.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

LEVEL = 1
_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of an [H, W, 3] uint8 (RGB), [H, W] uint8 or [H, W] uint16 (grey) array."""
    a = np.asarray(image)
    h, w = a.shape[:2]
    if a.dtype == np.uint16 and a.ndim == 2:
        bit_depth, color_type, sample = 16, 0, np.dtype(">u2")
    elif a.dtype == np.uint8 and a.ndim == 2:
        bit_depth, color_type, sample = 8, 0, np.dtype(np.uint8)
    elif a.dtype == np.uint8 and a.ndim == 3 and a.shape[2] == 3:
        bit_depth, color_type, sample = 8, 2, np.dtype(np.uint8)
    else:
        raise ValueError(f"cannot encode an array of shape {a.shape} and type {a.dtype}")
    # Each scanline: a filter byte (0: none), then the row's samples, big-endian; written in
    # one pass into one buffer.
    row_bytes = a[0].size * sample.itemsize
    scanlines = np.zeros((h, 1 + row_bytes), np.uint8)
    scanlines[:, 1:].view(sample).reshape(a.shape)[...] = a
    header = struct.pack(">IIBBBBB", w, h, bit_depth, color_type, 0, 0, 0)
    return (_SIGNATURE + _chunk(b"IHDR", header)
            + _chunk(b"IDAT", zlib.compress(scanlines.tobytes(), LEVEL)) + _chunk(b"IEND", b""))
