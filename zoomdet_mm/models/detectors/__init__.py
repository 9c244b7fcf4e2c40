"""Detectors: FOVEA's two-pass test-time wrapper."""
from .two_pass import TwoPassZoomDetector

__all__ = ['TwoPassZoomDetector']
