"""progress_pipeline: bridge element completion from mobile lidar and a 4D design model (ODOT SPR 811)."""

__version__ = "0.1.0"
