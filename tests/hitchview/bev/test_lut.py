"""Strip planning of the lookup tables: spans from polygon edges, row blocks, coverage."""

from __future__ import annotations

import itertools

import cv2
import numpy as np

from hitchview.bev.lut import STRIP_ROWS_PX, Roi, polygon_spans, split_strips, strips_cover, strips_from_spans

WIDTH, HEIGHT = 300, 200


def _strip_mask(tiles: tuple[Roi, list[tuple[slice, slice]]] | None) -> np.ndarray:
    mask = np.zeros((HEIGHT, WIDTH), bool)
    if tiles is not None:
        roi, strips = tiles
        for rows, cols in strips:
            mask[roi.slices][rows, cols] = True
    return mask


def test_strips_cover_every_polygon_pixel_and_little_more() -> None:
    triangle = np.array([[20.0, 10.0], [280.0, 60.0], [90.0, 190.0]])
    sliver = np.array([[150.0, -50.0], [160.0, -50.0], [160.0, 500.0], [150.0, 500.0]])
    outside = np.array([[400.0, 10.0], [500.0, 10.0], [450.0, 90.0]])
    # Bands a sixth of the triangle's height (the renderer's are a sixteenth of its grid's).
    rows_px = 32
    c0, c1 = polygon_spans([[triangle], [sliver, triangle], [outside]], WIDTH, HEIGHT, 2.0, rows_px)
    assert c0.shape == (3, -(-HEIGHT // rows_px))
    for group, polygons in enumerate(([triangle], [sliver, triangle])):
        covered = _strip_mask(strips_from_spans(c0[group], c1[group], HEIGHT, rows_px))
        filled = np.zeros((HEIGHT, WIDTH), np.uint8)
        for poly in polygons:
            cv2.fillConvexPoly(filled, np.round(poly).astype(np.int32), 1)
        # Every filled pixel, and its neighbours within the margin, lies in a strip.
        assert covered[cv2.dilate(filled, np.ones((5, 5), np.uint8)) > 0].all()
        # Strips span the polygons row band by row band, not their bounding box.
        assert covered.sum() < 1.5 * (cv2.dilate(filled, np.ones((5, 5), np.uint8)) > 0).sum()
    assert strips_from_spans(c0[2], c1[2], HEIGHT, rows_px) is None
    assert polygon_spans([], WIDTH, HEIGHT, 2.0, rows_px)[0].shape == (0, c0.shape[1])


def test_row_blocks_partition_the_strips() -> None:
    triangle = np.array([[20.0, 10.0], [280.0, 60.0], [90.0, 190.0]])
    c0, c1 = polygon_spans([[triangle]], WIDTH, HEIGHT, 2.0, STRIP_ROWS_PX)
    tiles = strips_from_spans(c0[0], c1[0], HEIGHT, STRIP_ROWS_PX)
    assert tiles is not None
    bounds = [0, 64, 128, HEIGHT]
    parts = split_strips(*tiles, bounds)
    assert len(parts) == 3
    rebuilt = np.zeros((HEIGHT, WIDTH), bool)
    for (r0, r1), part in zip(itertools.pairwise(bounds), parts, strict=True):
        assert part is not None
        roi, strips = part
        assert r0 <= roi.row0 and roi.row0 + roi.height <= r1
        for rows, cols in strips:
            assert not rebuilt[roi.slices][rows, cols].any()
            rebuilt[roi.slices][rows, cols] = True
    assert np.array_equal(rebuilt, _strip_mask(tiles))


def test_wider_strips_cover_narrower_ones_only() -> None:
    triangle = np.array([[20.0, 10.0], [280.0, 60.0], [90.0, 190.0]])
    spans_2 = polygon_spans([[triangle]], WIDTH, HEIGHT, 2.0, STRIP_ROWS_PX)
    spans_5 = polygon_spans([[triangle]], WIDTH, HEIGHT, 5.0, STRIP_ROWS_PX)
    narrow_tiles = strips_from_spans(spans_2[0][0], spans_2[1][0], HEIGHT, STRIP_ROWS_PX)
    wide_tiles = strips_from_spans(spans_5[0][0], spans_5[1][0], HEIGHT, STRIP_ROWS_PX)
    assert narrow_tiles is not None and wide_tiles is not None
    assert strips_cover(*wide_tiles, *narrow_tiles)
    assert not strips_cover(*narrow_tiles, *wide_tiles)


def test_roi_intersection() -> None:
    a, b = Roi(10, 20, 30, 40), Roi(25, 0, 100, 30)
    assert a.intersection(b) == Roi(25, 20, 15, 10) == b.intersection(a)
    assert a.intersection(Roi(100, 100, 5, 5)).empty
