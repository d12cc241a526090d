"""Image files of a BOP scene: 16-bit depth PNG, {0,255} mask PNG, RGB JPEG/PNG (no metadata).

Depth: stored uint16 x depth_scale = millimetres; values beyond 65535 are **clipped** (never wrapped,
unlike the toolkit's save_depth) and the number of clipped pixels is returned so callers can warn.
Written with OpenCV, which embeds no timestamps, so identical arrays give identical files.
"""

from __future__ import annotations

import struct
import warnings
import zlib
from pathlib import Path

import cv2
import numpy as np

from hwangmod.core.atomic import write_bytes_atomic
from hwangmod.core.errors import FormatError

JPEG_QUALITY = 95
_PNG = [cv2.IMWRITE_PNG_COMPRESSION, 3]


def encode_png_gray(im: np.ndarray) -> bytes:
    """A minimal greyscale PNG (8- or 16-bit, one IDAT, no metadata): 3-4x faster to write than OpenCV's
    and faster to read back. 8-bit rows are unfiltered (masks are mostly runs), 16-bit rows use the Up
    filter (depth is smooth vertically). zlib level 3. Any PNG reader decodes it."""
    im = np.ascontiguousarray(im)
    h, w = im.shape
    if im.dtype == np.uint8:
        depth, raw = 8, np.zeros((h, w + 1), np.uint8)
        raw[:, 1:] = im
    elif im.dtype == np.uint16:
        b = im.astype(">u2").view(np.uint8).reshape(h, 2 * w)
        depth, raw = 16, np.empty((h, 2 * w + 1), np.uint8)
        raw[:, 0] = 2
        raw[0, 0] = 0
        raw[0, 1:] = b[0]
        raw[1:, 1:] = b[1:] - b[:-1]  # uint8 arithmetic wraps mod 256, as the Up filter requires
    else:
        raise TypeError(f"encode_png_gray needs uint8 or uint16, got {im.dtype}")
    comp = zlib.compressobj(3, zlib.DEFLATED, 15, 9)
    data = comp.compress(raw.tobytes()) + comp.flush()

    def chunk(tag: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + tag + body + struct.pack(">I", zlib.crc32(tag + body) & 0xFFFFFFFF)

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, 0, 0, 0, 0))
            + chunk(b"IDAT", data) + chunk(b"IEND", b""))


def _write_bytes(path: Path, data: bytes) -> None:
    """Atomically (a temporary file renamed into place): a reader never sees a half-written image."""
    write_bytes_atomic(path, data)


def _write(path: Path, im: np.ndarray, params=()) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ok, buf = cv2.imencode(path.suffix, im, list(params))
    if not ok:
        raise FormatError("image encoding failed", path)
    write_bytes_atomic(path, buf.tobytes())


_PNG_SIG = b"\x89PNG\r\n\x1a\n"


def damage(data) -> str | None:
    """Why PNG or JPEG bytes cannot decode cleanly (truncated, a chunk's CRC, no end-of-image marker),
    found from the file's structure before the decoder sees it: libpng and libjpeg print such damage on
    the terminal themselves. None when the structure is whole (or the format is neither)."""
    b = memoryview(data).cast("B")
    if bytes(b[:8]) == _PNG_SIG:
        i = 8
        while i + 12 <= len(b):
            n, tag = int.from_bytes(b[i : i + 4], "big"), bytes(b[i + 4 : i + 8])
            if i + 12 + n > len(b):
                return f"truncated: chunk {tag.decode('latin-1')!r} at byte {i} needs {n + 12} bytes"
            if zlib.crc32(b[i + 4 : i + 8 + n]) & 0xFFFFFFFF != int.from_bytes(b[i + 8 + n : i + 12 + n], "big"):
                return f"CRC error in chunk {tag.decode('latin-1')!r} at byte {i}"
            if tag == b"IEND":
                return None
            i += 12 + n
        return "truncated: no PNG IEND chunk"
    if bytes(b[:2]) == b"\xff\xd8":
        raw = bytes(b)
        if raw.rfind(b"\xff\xd9") < raw.rfind(b"\xff\xda"):  # the last scan has no end-of-image after it
            return "truncated: no JPEG end-of-image marker"
    return None


def decode(data, flags, path=None) -> np.ndarray:
    """PNG/JPEG bytes -> the OpenCV image (``flags``: cv2.IMREAD_*); FormatError naming the damage."""
    data = np.frombuffer(data, np.uint8)
    why = damage(data) if data.size else "empty file"
    im = cv2.imdecode(data, flags) if why is None else None
    if im is None:
        raise FormatError(f"not a readable image ({why or 'wrong format'})", path)
    return im


def read_image(path, flags) -> np.ndarray:
    """An image file as OpenCV decodes it (``flags``: cv2.IMREAD_*); FormatError when missing or damaged."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise FormatError("file not found", path) from None
    except OSError as exc:
        raise FormatError(f"cannot read: {exc.strerror}", path) from None
    return decode(data, flags, path)


_read = read_image


def depth_mm_to_png(depth_mm: np.ndarray, depth_scale: float) -> tuple[np.ndarray, int]:
    """mm (float, 0 = invalid) -> uint16 units of depth_scale; returns (image, clipped pixel count)."""
    d = np.round(np.nan_to_num(np.asarray(depth_mm, np.float64), nan=0.0, posinf=0.0) / depth_scale)
    clipped = int(np.count_nonzero(d > 65535))
    return np.clip(d, 0, 65535).astype(np.uint16), clipped


def save_depth(path, depth_mm: np.ndarray, depth_scale: float, warn: bool = True) -> int:
    """Write depth in mm as a 16-bit PNG; returns the number of clipped pixels (and warns if any)."""
    im, clipped = depth_mm_to_png(depth_mm, depth_scale)
    if clipped and warn:
        warnings.warn(f"{path}: {clipped} depth pixels beyond {65535 * depth_scale:.1f} mm clipped", stacklevel=2)
    _write_bytes(path, encode_png_gray(im))
    return clipped


def load_depth_raw(path) -> np.ndarray:
    """The stored uint16 depth image (multiply by depth_scale for mm)."""
    im = _read(path, cv2.IMREAD_UNCHANGED)
    if im.dtype != np.uint16 or im.ndim != 2:
        raise FormatError(f"depth must be a 16-bit single-channel PNG, got {im.dtype} with shape {im.shape}", path)
    return im


def load_depth(path, depth_scale: float) -> np.ndarray:
    """Depth in mm (float32), 0 where invalid."""
    return load_depth_raw(path).astype(np.float32) * np.float32(depth_scale)


def save_mask(path, mask: np.ndarray) -> None:
    _write_bytes(path, encode_png_gray(np.asarray(mask, bool).view(np.uint8) * np.uint8(255)))


def load_mask(path, strict: bool = True) -> np.ndarray:
    """Mask PNG -> bool array; ``strict`` requires 8-bit single channel with values in {0, 255}."""
    im = _read(path, cv2.IMREAD_UNCHANGED)
    if im.dtype != np.uint8 or im.ndim != 2:
        raise FormatError(f"mask must be an 8-bit single-channel PNG, got {im.dtype} with shape {im.shape}", path)
    if strict and np.any((im != 0) & (im != 255)):
        raise FormatError("mask values must be 0 or 255", path)
    return im > 0


def save_rgb(path, rgb: np.ndarray, jpeg_quality: int | None = None) -> None:
    """RGB uint8 (H,W,3) -> .jpg (``jpeg_quality``, default 95) or .png by the file extension."""
    path = Path(path)
    bgr = cv2.cvtColor(np.ascontiguousarray(rgb, np.uint8), cv2.COLOR_RGB2BGR)
    q = JPEG_QUALITY if jpeg_quality is None else int(jpeg_quality)
    params = [cv2.IMWRITE_JPEG_QUALITY, q] if path.suffix.lower() in (".jpg", ".jpeg") else _PNG
    _write(path, bgr, params)


def load_rgb(path) -> np.ndarray:
    im = _read(path, cv2.IMREAD_COLOR)
    return cv2.cvtColor(im, cv2.COLOR_BGR2RGB)


def image_size(path) -> tuple[int, int]:
    """(width, height) of an image file (decodes it; cheap for PNG/JPEG at BOP sizes)."""
    im = _read(path, cv2.IMREAD_UNCHANGED)
    return im.shape[1], im.shape[0]


def header_size(path) -> tuple[int, int]:
    """(width, height) from a PNG or JPEG header without decoding the pixels; FormatError if unreadable."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            head = fh.read(65536)
            if head[:8] == _PNG_SIG and head[12:16] == b"IHDR":
                return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
            if head[:2] == b"\xff\xd8":
                data = head + fh.read()
                i = 2
                while i + 9 < len(data):
                    if data[i] != 0xFF:
                        break
                    marker = data[i + 1]
                    if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
                        i += 2
                        continue
                    seg = int.from_bytes(data[i + 2 : i + 4], "big")
                    if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
                        return int.from_bytes(data[i + 7 : i + 9], "big"), int.from_bytes(data[i + 5 : i + 7], "big")
                    i += 2 + seg
    except FileNotFoundError:
        raise FormatError("file not found", path) from None
    except OSError as exc:
        raise FormatError(f"cannot read: {exc.strerror}", path) from None
    raise FormatError("not a PNG or JPEG image (truncated or wrong format)", path)
