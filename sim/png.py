"""A minimal PNG encoder (8- and 16-bit grey and RGB): byte-reproducible, no image library needed.

The BOP export writes its images with it; tests read them back with an independent decoder.
"""
from __future__ import annotations

import struct
import zlib

import numpy as np

# PNG colour types: 0 greyscale, 2 truecolour.
_COLOUR_TYPE = {1: 0, 3: 2}


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def encode_png(image: np.ndarray, level: int = 6) -> bytes:
    """PNG bytes of `image`: (H, W) or (H, W, 3), dtype uint8 or uint16 (stored big-endian).

    Rows use filter type 0 (none); zlib `level` trades size for speed.
    """
    image = np.asarray(image)
    if image.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"PNG images must be uint8 or uint16. Got {image.dtype}.")
    channels = 1 if image.ndim == 2 else image.shape[2] if image.ndim == 3 else 0
    if channels not in _COLOUR_TYPE or image.shape[0] < 1 or image.shape[1] < 1:
        raise ValueError(f"PNG images must be (H, W) or (H, W, 3). Got shape {image.shape}.")
    h, w = image.shape[:2]
    depth = 8 * image.dtype.itemsize
    rows = np.ascontiguousarray(image.astype(image.dtype.newbyteorder(">"), copy=False)).reshape(h, -1).view(np.uint8)
    raw = np.concatenate([np.zeros((h, 1), dtype=np.uint8), rows], axis=1).tobytes()
    header = struct.pack(">IIBBBBB", w, h, depth, _COLOUR_TYPE[channels], 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", header) + _chunk(b"IDAT", zlib.compress(raw, level))
            + _chunk(b"IEND", b""))


__all__ = ["encode_png"]
