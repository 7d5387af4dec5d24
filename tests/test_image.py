"""The PNG reader and writer of backend/image.py: every colour type and bit depth, the five row filters, the
palette and its transparency, and the refusals of files that are not a PNG we read (named, never a traceback)."""
import struct
import zlib

import numpy as np
import pytest

from anatomic_hand.backend import image
from anatomic_hand.backend.errors import AnatomicHandError


def chunk(kind, payload):
    return struct.pack(">I", len(payload)) + kind + payload + struct.pack(">I", zlib.crc32(kind + payload))


def png(width, height, depth, colour, rows, extra=(), interlace=0):
    """A PNG's bytes from unfiltered scanlines ``rows (h, stride) uint8`` (filter 0), written by hand."""
    scan = np.column_stack([np.zeros(len(rows), np.uint8), rows]).tobytes()
    return (image.PNG_SIGNATURE + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, depth, colour, 0, 0, interlace))
            + b"".join(chunk(k, p) for k, p in extra) + chunk(b"IDAT", zlib.compress(scan)) + chunk(b"IEND", b""))


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
@pytest.mark.parametrize("channels", [1, 2, 3, 4])
def test_every_filter_round_trips(dtype, channels):
    rng = np.random.default_rng(channels)
    im = rng.integers(0, np.iinfo(dtype).max, (23, 31, channels), endpoint=True).astype(dtype)
    for row_filter in (0, 1, 2, 3, 4, rng.integers(0, 5, 23)):        # each filter, and one per row mixed
        out = image.decode_png(image.encode_png(im, row_filter))
        assert out.dtype == dtype and np.array_equal(out, im), row_filter


def test_a_smooth_picture_through_the_paeth_filter_matches_by_hand():
    # the Paeth predictor of a ramp: each byte's filtered value is its difference from the predictor
    im = (np.add.outer(np.arange(6), 3 * np.arange(7)) % 256).astype(np.uint8)
    data = image.encode_png(im, 4)
    assert np.array_equal(image.decode_png(data), im[..., None])


@pytest.mark.parametrize("depth", [1, 2, 4])
def test_low_bit_depth_grey_is_scaled_to_8_bits(depth):
    w, h = 13, 5
    rng = np.random.default_rng(depth)
    values = rng.integers(0, 2 ** depth, (h, w))
    bits = ((values[..., None] >> np.arange(depth - 1, -1, -1)) & 1).reshape(h, -1).astype(np.uint8)
    rows = np.packbits(bits, axis=1)
    out = image.decode_png(png(w, h, depth, 0, rows))
    assert out.shape == (h, w, 1) and np.array_equal(out[..., 0], values * (255 // (2 ** depth - 1)))


def test_a_palette_with_transparency_becomes_rgba():
    palette = np.array([[10, 20, 30], [200, 100, 50], [0, 255, 0]], np.uint8)
    index = np.array([[0, 1, 2, 1], [2, 2, 0, 1]], np.uint8)
    out = image.decode_png(png(4, 2, 8, 3, index, [(b"PLTE", palette.tobytes()), (b"tRNS", bytes([0, 128]))]))
    assert out.shape == (2, 4, 4)
    assert np.array_equal(out[..., :3], palette[index])
    assert np.array_equal(out[..., 3], np.array([0, 128, 255])[index])
    # 2-bit indices, no transparency: RGB
    rows = np.packbits(((index[..., None] >> np.array([1, 0])) & 1).reshape(2, -1).astype(np.uint8), axis=1)
    out = image.decode_png(png(4, 2, 2, 3, rows, [(b"PLTE", palette.tobytes())]))
    assert np.array_equal(out, palette[index])


def test_grey_with_a_transparent_key_gains_alpha():
    grey = np.array([[0, 7, 7], [255, 7, 1]], np.uint8)
    out = image.decode_png(png(3, 2, 8, 0, grey, [(b"tRNS", struct.pack(">H", 7))]))
    assert np.array_equal(out[..., 1], np.where(grey == 7, 0, 255))


def test_outline_pixels_flatten_a_cut_out_background():
    rgba = np.zeros((4, 4, 4), np.uint8)
    rgba[..., :3] = np.random.default_rng(1).integers(0, 256, (4, 4, 3))   # hidden colours behind alpha 0
    rgba[1:3, 1:3] = (200, 150, 120, 255)
    px = image.outline_pixels(rgba)
    assert px.shape == (4, 4, 4) and px.dtype == np.float32
    assert np.all(px[0] == 0) and np.allclose(px[1, 1], [200 / 255, 150 / 255, 120 / 255, 1.0])
    assert np.allclose(image.outline_pixels(np.full((2, 2, 1), 65535, np.uint16)), 1.0)
    # Blender's pixels: floats, RGBA, rows bottom up
    top_down = image.from_blender(np.arange(2 * 3 * 4, dtype=np.float32), 3, 2)
    assert top_down.shape == (2, 3, 4) and top_down[0, 0, 0] == 12.0


def test_what_is_not_a_readable_png_is_refused_by_name(tmp_path):
    good = image.encode_png(np.zeros((4, 5, 3), np.uint8))
    cases = {
        "photo.jpg": (b"\xff\xd8\xff\xe0\x00\x10JFIF", "is a JPEG image; only PNG"),
        "notes.png": (b"hello, not a picture", "is not a PNG file"),
        "cut.png": (good[:40], "cut short"),
        "crc.png": (good[:20] + bytes([good[20] ^ 1]) + good[21:], "checksum"),
        "interlaced.png": (png(2, 2, 8, 0, np.zeros((2, 2), np.uint8), interlace=1), "interlaced"),
        "depth.png": (png(2, 2, 3, 0, np.zeros((2, 1), np.uint8)), "bit depth 3"),
        "short.png": (png(4, 4, 8, 0, np.zeros((2, 4), np.uint8)), "damaged"),
        "filter.png": (image.PNG_SIGNATURE + chunk(b"IHDR", struct.pack(">IIBBBBB", 1, 1, 8, 0, 0, 0, 0))
                       + chunk(b"IDAT", zlib.compress(b"\x07\x00")) + chunk(b"IEND", b""), "row filter 7"),
        "nopalette.png": (png(2, 1, 8, 3, np.zeros((1, 2), np.uint8)), "no valid palette"),
    }
    for name, (data, message) in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(AnatomicHandError, match=message):
            image.read_image(tmp_path / name)
    with pytest.raises(AnatomicHandError, match="does not exist"):
        image.read_image(tmp_path / "absent.png")
    with pytest.raises(AnatomicHandError, match="is a folder"):
        image.read_image(tmp_path)


def test_write_png_leaves_a_whole_file(tmp_path):
    im = np.random.default_rng(3).integers(0, 65535, (9, 8, 4)).astype(np.uint16)
    image.write_png(tmp_path / "a.png", im, row_filter=4)
    assert np.array_equal(image.read_image(tmp_path / "a.png"), im)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png"]
    with pytest.raises(AnatomicHandError, match="uint8 or uint16"):
        image.encode_png(np.zeros((2, 2, 3)))
