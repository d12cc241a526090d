"""Scene file checks: every file scene_gt implies exists (rgb or gray, depth, mask and mask_visib per instance),
no stray files lie beside them, and the image files are complete.

Integrity of an image file, independent of any decoder's leniency (OpenCV decodes a truncated JPEG
into a partly grey image without a word):

* **PNG** — signature, every chunk's length and CRC-32, IHDR first, IEND last, and the IDAT zlib stream
  complete (its Adler-32 checked by zlib) with exactly the number of bytes IHDR implies
  (``height x (1 + ceil(width x channels x bit depth / 8))``, Adam7 passes summed), each row's filter
  byte in 0..4;
* **JPEG** — SOI at the start, EOI (``FF D9``) at the end (trailing zero padding allowed), and a full
  decode by Pillow, which raises on truncated or corrupt entropy-coded data.

:func:`tail_problem` is the cheap part (the last bytes of the file: IEND / EOI), run on every rgb image;
:func:`image_problem` is the full check, run on the ``--decode-sample`` images (and all with ``--deep``).
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from pathlib import Path

import numpy as np

from hwangmod.bop import layout
from hwangmod.validate.context import SceneContext

RGB, DEPTH, MASK, MASK_VISIB = layout.RGB_DIR, layout.DEPTH_DIR, layout.MASK_DIR, layout.MASK_VISIB_DIR
GRAY = layout.GRAY_DIR
CHECKED = (RGB, GRAY, DEPTH, MASK, MASK_VISIB)
PATTERN = {RGB: layout.IMAGE_RE, GRAY: layout.IMAGE_RE, DEPTH: layout.IMAGE_RE, MASK: layout.MASK_RE,
           MASK_VISIB: layout.MASK_RE}
# the sample format each camera-image folder must hold: (bits per sample, channels) allowed, as words
PHOTO_FORMATS = {RGB: ({(8, 3)}, "8-bit with 3 channels"), GRAY: ({(8, 1), (16, 1)}, "8- or 16-bit with 1 channel")}
SCENE_ENTRIES = frozenset(layout.SCENE_FILES + layout.IMAGE_DIRS)

PNG_SIG = b"\x89PNG\r\n\x1a\n"
PNG_IEND = b"\x00\x00\x00\x00IEND\xaeB`\x82"  # the 12-byte IEND chunk (length 0, CRC of "IEND")
JPEG_SOI, JPEG_EOI = b"\xff\xd8", b"\xff\xd9"
PNG_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}  # colour type -> samples per pixel
ADAM7 = ((0, 0, 8, 8), (4, 0, 8, 8), (0, 4, 4, 8), (2, 0, 4, 4), (0, 2, 2, 4), (1, 0, 2, 2), (0, 1, 1, 2))
TAIL_BYTES = 64  # how much of a file's end the cheap check reads
HEAD_BYTES = 65536  # how much of a file's start the format check searches for a JPEG's SOF segment


def _png_rows(w: int, h: int, bits: int, interlace: int) -> list[tuple[int, int]]:
    """(rows, bytes per row without the filter byte) of each pass of a PNG image."""
    if not interlace:
        return [(h, (w * bits + 7) // 8)]
    out = []
    for x0, y0, dx, dy in ADAM7:
        pw, ph = (w - x0 + dx - 1) // dx, (h - y0 + dy - 1) // dy
        if pw > 0 and ph > 0:
            out.append((ph, (pw * bits + 7) // 8))
    return out


def _png_chunks(data: bytes) -> tuple[tuple | None, list, str | None]:
    """(IHDR fields, IDAT bodies, None) of a PNG whose chunks are whole (lengths, CRC-32, IHDR first, IEND
    present), else (None, [], what is wrong)."""
    if data[:8] != PNG_SIG:
        return None, [], "not a PNG (bad signature)"
    pos, idat, ihdr, n = 8, [], None, len(data)
    while True:
        if pos + 8 > n:
            return None, [], f"truncated: no IEND chunk (file ends at byte {n})"
        length, tag = struct.unpack(">I4s", data[pos : pos + 8])
        end = pos + 12 + length
        if end > n:
            return None, [], f"truncated: chunk {tag.decode('latin-1')!r} at byte {pos} needs {end} bytes, file has {n}"
        body = data[pos + 8 : end - 4]
        if zlib.crc32(tag + body) & 0xFFFFFFFF != struct.unpack(">I", data[end - 4 : end])[0]:
            return None, [], f"CRC error in chunk {tag.decode('latin-1')!r} at byte {pos}"
        if ihdr is None and tag != b"IHDR":
            return None, [], "first chunk is not IHDR"
        if tag == b"IHDR":
            ihdr = struct.unpack(">IIBBBBB", body[:13])
        elif tag == b"IDAT":
            idat.append(body)
        elif tag == b"IEND":
            return ihdr, idat, None
        pos = end


def decode_gray_png(data: bytes) -> np.ndarray | None:
    """The pixels of a whole, non-interlaced, single-channel 8- or 16-bit PNG whose rows use filter 0
    (None) or 2 (Up) (hwangmod's masks and depth images): (H, W) uint8 / uint16, the
    bytes libpng would give. Every chunk's CRC is checked and the zlib stream must inflate (Adler-32) to
    exactly the size IHDR implies. None for anything else (another filter, colour type, damage): the
    caller then decodes with OpenCV, which reports what is wrong. About 4x faster than ``cv2.imdecode`` on
    a 640x480 mask (libpng's per-row work is what it skips)."""
    ihdr, idat, problem = _png_chunks(data)
    if problem or ihdr is None:
        return None
    w, h, bits, colour, _, _, interlace = ihdr
    if colour != 0 or interlace or bits not in (8, 16) or w == 0 or h == 0:
        return None
    row = 1 + w * bits // 8
    d = zlib.decompressobj()
    try:
        raw = d.decompress(b"".join(idat), h * row + 1)
    except zlib.error:
        return None
    if not d.eof or len(raw) != h * row:
        return None
    a = np.frombuffer(raw, np.uint8).reshape(h, row)
    filters = a[:, 0]
    if not np.all((filters == 0) | (filters == 2)):
        return None
    px = a[:, 1:]
    if filters.any():  # "Up" rows add the row above, bytewise mod 256: a running sum restarted at each "None" row
        cs = np.cumsum(px, axis=0, dtype=np.uint8)
        start = np.maximum.accumulate(np.where(filters == 0, np.arange(h), 0))
        before = np.where(start[:, None] > 0, cs[np.maximum(start - 1, 0)], 0).astype(np.uint8)
        px = cs - before
    return np.ascontiguousarray(px) if bits == 8 else px.view(">u2").astype(np.uint16)


def png_problem(data: bytes) -> str | None:
    """None when ``data`` is a complete, uncorrupted PNG; else what is wrong with it."""
    ihdr, idat, problem = _png_chunks(data)
    if problem:
        return problem
    w, h, bit_depth, colour, _, _, interlace = ihdr
    if colour not in PNG_CHANNELS or w == 0 or h == 0:
        return f"invalid IHDR (size {w}x{h}, colour type {colour})"
    passes = _png_rows(w, h, bit_depth * PNG_CHANNELS[colour], interlace)
    want = sum(r * (1 + b) for r, b in passes)
    d = zlib.decompressobj()
    try:
        raw = d.decompress(b"".join(idat), want + 1)
    except zlib.error as exc:
        return f"corrupt image data ({exc})"
    if not d.eof or len(raw) != want:
        return f"image data incomplete: {len(raw)} of {want} bytes (truncated or corrupt)"
    if not interlace and np.frombuffer(raw, np.uint8)[:: passes[0][1] + 1].max() > 4:
        return "corrupt image data (invalid row filter)"
    return None


def jpeg_problem(data: bytes) -> str | None:
    """None when ``data`` is a complete JPEG that Pillow decodes without error; else what is wrong."""
    if data[:2] != JPEG_SOI:
        return "not a JPEG (no SOI marker)"
    if data.rstrip(b"\x00")[-2:] != JPEG_EOI:
        return "truncated: no JPEG end-of-image marker"
    from PIL import Image

    try:
        with Image.open(io.BytesIO(data)) as im:
            im.load()
    except Exception as exc:  # Pillow raises OSError / SyntaxError / ValueError on bad data
        return f"corrupt JPEG data ({exc})"
    return None


def image_problem(path: Path) -> str | None:
    """The full integrity check of a PNG or JPEG file (by its content, not its name)."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        return f"cannot read: {exc.strerror}"
    if data[:2] == JPEG_SOI:
        return jpeg_problem(data)
    return png_problem(data)


def tail_problem(path: Path) -> str | None:
    """The cheap check: a PNG must end with its IEND chunk, a JPEG with EOI (after optional zero padding)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(8)
            size = fh.seek(0, os.SEEK_END)
            fh.seek(max(0, size - TAIL_BYTES))
            tail = fh.read()
    except OSError as exc:
        return f"cannot read: {exc.strerror}"
    if head[:8] == PNG_SIG:
        return None if tail.endswith(PNG_IEND) else "truncated: the PNG does not end with its IEND chunk"
    if head[:2] == JPEG_SOI:
        return None if tail.rstrip(b"\x00").endswith(JPEG_EOI) else "truncated: no JPEG end-of-image marker"
    return None  # not PNG/JPEG: the header check reports it


def sample_format(head: bytes) -> tuple[int, int] | None:
    """(bits per sample, channels) of a PNG (IHDR; a palette counts as 3 channels, as decoders expand it)
    or a JPEG (its SOF segment, searched in ``head``); None when neither is found in ``head``."""
    if head[:8] == PNG_SIG and len(head) >= 26 and head[12:16] == b"IHDR":
        colour = head[25]
        return head[24], 3 if colour == 3 else PNG_CHANNELS.get(colour, 0)
    if head[:2] != JPEG_SOI:
        return None
    pos = 2
    while pos + 10 <= len(head) and head[pos] == 0xFF:
        marker = head[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):  # a start-of-frame segment
            return head[pos + 4], head[pos + 9]
        pos += 2 + int.from_bytes(head[pos + 2 : pos + 4], "big")
    return None


def check_rgb_tail(sc: SceneContext, im_id: int) -> None:
    """The camera images of one image (rgb/, and gray/ where the scene has it) end as complete PNG / JPEG
    files (depth and masks are decoded by the pixel checks, and OpenCV rejects every truncated PNG) and
    hold their folder's format (:data:`PHOTO_FORMATS`: rgb 8-bit with 3 channels, gray 1 channel; from
    the header: PNG IHDR, JPEG SOF; the depth and mask formats are checked when they are decoded)."""
    for kind in sc.photos:
        p = sc.sl.find_photo(kind, im_id)
        problem = tail_problem(p)
        if problem:
            sc.sink.file_error(p, problem)
        try:
            with open(p, "rb") as fh:
                fmt = sample_format(fh.read(HEAD_BYTES))
        except OSError:
            continue  # reported by the tail check
        allowed, words = PHOTO_FORMATS[kind]
        if fmt is not None and fmt not in allowed:
            sc.sink.error(p, f"{kind} image must be {words}, got {fmt[0]}-bit with {fmt[1]} channel(s)")


def check_decode(sc: SceneContext, im_id: int) -> None:
    """Full integrity check of every image file of one image: rgb, depth, mask and mask_visib per gt
    (of the folders the scene has)."""
    sl = sc.sl
    paths = [sl.find_photo(k, im_id) for k in sc.photos] + ([sl.depth(im_id)] if sc.has_depth else [])
    if sc.has_masks:
        for gt_id in range(len(sc.gt[im_id])):
            paths += [sl.mask(im_id, gt_id), sl.mask_visib(im_id, gt_id)]
    for p in paths:
        problem = image_problem(p)
        if problem:
            sc.sink.file_error(p, f"{problem} (full decode)")


def check_files(sc: SceneContext) -> set[int]:
    """Existence of every implied file and no stray look-alikes; returns image ids whose files are complete.
    In another tool's dataset a wholly absent depth/ or mask/ + mask_visib/ folder is optional: it is
    recorded in ``sc.absent`` (the checks that need it are skipped, with a note) instead of reported.

    A look-alike (a name the toolkit's path templates could produce) that scene_gt does not reference is
    an error; any other non-hidden file in an image folder, or an unknown entry in the scene folder, is
    a warning (the toolkit never looks at it)."""
    sl, sink, gt_name = sc.sl, sc.sink, sc.sl.scene_gt.name
    for n in sorted(os.listdir(sl.dir)):
        if not n.startswith(".") and n not in SCENE_ENTRIES:
            sink.warning(sl.dir / n, "unknown entry in a scene folder (ignored by the toolkit)")
    listing = {}
    for kind in CHECKED:
        d = sl.image_dir(kind)
        listing[kind] = set(os.listdir(d)) if d.is_dir() else None
    complete = set(sc.im_ids)
    if not sc.run.exact:  # other tools' datasets: depth and masks are optional (whole folders only)
        sc.absent = frozenset(k for k in (DEPTH, MASK, MASK_VISIB) if listing[k] is None)
    if listing[DEPTH] is None and DEPTH not in sc.absent:
        sink.error(sl.image_dir(DEPTH), f"{DEPTH}/ folder is missing")
    # camera images: rgb/ (required unless the scene has gray/ instead, BOP's gray sensors) and gray/
    sc.photos = tuple(k for k in layout.PHOTO_DIRS if listing[k] is not None) or (RGB,)
    expected = {kind: set() for kind in CHECKED}
    for im_id in sc.im_ids:
        names = [layout.image_name(im_id, "jpg"), layout.image_name(im_id, "png")]
        for kind in sc.photos:
            if listing[kind] is None or not any(n in listing[kind] for n in names):
                sink.error(sl.find_photo(kind, im_id), f"{kind} image is missing")
                complete.discard(im_id)
            expected[kind].update(names)
        dn = sl.depth(im_id).name
        expected[DEPTH].add(dn)
        if listing[DEPTH] is not None and dn not in listing[DEPTH]:
            sink.error(sl.depth(im_id), f"{DEPTH} image is missing")
            complete.discard(im_id)
        for gt_id in range(len(sc.gt[im_id])):
            mn = layout.mask_name(im_id, gt_id)
            for kind in (k for k in (MASK, MASK_VISIB) if k not in sc.absent):
                expected[kind].add(mn)
                if listing[kind] is None or mn not in listing[kind]:
                    sink.error(sl.image_dir(kind) / mn, f"{kind} of gt {gt_id} is missing")
                    complete.discard(im_id)
    for kind, names in listing.items():
        for n in sorted((names or set()) - expected[kind]):
            if PATTERN[kind].match(n):
                sink.error(sl.image_dir(kind) / n, f"stray file: not referenced by {gt_name}")
            elif not n.startswith("."):
                sink.warning(sl.image_dir(kind) / n, "stray file (not an image name the toolkit reads)")
    return complete
