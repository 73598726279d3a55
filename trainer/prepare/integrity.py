"""Whole-file checks of a dataset's per-frame images before training starts: a frame that is
missing, or cut short (a copy or a disk that filled up; OpenCV decodes a truncated JPEG into a
half-grey picture with no error), is refused in one line naming the file, not found hours in."""

from __future__ import annotations

from pathlib import Path

from pdgs.errors import FormatError

JPEG_START, JPEG_END = b"\xff\xd8", b"\xff\xd9"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_END = b"\x00\x00\x00\x00IEND\xaeB`\x82"  # the empty IEND chunk with its CRC
REDO = "run pdgs-prepare again with --force decode"


def whole_image_problem(path: Path) -> str | None:
    """None when `path` is a JPEG or PNG from its first to its last marker, else what is wrong."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(8)
            f.seek(max(0, size - 12))
            tail = f.read(12)
    except FileNotFoundError:
        return "missing"
    except OSError as exc:
        return f"unreadable ({exc.strerror})"
    if path.suffix.lower() in (".jpg", ".jpeg"):
        if not head.startswith(JPEG_START):
            return "not a JPEG file"
        # encoders may pad after the end marker; a cut file has none in its last bytes
        if JPEG_END not in tail.rstrip(b"\x00"):
            return f"truncated ({size} bytes: the JPEG end marker is missing)"
    elif path.suffix.lower() == ".png":
        if head != PNG_SIGNATURE:
            return "not a PNG file"
        if tail != PNG_END:
            return f"truncated ({size} bytes: the PNG has no IEND chunk)"
    return None


def check_frames(ds) -> None:
    """FormatError naming the first missing or truncated frame or person mask (what training reads
    per frame) of a pdgs.trainer.prepare.dataset.Dataset."""
    for t in range(ds.n_frames):
        for path, what, redo in ((ds.frame_path(t), "frame", REDO),
                                 (ds.root / "masks" / "person" / f"{t:06d}.png", "mask",
                                  "run pdgs-prepare again with --force masks")):
            problem = whole_image_problem(path)
            if problem is not None:
                raise FormatError(f"{path}: {problem}: {what} {t} of {ds.n_frames}; {redo}")
