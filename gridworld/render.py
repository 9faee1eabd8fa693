"""Drawing grid frames: a text frame for terminals and an RGB array for GIFs.

Both tasks describe a frame as a [H, W] array of small integer codes (one per
cell kind); these two functions turn it into text or pixels, so the envs keep
only the mapping from their state to codes.
"""

from __future__ import annotations

import numpy as np


def text_frame(codes: np.ndarray, chars: str, header: str = "") -> str:
    """Rows of characters, ``chars[code]`` per cell, with an optional header line."""
    lines = ["".join(chars[c] for c in row) for row in codes]
    return "\n".join(([header] if header else []) + lines) + "\n"


def rgb_frame(codes: np.ndarray, palette: np.ndarray, cell_px: int = 16) -> np.ndarray:
    """An RGB image [H*cell_px, W*cell_px, 3] uint8 with a 1-pixel grid line.

    Args:
        codes: [H, W] int cell codes.
        palette: [K, 3] uint8 colour of each code.
        cell_px: side of one cell in pixels.
    """
    img = np.asarray(palette, dtype=np.uint8)[codes]
    img = np.repeat(np.repeat(img, cell_px, axis=0), cell_px, axis=1)
    img[::cell_px, :, :] = 40  # grid lines keep neighbouring cells apart in a GIF
    img[:, ::cell_px, :] = 40
    return img
