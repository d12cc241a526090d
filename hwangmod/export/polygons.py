"""Masks as polygons, in the two conventions the target formats rasterise with.

* :func:`edge_polygons` (COCO): the exact outline of each piece along the pixel *edges* (pixel i spans
  [i, i + 1]); pycocotools rasterises such a polygon back to the same pixels. COCO polygons cannot carry
  holes (pieces are unioned), so a hole — a leaf seen through a gap in the fruit — is filled.
* :func:`yolo_polygon` (Ultralytics): one ring through the boundary pixels' *centres* at ``u + 0.5``
  (Ultralytics' ``polygon2mask`` truncates ``x * W`` to int32 and calls ``cv2.fillPoly``, which gives back
  pixel u exactly). Pieces and holes are joined into that one ring by zero-width bridges (there and back
  between the nearest points), as Ultralytics' own converters join pieces; a bridge's pixels are drawn by
  fillPoly, so a piece is kept only when it has more pixels than its bridge adds.

Coordinates in pixels, OpenCV image axes (x right, y down).
"""

from __future__ import annotations

import cv2
import numpy as np


def edge_polygons(mask: np.ndarray, offset=(0, 0)) -> list[list[int]]:
    """COCO polygons ``[[x1, y1, x2, y2, ...], ...]`` (one per outer piece) of a bool mask, on pixel edges
    (integers: every vertex of a pixel outline is a grid point).

    Traced on the mask upsampled ×2: an upsampled boundary pixel j lies on the edge ``(j + 1) // 2`` of the
    original grid. ``offset`` (x, y) is added (for a mask cropped out of a larger image)."""
    m = np.asarray(mask, bool)
    if not m.any():
        return []
    up = cv2.resize(m.view(np.uint8), (2 * m.shape[1], 2 * m.shape[0]), interpolation=cv2.INTER_NEAREST)
    contours, _ = cv2.findContours(up, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    out = []
    for c in contours:
        p = (c.reshape(-1, 2) + 1) // 2
        keep = np.ones(len(p), bool)
        keep[1:] = np.any(p[1:] != p[:-1], axis=1)
        if len(p) > 1 and np.all(p[-1] == p[0]):
            keep[-1] = False
        p = p[keep] + np.asarray(offset, int)
        if len(p) >= 3:
            out.append(p.ravel().tolist())
    return out


def _bridge_cost(a: np.ndarray, b: np.ndarray) -> tuple[int, int, int]:
    """(index in a, index in b, pixels a bridge between their nearest points adds: Chebyshev length - 1)."""
    d = np.abs(a[:, None, :] - b[None, :, :]).max(axis=2)
    i, j = np.unravel_index(int(np.argmin(d)), d.shape)
    return int(i), int(j), max(int(d[i, j]) - 1, 0)


def yolo_polygon(mask: np.ndarray, offset=(0, 0)) -> np.ndarray | None:
    """One ring (N, 2) of pixel-centre coordinates ``u + 0.5`` for Ultralytics' segment labels, or None for
    an empty mask. The largest piece first; other pieces and the holes are bridged in (holes traversed so
    that fillPoly leaves them empty), skipping a piece whose bridge would add more pixels than it has."""
    m = np.asarray(mask, bool).view(np.uint8)
    contours, hier = cv2.findContours(m, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return None
    rings = []
    for k, c in enumerate(contours):
        pts = c.reshape(-1, 2).astype(np.int64)
        is_hole = hier[0][k][3] >= 0
        # Pick's theorem on the ring through pixel centres (B = its lattice points, the Chebyshev length of
        # its 8-connected edges): a piece has I + B = A + B/2 + 1 pixels, a hole keeps I = A - B/2 + 1 empty
        a = cv2.contourArea(c)
        b = int(np.abs(np.diff(pts, axis=0, append=pts[:1])).max(axis=1).sum())
        area = int(round(a + b / 2 + 1)) if not is_hole else int(round(a - b / 2 + 1))
        rings.append((area, is_hole, pts))
    rings.sort(key=lambda r: (r[1], -r[0]))  # outer pieces by size, then holes
    ring = rings[0][2]
    for area, _, pts in rings[1:]:
        i, j, cost = _bridge_cost(ring, pts)
        if area <= cost:
            continue
        piece = np.concatenate([pts[j:], pts[: j + 1]])
        ring = np.concatenate([ring[: i + 1], piece, ring[i:]])
    if len(ring) < 3:
        ring = np.concatenate([ring, np.repeat(ring[-1:], 3 - len(ring), axis=0)])
    return ring.astype(float) + 0.5 + np.asarray(offset, float)
