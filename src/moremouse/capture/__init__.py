"""Multi-view captures on disk (docs/capture_format.md): writer, loader, synthetic renderer,
real markerless_mouse_1 importer."""

from .layout import FORMAT_NAME, FORMAT_VERSION, CaptureLayout
from .loader import CaptureSequence
from .preview import contact_sheet, write_preview
from .writer import CaptureWriter

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "CaptureLayout", "CaptureSequence", "CaptureWriter",
           "contact_sheet", "write_preview"]
