"""Pictures as pixel arrays: a PNG reader and writer in zlib and numpy (no imaging library), and the pixels
a photograph's outline is found in (:func:`.photo.outline_from_image`).

PNG (ISO/IEC 15948, https://www.w3.org/TR/png/): a signature, then chunks ``length, type, data, CRC``;
``IHDR`` gives the size, bit depth and colour type, ``PLTE`` the palette, ``tRNS`` the transparency, the
``IDAT`` chunks together are one zlib stream of scanlines, each a filter-type byte and the row's bytes.
Every colour type and bit depth is read (grey 1-16 bits, grey+alpha, RGB, RGBA 8 or 16 bits, palette 1-8
bits); Adam7-interlaced files are refused with a message. Other formats are named and refused: the backend
has no decoder of JPEG and the rest (Blender's photo panel reads them with Blender's own loader).

Arrays: ``(h, w, c)``, rows top down (row 0 the image's top), ``c`` 1 (grey), 2 (grey, alpha), 3 (RGB) or 4
(RGBA); ``uint8`` for files of up to 8 bits per sample, ``uint16`` for 16.
"""
from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

from .errors import InputError

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# colour type -> samples per pixel and the bit depths the PNG standard allows for it (table 11.1)
COLOUR_TYPES = {0: (1, (1, 2, 4, 8, 16)), 2: (3, (8, 16)), 3: (1, (1, 2, 4, 8)), 4: (2, (8, 16)), 6: (4, (8, 16))}
CHANNEL_COLOUR_TYPE = {1: 0, 2: 4, 3: 2, 4: 6}
MAX_PIXELS = 100_000_000        # a 100-megapixel photograph; more is a damaged size field or a decompression bomb
MAX_FILE_BYTES = 512 * 2 ** 20
# the first bytes of the formats a user may hand us instead of a PNG, to name them in the refusal
OTHER_FORMATS = ((b"\xff\xd8\xff", "JPEG"), (b"GIF87a", "GIF"), (b"GIF89a", "GIF"), (b"BM", "BMP"),
                 (b"II*\x00", "TIFF"), (b"MM\x00*", "TIFF"), (b"\x00\x00\x00\x0cjP  ", "JPEG 2000"),
                 (b"8BPS", "Photoshop"), (b"\x76\x2f\x31\x01", "OpenEXR"), (b"#?RADIANCE", "Radiance HDR"))
SUPPORTED = "PNG (8 or 16 bits per sample; grey, grey+alpha, RGB, RGBA or palette; not interlaced)"


class ImageError(InputError):
    """A picture that cannot be read: missing, not an image, a format we do not decode, damaged."""


class OtherFormat(ImageError):
    """A picture in a format other than PNG (``format`` its name): Blender's loader may read it."""

    def __init__(self, message, format):
        super().__init__(message)
        self.format = format


def _format_of(head: bytes):
    for magic, name in OTHER_FORMATS:
        if head.startswith(magic):
            return name
    if head[:4] == b"RIFF" and head[8:12] == b"WEBP":
        return "WebP"
    if head[4:8] == b"ftyp":
        return "HEIF/AVIF"
    return None


def read_image(path, what="image") -> np.ndarray:
    """The pixels of a picture file (module docstring); anything but a PNG is refused with its format's name
    and what is read."""
    path = Path(path)
    if path.is_dir():
        raise ImageError(f"{what} {path} is a folder, not a picture")
    if not path.is_file():
        raise ImageError(f"{what} {path} does not exist")
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ImageError(f"{what} {path} is {size / 2 ** 20:.0f} MB, larger than any photograph we read "
                             f"({MAX_FILE_BYTES // 2 ** 20} MB)")
        data = path.read_bytes()
    except OSError as e:
        raise ImageError(f"cannot read {what} {path}: {e.strerror or e}") from None
    if not data.startswith(PNG_SIGNATURE):
        other = _format_of(data[:16])
        if other is None:
            raise ImageError(f"{what} {path} is not a PNG file (nor a picture format we recognise); only {SUPPORTED} "
                             f"is read here")
        raise OtherFormat(f"{what} {path} is a {other} image; only {SUPPORTED} is read here: save the photo as PNG, "
                          f"or install Blender's Python module (pip install 'bpy==5.0.*'), with which the command line "
                          f"reads {other} too (so does Blender's photo panel)", other)
    try:
        return decode_png(data)
    except ImageError as e:
        raise ImageError(f"{what} {path}: {e}") from None


def _chunks(data: bytes):
    """``(type, payload)`` of each chunk after the signature, CRCs checked, up to ``IEND``."""
    pos = len(PNG_SIGNATURE)
    while True:
        if pos + 8 > len(data):
            raise ImageError("the PNG is cut short (no IEND chunk): the file is incomplete")
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        end = pos + 8 + length
        if end + 4 > len(data):
            raise ImageError(f"the PNG is cut short (its {kind.decode('latin-1')!r} chunk runs past the file's end)")
        payload = data[pos + 8:end]
        if zlib.crc32(kind + payload) != struct.unpack(">I", data[end:end + 4])[0]:
            raise ImageError(f"the PNG is damaged (the checksum of its {kind.decode('latin-1')!r} chunk is wrong)")
        yield kind, payload
        if kind == b"IEND":
            return
        pos = end + 4


def decode_png(data: bytes) -> np.ndarray:
    """The pixels of a PNG file's bytes (module docstring)."""
    header, palette, transparency, idat = None, None, None, []
    for kind, payload in _chunks(data):
        if kind == b"IHDR":
            if len(payload) != 13:
                raise ImageError("the PNG's header chunk has the wrong length")
            header = struct.unpack(">IIBBBBB", payload)
        elif header is None:
            raise ImageError("the PNG does not start with its header chunk (IHDR)")
        elif kind == b"PLTE":
            palette = np.frombuffer(payload, np.uint8).reshape(-1, 3) if len(payload) % 3 == 0 else None
        elif kind == b"tRNS":
            transparency = payload
        elif kind == b"IDAT":
            idat.append(payload)
    if header is None:
        raise ImageError("the PNG has no header chunk (IHDR)")
    width, height, depth, colour, compression, filtering, interlace = header
    if colour not in COLOUR_TYPES or depth not in COLOUR_TYPES[colour][1]:
        raise ImageError(f"the PNG's colour type {colour} with bit depth {depth} is not one the PNG standard allows")
    if compression != 0 or filtering != 0:
        raise ImageError("the PNG uses an unknown compression or filter method")
    if interlace:
        raise ImageError("the PNG is interlaced (Adam7), which this reader does not take: save it without "
                         "interlacing (an image editor's PNG export has the option)")
    if not (width and height):
        raise ImageError("the PNG has no pixels")
    if width * height > MAX_PIXELS:
        raise ImageError(f"the PNG is {width} x {height} pixels, more than the {MAX_PIXELS // 10 ** 6} megapixels "
                         f"read here: scale the photo down")
    if colour == 3 and palette is None:
        raise ImageError("the PNG has a palette colour type but no valid palette (PLTE)")
    if not idat:
        raise ImageError("the PNG has no image data (IDAT)")
    samples = COLOUR_TYPES[colour][0]
    stride = (width * samples * depth + 7) // 8
    expected = height * (stride + 1)
    try:
        z = zlib.decompressobj()
        raw = z.decompress(b"".join(idat), expected + 1)
    except zlib.error as e:
        raise ImageError(f"the PNG's image data is damaged ({e})") from None
    if len(raw) != expected:
        raise ImageError(f"the PNG's image data holds {len(raw)} bytes where {width} x {height} pixels need "
                         f"{expected}: the file is damaged")
    rows = np.frombuffer(raw, np.uint8).reshape(height, stride + 1)
    bpp = max(1, samples * depth // 8)          # the filters' byte distance to "the pixel on the left"
    recon = unfilter(rows[:, 0], rows[:, 1:], bpp)
    pixels = _samples(recon, width, samples, depth)
    if colour == 3:
        index = pixels[..., 0]
        if index.max() >= len(palette):
            raise ImageError(f"the PNG's pixels index colour {int(index.max())} of a palette of {len(palette)}")
        out = palette[index]
        if transparency is not None:
            alpha = np.full(len(palette), 255, np.uint8)
            t = np.frombuffer(transparency, np.uint8)[:len(palette)]
            alpha[:len(t)] = t
            out = np.concatenate([out, alpha[index][..., None]], axis=2)
        return out
    if depth < 8:                                 # grey of 1, 2 or 4 bits onto 0..255
        pixels = (pixels.astype(np.uint16) * (255 // (2 ** depth - 1))).astype(np.uint8)
    if transparency is not None and colour in (0, 2) and len(transparency) == 2 * samples:
        key = np.array(struct.unpack(f">{samples}H", transparency))
        if depth < 8:
            key = key * (255 // (2 ** depth - 1))
        alpha = np.where(np.all(pixels == key.astype(pixels.dtype), axis=2), 0, np.iinfo(pixels.dtype).max)
        pixels = np.concatenate([pixels, alpha[..., None].astype(pixels.dtype)], axis=2)
    return pixels


def _paeth(a, b, c):
    p = a + b - c
    pa, pb, pc = np.abs(p - a), np.abs(p - b), np.abs(p - c)
    return np.where((pa <= pb) & (pa <= pc), a, np.where(pb <= pc, b, c))


def unfilter(types, filtered, bpp) -> np.ndarray:
    """The scanlines ``(h, stride) uint8`` recovered from PNG's five row filters (0 None, 1 Sub, 2 Up,
    3 Average, 4 Paeth; ``types (h,)`` one per row). Each byte depends on the byte ``bpp`` to its left, the
    one above and the one above-left, so the bytes are recovered a wavefront at a time: all pixels with
    the same row + column at once, oldest first."""
    types = np.asarray(types)
    if types.size and types.max() > 4:
        raise ImageError(f"the PNG uses row filter {int(types.max())}, which does not exist (0-4): it is damaged")
    h, stride = filtered.shape
    if not np.any(types):
        return filtered.copy()
    npx = stride // bpp
    f = filtered.reshape(h, npx, bpp).astype(np.int16)
    out = np.zeros((h + 1, npx + 1, bpp), np.int16)      # a zero row above and a zero pixel on the left
    t = types.astype(np.int16)
    for k in range(h + npx - 1):
        r = np.arange(max(0, k - npx + 1), min(h - 1, k) + 1)
        x = k - r
        a, b, c = out[r + 1, x], out[r, x + 1], out[r, x]          # left, up, up-left
        kind = t[r][:, None]
        pred = np.where(kind == 1, a, np.where(kind == 2, b, np.where(kind == 3, (a + b) >> 1, _paeth(a, b, c))))
        pred = np.where(kind == 0, 0, pred)
        out[r + 1, x + 1] = (f[r, x] + pred) & 255
    return out[1:, 1:].reshape(h, npx * bpp).astype(np.uint8)


def _samples(recon, width, samples, depth) -> np.ndarray:
    """``(h, w, samples)`` sample values of unfiltered scanlines."""
    h = recon.shape[0]
    if depth == 16:
        return recon.reshape(h, -1).view(">u2").astype(np.uint16).reshape(h, width, samples)
    if depth == 8:
        return recon.reshape(h, width, samples)
    bits = np.unpackbits(recon, axis=1).reshape(h, -1, depth)
    values = (bits * (1 << np.arange(depth - 1, -1, -1, dtype=np.uint8))).sum(axis=2, dtype=np.uint8)
    return values[:, :width * samples].reshape(h, width, samples)


def encode_png(image, row_filter=0) -> bytes:
    """The bytes of a PNG of ``image (h, w) or (h, w, 1..4)`` ``uint8`` or ``uint16`` (rows top down);
    ``row_filter`` 0-4 for every row or one per row (the tests write each of PNG's filters)."""
    im = np.asarray(image)
    if im.ndim == 2:
        im = im[..., None]
    if im.ndim != 3 or im.shape[2] not in CHANNEL_COLOUR_TYPE or im.dtype not in (np.uint8, np.uint16) \
            or 0 in im.shape:
        raise ImageError("a picture to write is an (h, w) or (h, w, 1-4) array of uint8 or uint16")
    h, w, c = im.shape
    depth = 16 if im.dtype == np.uint16 else 8
    raw = im.astype(">u2").view(np.uint8).reshape(h, -1) if depth == 16 else im.reshape(h, -1)
    bpp = c * depth // 8
    types = np.broadcast_to(np.asarray(row_filter, np.int16), (h,))
    x = raw.astype(np.int16)
    left = np.pad(x, ((0, 0), (bpp, 0)))[:, :-bpp]
    up = np.pad(x, ((1, 0), (0, 0)))[:-1]
    upleft = np.pad(up, ((0, 0), (bpp, 0)))[:, :-bpp]
    pred = np.stack([np.zeros_like(x), left, up, (left + up) >> 1, _paeth(left, up, upleft)])
    filtered = ((x - pred[types, np.arange(h)]) & 255).astype(np.uint8)
    scan = np.column_stack([types.astype(np.uint8), filtered]).tobytes()

    def chunk(kind, payload):
        return struct.pack(">I", len(payload)) + kind + payload + struct.pack(">I", zlib.crc32(kind + payload))

    header = struct.pack(">IIBBBBB", w, h, depth, CHANNEL_COLOUR_TYPE[c], 0, 0, 0)
    return PNG_SIGNATURE + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(scan, 6)) + chunk(b"IEND", b"")


def write_png(path, image, row_filter=0):
    """Write ``image`` (:func:`encode_png`) to ``path`` through a temporary name, so a failure leaves no
    half-written file."""
    from .io import atomic_path

    data = encode_png(image, row_filter)
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)


def from_blender(pixels, width, height, channels=4) -> np.ndarray:
    """``(height, width, channels) float32`` (rows top down) of a Blender image's ``pixels``: floats,
    ``channels`` per pixel (RGBA, 4, for every byte image), rows bottom up."""
    return np.asarray(pixels, np.float32).reshape(int(height), int(width), int(channels))[::-1]


def outline_pixels(image) -> np.ndarray:
    """``(h, w, c) float`` in [0, 1] to find a hand's outline in: the samples over their type's range, and
    where there is an alpha channel the colours multiplied by it (a cut-out's transparent background is then
    one plain colour, whatever its hidden colours) and the alpha kept as a channel."""
    im = np.asarray(image)
    if im.ndim == 2:
        im = im[..., None]
    scale = float(np.iinfo(im.dtype).max) if np.issubdtype(im.dtype, np.integer) else 1.0
    px = im.astype(np.float32) / scale
    if px.shape[2] in (2, 4):
        px = np.concatenate([px[..., :-1] * px[..., -1:], px[..., -1:]], axis=2)
    return px
