"""offroad: zero-shot off-road navigation with point-prompt segmentation, VLM reasoning and a
Rust planning core (`offroad.planner`)."""

from offroad._planner import __version__

__all__ = ["__version__"]
